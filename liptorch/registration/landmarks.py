"""Landmark files: iBUG-68 points (or the 51-point subset without the jaw line) of a scan.

Formats (numbers in the scan's own units and frame; a row of NaN marks a missing point):

* ``.npy``: an array ``(68, 3)`` or ``(51, 3)``;
* ``.txt``: 68 or 51 rows of three numbers (spaces, tabs or commas; ``#`` comments);
* ``.json``: a list of 68 or 51 ``[x, y, z]``, or an object with that list under ``landmarks``
  or ``points``;
* ``.pp``: MeshLab PickPoints XML (``<point x= y= z= name= active=/>``): points named by their
  iBUG number (1..68, or 0..67 when a point is named 0) where every name is a number, else in
  file order; inactive points (``active="0"``) are missing.

The 51-point subset is iBUG 18..68 (indices 17..67): the 68 without the jaw line.
"""
from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import ConfigError

__all__ = ["read_landmarks", "LANDMARK_SUFFIXES"]

LANDMARK_SUFFIXES = (".npy", ".txt", ".json", ".pp")
MAX_BYTES = 4 << 20


def read_landmarks(path: str | os.PathLike, scale: float = 1.0) -> dict[int, np.ndarray]:
    """``{iBUG index 0..67: (3,) point × scale}`` (missing points left out) from a landmark
    file; a one-line :class:`ConfigError` naming ``--landmarks`` for anything else."""
    p = Path(path)
    where = f"--landmarks {p}"
    if p.suffix.lower() not in LANDMARK_SUFFIXES:
        raise ConfigError(f"{where}: expected a file ending in {' '.join(LANDMARK_SUFFIXES)}, "
                          f"got {p.name!r}")
    if not p.is_file():
        raise ConfigError(f"{where}: expected an existing landmark file, not found")
    if p.stat().st_size > MAX_BYTES:
        raise ConfigError(f"{where}: expected at most {MAX_BYTES >> 20} MiB, got "
                          f"{p.stat().st_size >> 20} MiB")
    suffix = p.suffix.lower()
    try:
        if suffix == ".npy":
            arr, index = np.load(p, allow_pickle=False), None
        elif suffix == ".txt":
            arr, index = _txt(p.read_text()), None
        elif suffix == ".json":
            arr, index = _json(json.loads(p.read_text())), None
        else:
            arr, index = _pp(p.read_text())
    except (OSError, ValueError, ET.ParseError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: not readable as {suffix} landmarks "
                          f"({' '.join(str(exc).split())[:120]})") from None
    arr = np.asarray(arr, dtype=np.float64) if np.asarray(arr).dtype.kind in "iuf" else None
    if arr is None or arr.ndim != 2 or arr.shape[1] != 3:
        raise ConfigError(f"{where}: expected 68 or 51 points of 3 numbers, got "
                          f"{'non-numbers' if arr is None else 'shape ' + str(arr.shape)}")
    if index is None:
        if len(arr) not in (68, 51):
            raise ConfigError(f"{where}: expected 68 or 51 points (iBUG), got {len(arr)}")
        index = np.arange(68) if len(arr) == 68 else np.arange(17, 68)
    out = {int(i): a * scale for i, a in zip(index, arr) if np.isfinite(a).all()}
    if len(out) < 4:
        raise ConfigError(f"{where}: expected at least 4 finite landmarks, got {len(out)}")
    return out


def _txt(text: str) -> np.ndarray:
    rows = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].replace(",", " ").strip()
        if line:
            rows.append([float(v) for v in line.split()])
    if any(len(r) != 3 for r in rows):
        raise ValueError("every row must hold 3 numbers")
    return np.array(rows, dtype=np.float64).reshape(-1, 3)


def _json(doc) -> np.ndarray:
    if isinstance(doc, dict):
        doc = doc.get("landmarks", doc.get("points"))
    if not isinstance(doc, list):
        raise ValueError("expected a list of [x, y, z] (or under 'landmarks')")
    return np.array([[float("nan") if v is None else float(v) for v in row] for row in doc],
                    dtype=np.float64)


def _pp(text: str) -> tuple[np.ndarray, np.ndarray]:
    root = ET.fromstring(text)
    pts = root.findall(".//point")
    if not pts:
        raise ValueError("no <point> elements")
    xyz = np.array([[float(e.get(k, "nan")) for k in "xyz"] for e in pts])
    active = np.array([e.get("active", "1") != "0" for e in pts])
    xyz[~active] = np.nan
    names = [e.get("name", "") for e in pts]
    if all(n.strip().isdigit() for n in names):
        idx = np.array([int(n) for n in names])
        idx = idx if idx.min() == 0 else idx - 1
    elif len(pts) in (68, 51):
        idx = np.arange(68) if len(pts) == 68 else np.arange(17, 68)
    else:
        raise ValueError(f"{len(pts)} unnamed points (expected 68 or 51, or iBUG numbers as names)")
    if idx.min() < 0 or idx.max() > 67 or len(set(idx.tolist())) != len(idx):
        raise ValueError("point names must be distinct iBUG numbers 1..68")
    return xyz, idx
