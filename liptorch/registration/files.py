"""The files of ``liptorch register`` and the identity file that ``postures`` reads back.

``identity.json`` (``liptorch-identity/1``)::

    {"format": "liptorch-identity/1",
     "model": {"vertices": V, "identity_modes": I, "expression_names": [...], "source": "..."},
     "identity": [I numbers], "expression": [E numbers], "expressions": {name: w, ...},
     "pose": {"rotation": 3×3, "translation_mm": [3], "scale": s, "units": "m", ...},
     "face_region": [start, stop], "face_offsets_mm": [[dx, dy, dz], ...]}

A model vertex ``x`` (mm, model frame: neutral + identity + expression + the face region's
non-rigid offsets) lies at ``scale·R·x + t`` mm in the scan's frame.
"""
from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..errors import ConfigError
from ..geometry.contours import UNITS
from ..io.outputs import atomic_path
from .register import Registration
from .rigid import Pose

log = logging.getLogger(__name__)

__all__ = ["IDENTITY_FORMAT", "RegisteredIdentity", "identity_document", "read_identity",
           "write_registration", "OUTPUT_NAMES", "posed_postures"]

IDENTITY_FORMAT = "liptorch-identity/1"
OUTPUT_NAMES = ("face.ply", "contours.json", "identity.json", "register.json")


def identity_document(reg: Registration, units: str) -> dict:
    """The ``identity.json`` dict of a registration (scan in ``units``)."""
    model = reg.template.model
    e = reg.expression
    return {"format": IDENTITY_FORMAT,
            "model": {"vertices": model.n_vertices, "identity_modes": model.n_identity,
                      "expression_names": list(model.expression_names),
                      "source": Path(str(model.source)).name},
            "identity": [round(float(v), 6) for v in reg.identity],
            "expression": [round(float(v), 6) for v in e],
            "expressions": {n: round(float(v), 4) for n, v in zip(model.expression_names, e) if v > 1e-3},
            "pose": {**reg.pose.to_json(), "units": units},
            "face_region": list(model.regions["face"]),
            "face_offsets_mm": np.round(reg.offsets, 4).tolist()}


def write_registration(out: Path, reg: Registration, units: str, contours_doc: dict,
                       report: dict) -> dict[str, Path]:
    """Write face.ply (every model vertex and triangle, scan frame, scan ``units``),
    contours.json, identity.json and register.json into ``out``, each atomically."""
    out = Path(out)
    model = reg.template.model
    verts = reg.face_scan_frame() / UNITS[units]
    paths = {n.split(".")[0]: out / n for n in OUTPUT_NAMES}
    mesh = trimesh.Trimesh(verts, model.faces, process=False)
    texts = {"contours": json.dumps(contours_doc, indent=1),
             "identity": json.dumps(identity_document(reg, units)),
             "register": json.dumps(report, indent=1)}
    with atomic_path(paths["face"]) as tmp:
        mesh.export(tmp, file_type="ply")
    for k, text in texts.items():
        with atomic_path(paths[k]) as tmp:
            tmp.write_text(text + "\n")
    return paths


@dataclass
class RegisteredIdentity:
    """identity (I,), expression (E,), pose (model mm → scan mm), offsets (V, 3) mm (model
    frame, zero outside the face region), units of the scan."""

    identity: np.ndarray
    expression: np.ndarray
    pose: Pose
    offsets: np.ndarray
    units: str


def _numbers(doc: dict, key: str, shape: tuple, where: str) -> np.ndarray:
    try:
        a = np.asarray(doc[key], dtype=np.float64)
    except KeyError:
        raise ConfigError(f"{where}: expected a {key!r} entry, not found") from None
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: {key} must hold numbers") from None
    if a.shape != shape or not np.isfinite(a).all():
        raise ConfigError(f"{where}: {key} must be finite numbers of shape {shape}, got {a.shape}")
    return a


def read_identity(path: str | os.PathLike, model) -> RegisteredIdentity:
    """Read ``identity.json`` for ``model`` (an :class:`~liptorch.sources.ict.ICTModel` of the
    same topology); a one-line :class:`ConfigError` naming ``--identity-file`` otherwise."""
    p = Path(path)
    where = f"--identity-file {p}"
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{where}: expected an identity.json of `liptorch register`, not found") from None
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: not readable JSON ({' '.join(str(exc).split())[:100]})") from None
    if not isinstance(doc, dict) or doc.get("format") != IDENTITY_FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ConfigError(f"{where}: expected format {IDENTITY_FORMAT!r}, got {got!r}")
    info = doc.get("model", {})
    if info.get("vertices") != model.n_vertices or info.get("identity_modes") != model.n_identity \
            or list(info.get("expression_names", [])) != list(model.expression_names):
        raise ConfigError(f"{where}: registered with a model of {info.get('vertices')} vertices, "
                          f"{info.get('identity_modes')} identity modes; expected this model's "
                          f"{model.n_vertices} and {model.n_identity} (and its expressions): "
                          f"pass the --ict-npz/--facekit that register used")
    ident = _numbers(doc, "identity", (model.n_identity,), where)
    expr = _numbers(doc, "expression", (model.n_expressions,), where)
    pose_doc = doc.get("pose") if isinstance(doc.get("pose"), dict) else {}
    rot = _numbers(pose_doc, "rotation", (3, 3), where + " pose")
    t = _numbers(pose_doc, "translation_mm", (3,), where + " pose")
    scale = float(_numbers(pose_doc, "scale", (), where + " pose"))
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-5) or scale <= 0:
        raise ConfigError(f"{where}: pose must be a rotation and a positive scale")
    units = pose_doc.get("units", "mm")
    if units not in UNITS:
        raise ConfigError(f"{where}: pose units must be one of {sorted(UNITS)}, got {units!r}")
    start, stop = model.regions["face"]
    off = _numbers(doc, "face_offsets_mm", (stop - start, 3), where)
    offsets = np.zeros((model.n_vertices, 3))
    offsets[start:stop] = off
    return RegisteredIdentity(identity=ident, expression=expr, pose=Pose(rot, t, scale),
                              offsets=offsets, units=units)


def posed_postures(ps, pose: Pose):
    """A posture set (:class:`~liptorch.io.postureset.PostureSet`, model frame mm) moved into the
    scan's frame (mm) by ``pose``: vertices and the neutral face as points, expression deltas
    and the axis directions rotated and scaled."""
    from dataclasses import replace

    def pts(a):
        return None if a is None else pose.apply(np.asarray(a, dtype=np.float64)).astype(np.float32)

    def vecs(a):
        return None if a is None else (pose.scale * (np.asarray(a, dtype=np.float64) @ pose.R.T)
                                       ).astype(np.float32)

    axis = np.stack([pose.apply(ps.axis[0]), pose.rotate(ps.axis[1]), pose.rotate(ps.axis[2])])
    return replace(ps, verts=pts(ps.verts), neutral=pts(ps.neutral),
                   expression_modes=vecs(ps.expression_modes), axis=axis.astype(np.float64))
