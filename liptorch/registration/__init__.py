"""Registration: the ICT face model fitted to a scan of your own talker (``liptorch register``).

Pose and scale (:mod:`.rigid`: coarse search, trimmed ICP), identity and expression with the
pose (:mod:`.joint`: Gauss-Newton, point-to-plane, Gaussian prior), non-rigid offsets under a
Laplacian prior (:mod:`.template`), checks and report (:mod:`.register`), the lip contours on the
scan (:mod:`.lipcontours`), files (:mod:`.files`), landmark files (:mod:`.landmarks`), the scan
file end to end (:mod:`.pipeline`), and held-out ICT scans with true contours (:mod:`.synthetic`).
Sits above :mod:`liptorch.sources` (it uses the ICT model) beside :mod:`liptorch.motion`.
"""
from __future__ import annotations

__all__ = ["register_file", "register_scan", "RegisterSettings", "read_identity", "read_landmarks"]


def __getattr__(name):
    if name in ("register_file",):
        from .pipeline import register_file
        return register_file
    if name in ("register_scan", "RegisterSettings"):
        from . import register
        return getattr(register, name)
    if name == "read_identity":
        from .files import read_identity
        return read_identity
    if name == "read_landmarks":
        from .landmarks import read_landmarks
        return read_landmarks
    raise AttributeError(name)
