"""Viseme targets as faces and as motion-model coefficients, and as extra postures.

The table (:mod:`.viseme_table`) gives every class's ICT expression weights or synthetic
articulation; here they become target faces (:func:`ict_target_faces`, :func:`viseme_faces_ict`,
:func:`viseme_faces_synth`), least-squares coefficients of a motion model with their contour
error (:func:`viseme_coefficients`, :func:`motion_viseme_coefficients`), and postures appended
to a posture set before the motion model is fitted (:func:`viseme_postures`,
:func:`append_visemes`).

Shapes: C targets, V vertices, P components, E expression modes.
"""
from __future__ import annotations

import logging
import math
import numbers
from dataclasses import dataclass, replace
from typing import Mapping

import numpy as np
import torch

from .errors import TranscriptError
from .phonesets import VISEMES
from .viseme_table import as_table

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- faces

def _resolve(weights: Mapping[str, float], names: list[str], where: str) -> np.ndarray:
    """``(E,) float64`` weights in ``names`` order (pairs expanded)."""
    index = {n: i for i, n in enumerate(names)}
    vec = np.zeros(len(names))
    for name, value in weights.items():
        singles = [name] if name in index else [f"{name}_L", f"{name}_R"]
        for s in singles:
            if s not in index:
                raise TranscriptError(f"{where}: expected expression names of the model "
                                      f"({', '.join(names)}), found {name!r}")
            vec[index[s]] = float(value)
    return vec


def expression_weights(table, names, keys=None) -> tuple[list[str], np.ndarray]:
    """``(keys, weights (C, E) float64)``: the ICT weights of each target key in the expression
    order ``names`` (a model's ``expression_names``); ``keys`` None: every target."""
    table = as_table(table)
    names = [str(n) for n in names]
    keys = table.target_keys() if keys is None else list(keys)
    rows = [_resolve(table.weights(k), names, f"{table.source}: {k}") for k in keys]
    return keys, np.stack(rows) if rows else np.zeros((0, len(names)))


def ict_target_faces(source, table=None) -> dict[str, np.ndarray]:
    """``{key: (V, 3) float64}`` mm target faces ``neutral + weights @ expression_modes`` of an
    object with ICT ``neutral (V, 3)``, ``expression_modes (E, V, 3)`` (mm) and
    ``expression_names``: a :class:`~liptorch.motion.pca.MotionModel` fitted to ICT postures, or an
    ICT :class:`~liptorch.io.postureset.PostureSet`."""
    if getattr(source, "expression_modes", None) is None or getattr(source, "neutral", None) \
            is None:
        raise TranscriptError("motion model: expected ICT expression modes (neutral, "
                              "expression_modes) for ICT viseme targets, found none; for the "
                              "synthetic speaker pass params= (its SpeakerParams)")
    neutral = _np(source.neutral)
    modes = _np(source.expression_modes)
    keys, w = expression_weights(table, source.expression_names)
    faces = neutral[None] + (w @ modes.reshape(len(modes), -1)).reshape(len(keys), -1, 3)
    return dict(zip(keys, faces))


def viseme_faces_ict(model, identity_weights=None, table=None) -> dict[str, np.ndarray]:
    """``{key: (V, 3) float64}`` mm: the targets posed on an ICT identity.

    ``model``: a :class:`~liptorch.sources.ict.ICTModel`; ``identity_weights``: (I,) or None (the
    neutral identity), as for ``ICTModel.face``.  The faces equal those of ``ict_postures``'
    posing of the same weights."""
    keys, w = expression_weights(table, model.expression_names)
    faces = model.faces_from_weights(w, identity_weights) if len(keys) else np.zeros(
        (0, model.n_vertices, 3))
    return dict(zip(keys, np.asarray(faces, dtype=np.float64)))


def synth_articulations(params, table=None) -> dict:
    """``{class: Articulation}`` of the synthetic speaker ``params`` (a
    :class:`~liptorch.sources.synth.SpeakerParams`); ``rest`` without an entry is its own articulation."""
    from ..sources.synth import Articulation, SpeakerParams

    if not isinstance(params, SpeakerParams):
        raise TranscriptError(f"params: expected a synthetic SpeakerParams, found "
                              f"{type(params).__name__}")
    table = as_table(table)
    out = {}
    for cls in VISEMES:
        values = table.synthetic.get(cls)
        out[cls] = Articulation.from_params(params) if values is None else Articulation(**values)
    return out


def viseme_faces_synth(params, table=None) -> dict[str, np.ndarray]:
    """``{class: (V, 3) float64}`` mm faces of the synthetic speaker ``params`` in each class's
    articulation (:data:`SYNTH_TABLE`, user ``synthetic`` overrides).  Phones with their own ICT
    weights use their class's articulation here."""
    from ..sources.synth import articulation_faces

    arts = synth_articulations(params, table)
    faces = articulation_faces(params, list(arts.values()))
    return {k: f.astype(np.float64) for k, f in zip(arts, faces)}


def _np(x) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().double().numpy()
    return np.asarray(x, dtype=np.float64)


# --------------------------------------------------------------------------- projection

@dataclass(frozen=True)
class VisemeCoefficients:
    """The targets projected onto a motion model.

    ``keys``: C target keys; ``coeffs (C, P)`` float64 least-squares coefficients (on the motion
    model's device); ``error_max_mm`` / ``error_mean_mm`` (C,) float64: the distance of the
    reconstructed lip-contour vertices (the four contour paths) from the target's, max and mean;
    ``error_rms_mm`` (C,): its RMS over the contour vertices, each vertex once (as the motion
    file's ``viseme_error_mm``); ``in_postures``: the keys that were postures of the motion
    model (its ``viseme_error_mm``).
    """

    keys: list[str]
    coeffs: torch.Tensor
    error_max_mm: np.ndarray
    error_mean_mm: np.ndarray
    error_rms_mm: np.ndarray | None = None
    in_postures: frozenset = frozenset()

    def row(self, key: str) -> int:
        return self.keys.index(key)

    def report(self) -> dict[str, dict[str, float]]:
        """``{key: {"max_mm", "mean_mm", "rms_mm", "in_postures"}}``: the projection error of
        each viseme, and whether the motion model was fitted with it among its postures."""
        rms = self.error_rms_mm if self.error_rms_mm is not None else [math.nan] * len(self.keys)
        return {k: {"max_mm": float(a), "mean_mm": float(b), "rms_mm": float(r),
                    "in_postures": k in self.in_postures}
                for k, a, b, r in zip(self.keys, self.error_max_mm, self.error_mean_mm, rms)}


def viseme_coefficients(motion, faces: Mapping[str, np.ndarray]) -> VisemeCoefficients:
    """Project target faces ``{key: (V, 3) mm}`` onto ``motion`` (a
    :class:`~liptorch.motion.pca.MotionModel`): ``coeffs (C, P)`` and the contour error per key."""
    keys = list(faces)
    if not keys:
        raise TranscriptError("faces: expected at least one target face, found none")
    V = motion.n_vertices
    arrs = []
    for k in keys:
        a = _np(faces[k])
        if a.shape != (V, 3):
            raise TranscriptError(f"faces[{k!r}]: expected shape ({V}, 3) like the motion "
                                  f"model's mean, found {a.shape}")
        if not np.isfinite(a).all():
            raise TranscriptError(f"faces[{k!r}]: expected finite coordinates, found NaN or inf")
        arrs.append(a)
    device = motion.mean.device
    f = torch.as_tensor(np.stack(arrs), dtype=torch.float64, device=device)
    coeffs = motion.project(f)
    rec = motion.contours_from_coeffs(coeffs)
    err = torch.cat([(rec[p] - f[:, idx.to(device)]).norm(dim=-1)
                     for p, idx in motion.paths.items()], dim=1)
    order = torch.cat([idx for idx in motion.paths.values()]).cpu().numpy()
    once = torch.from_numpy(np.unique(order, return_index=True)[1]).to(device)
    rms = err[:, once].square().mean(dim=1).sqrt()
    fitted = {n[len("viseme:"):] for n in getattr(motion, "viseme_error_mm", {})}
    return VisemeCoefficients(keys, coeffs, err.max(dim=1).values.cpu().numpy(),
                              err.mean(dim=1).cpu().numpy(), rms.cpu().numpy(),
                              frozenset(k for k in keys if k in fitted))


def target_faces(motion, table=None, params=None) -> dict[str, np.ndarray]:
    """The target faces for ``motion``: the synthetic speaker's (``params`` given), else ICT
    targets from the motion model's own neutral and expression modes."""
    if params is not None:
        return viseme_faces_synth(params, table)
    return ict_target_faces(motion, table)


def motion_viseme_coefficients(motion, table=None, params=None) -> VisemeCoefficients:
    """:func:`viseme_coefficients` of :func:`target_faces`."""
    return viseme_coefficients(motion, target_faces(motion, table, params))


# --------------------------------------------------------------------------- extra postures

@dataclass(frozen=True)
class VisemePostures:
    """Viseme targets as extra postures: ``names`` (C,) (``viseme:<key>``), ``verts (C, V, 3)``
    float32 mm, ``expr_weights (C, E)`` float32 (ICT: expression weights in the posture set's
    order; synthetic: the articulations in ``ARTICULATION_NAMES`` order)."""

    names: list[str]
    verts: np.ndarray
    expr_weights: np.ndarray


def viseme_postures(source, table=None, params=None) -> VisemePostures:
    """The viseme targets of a posture set's speaker (every key of the table except ``rest``,
    which is the neutral/own posture, usually posture 0 already).

    ``source``: an ICT :class:`~liptorch.io.postureset.PostureSet` (its own ``neutral`` and
    ``expression_modes``), or anything with them; with ``params`` (synthetic
    :class:`~liptorch.sources.synth.SpeakerParams`) the synthetic speaker's targets.
    """
    table = as_table(table)
    if params is not None:
        arts = synth_articulations(params, table)
        faces = viseme_faces_synth(params, table)
        keys = [k for k in faces if k != "rest"]
        verts = np.stack([faces[k] for k in keys]).astype(np.float32)
        weights = np.stack([arts[k].as_array() for k in keys]).astype(np.float32)
    else:
        faces = ict_target_faces(source, table)
        keys = [k for k in faces if k != "rest"]
        verts = np.stack([faces[k] for k in keys]).astype(np.float32)
        weights = expression_weights(table, source.expression_names, keys)[1].astype(np.float32)
    return VisemePostures([f"viseme:{k}" for k in keys], verts, weights)


def append_visemes(postures, visemes: VisemePostures, weight: float = 1.0):
    """A copy of ``postures`` (a :class:`~liptorch.io.postureset.PostureSet`) with the viseme
    postures appended (``verts``, and ``expr_weights`` when it has a column per weight), named
    (``posture_names``: ``""`` for the postures already there unless they had names) and of PCA
    weight ``weight`` (``posture_weights``; the others keep theirs, 1 if they had none)."""
    from ..io.postureset import MAX_POSTURE_WEIGHT

    n = postures.n_postures
    if visemes.verts.shape[1:] != postures.verts.shape[1:]:
        raise TranscriptError(f"visemes: expected postures of shape {postures.verts.shape[1:]} "
                              f"like the posture set's, found {visemes.verts.shape[1:]}")
    if isinstance(weight, bool) or not isinstance(weight, numbers.Real) \
            or not 0.0 < float(weight) <= MAX_POSTURE_WEIGHT:
        raise TranscriptError(f"weight: expected a viseme posture weight in (0, "
                              f"{MAX_POSTURE_WEIGHT:g}], found {weight!r}")
    clash = sorted(set(visemes.names) & set(postures.names))
    if clash:
        raise TranscriptError(f"visemes: expected postures not in the set yet, found "
                              f"{', '.join(clash)} there already")
    ew = postures.expr_weights
    if ew.shape[1] == visemes.expr_weights.shape[1]:
        ew = np.concatenate([ew, visemes.expr_weights.astype(ew.dtype)])
    else:
        ew = np.concatenate([ew, np.zeros((len(visemes.names), ew.shape[1]), ew.dtype)])
    weights = np.concatenate([postures.weights, np.full(len(visemes.names), float(weight))])
    log.info("posture set: %d viseme postures of weight %g appended to %d", len(visemes.names),
             float(weight), n)
    return replace(postures, verts=np.concatenate([postures.verts,
                                                   visemes.verts.astype(postures.verts.dtype)]),
                   expr_weights=ew, posture_names=postures.names + list(visemes.names),
                   posture_weights=weights)


__all__ = ["VisemeCoefficients", "VisemePostures", "append_visemes", "expression_weights", "ict_target_faces", "motion_viseme_coefficients", "synth_articulations", "target_faces", "viseme_coefficients", "viseme_faces_ict", "viseme_faces_synth", "viseme_postures"]
