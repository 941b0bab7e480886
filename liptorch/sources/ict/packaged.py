"""The ICT Face Model Light that ships with liptorch (package data, ``liptorch/data/ict_light``).

A compact build of the packed ICT Face Model Light (USC ICT-FaceKit, MIT licence: the
``LICENSE`` beside the files), made by ``experiments/make_ict_light.py`` from
``ict_face_dev.npz``: the ``face``, ``mouth_socket``, ``gums_tongue``, ``teeth`` and
``eye_sockets`` regions (19 612 vertices), all 50 identity modes and 53 expression blendshapes as float16 deltas, in
four files under the repository's 2 MB limit (4.8 MB together).  The default model of
``liptorch register`` and ``postures --identity-file``, and the face of ``liptorch demo``.
"""
from __future__ import annotations

import logging
from importlib import resources
from pathlib import Path

import numpy as np

from ...errors import ScanError
from ...io.npzsafe import open_npz
from .model import ICTModel

log = logging.getLogger(__name__)

__all__ = ["packaged_dir", "load_packaged", "PACKAGED_FILES"]

PACKAGED_FILES = ("base.npz", "identity_a.npz", "identity_b.npz", "expression.npz")
_LOADED: dict = {}


def packaged_dir() -> Path:
    """The folder of the shipped model (also inside an installed wheel)."""
    return Path(str(resources.files("liptorch").joinpath("data/ict_light")))


def _read(path: Path) -> dict:
    with open_npz(path, "shipped ICT model", max_bytes=1 << 30, error=ScanError) as data:
        return {k: data[k] for k in data.files}


def load_packaged(folder: str | Path | None = None) -> ICTModel:
    """The shipped ICT Face Model Light as an :class:`ICTModel` (float32 arrays, cm; loaded
    once per process and folder)."""
    folder = Path(folder) if folder is not None else packaged_dir()
    key = str(folder.resolve())
    if key in _LOADED:
        return _LOADED[key]
    missing = [n for n in PACKAGED_FILES if not (folder / n).is_file()]
    if missing:
        raise ScanError(f"shipped ICT model {folder}: missing {missing} (a broken install; "
                        f"experiments/make_ict_light.py makes them)")
    base = _read(folder / "base.npz")
    ident = np.concatenate([_read(folder / n)["identity_modes"] for n in PACKAGED_FILES[1:3]])
    expr = _read(folder / "expression.npz")["expression_modes"]
    names = [str(s) for s in base["region_names"]]
    model = ICTModel(faces=base["faces"], neutral=base["neutral"],
                     identity_modes=ident.astype(np.float32),
                     expression_modes=expr.astype(np.float32),
                     expression_names=base["expression_names"], landmarks68=base["landmarks68"],
                     regions={n: tuple(r) for n, r in zip(names, base["regions"])},
                     identity_names=base["identity_names"], source=str(folder))
    log.info("loaded the shipped ICT model: %d vertices, %d identity, %d expression modes",
             model.n_vertices, model.n_identity, model.n_expressions)
    _LOADED[key] = model
    return model
