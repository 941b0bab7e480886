"""Viseme targets: a lip posture per viseme class, as a face and as motion-model coefficients.

This module gathers the two parts: :mod:`.viseme_table` (the default ICT and synthetic tables,
with the reasons for every weight, and user JSON tables) and :mod:`.viseme_targets` (target
faces, their projection onto a motion model, viseme postures).
"""
from .viseme_table import (DEFAULT_TABLE, MAX_TABLE_BYTES, PHONE_KEY_PREFIX, SYNTH_TABLE,
                           TABLE_FORMAT, PhoneEntry, VisemeTable, as_table, default_table,
                           load_viseme_table, viseme_table)
from .viseme_targets import (VisemeCoefficients, VisemePostures, append_visemes,
                             expression_weights, ict_target_faces, motion_viseme_coefficients,
                             synth_articulations, target_faces, viseme_coefficients,
                             viseme_faces_ict, viseme_faces_synth, viseme_postures)

__all__ = ["DEFAULT_TABLE", "PhoneEntry", "SYNTH_TABLE", "TABLE_FORMAT", "VisemeCoefficients",
           "VisemePostures", "VisemeTable", "append_visemes", "as_table", "default_table",
           "expression_weights", "ict_target_faces", "load_viseme_table",
           "motion_viseme_coefficients", "synth_articulations", "target_faces",
           "viseme_coefficients", "viseme_faces_ict", "viseme_faces_synth", "viseme_postures",
           "viseme_table"]
