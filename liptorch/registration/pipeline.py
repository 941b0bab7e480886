"""``register`` end to end: a scan file (its units found or given) → a registration, its lip
contours (scan frame and units) and the report of ``register.json``."""
from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..errors import ConfigError
from ..fitting.scanio import load_scan
from ..geometry.contours import UNITS
from .lipcontours import contours_document, registered_contours
from .landmarks import read_landmarks
from .register import RegisterSettings, Registration, register_scan
from .scan import ScanCloud, detect_units
from .template import FaceTemplate

log = logging.getLogger(__name__)

__all__ = ["RegisterOutcome", "register_file", "read_scan"]

UNIT_CHOICES = ("auto", *UNITS)


@dataclass
class RegisterOutcome:
    """The registration, the contour file's dict (scan units), the report, the scan's units."""

    registration: Registration
    contours: dict
    report: dict
    units: str


def read_scan(path: str | os.PathLike, units: str = "auto") -> tuple[trimesh.Trimesh, str]:
    """A scan file as a mesh in mm, and its units (``auto``: from its size, see
    :func:`~.scan.detect_units`; a range image ``.npz`` carries its own)."""
    if units not in UNIT_CHOICES:
        raise ConfigError(f"--units: expected one of {', '.join(UNIT_CHOICES)}, got {units!r}")
    p = Path(path)
    if p.suffix.lower() == ".npz":
        return load_scan(p), "mm"
    raw = load_scan(p, "mm")
    if units == "auto":
        units = detect_units(np.asarray(raw.vertices))
        log.info("scan %s: units %s (from its size)", p.name, units)
    mesh = trimesh.Trimesh(np.asarray(raw.vertices) * UNITS[units], raw.faces, process=False)
    return mesh, units


def register_file(scan_path, model, units: str = "auto", landmarks_path=None,
                  settings: RegisterSettings | None = None, progress=None) -> RegisterOutcome:
    """Register ``model`` (an ICTModel) to the scan file; ``landmarks_path`` an optional
    landmark file (:func:`~.landmarks.read_landmarks`, in the scan's units); ``progress(stage)``
    after each stage."""
    t0 = time.perf_counter()
    mesh, units = read_scan(scan_path, units)
    landmarks = read_landmarks(landmarks_path, UNITS[units]) if landmarks_path else None
    scan = ScanCloud.from_mesh(mesh)
    template = FaceTemplate.from_model(model)
    reg = register_scan(scan, template, settings, landmarks, progress)
    contours = registered_contours(reg, scan)
    if progress:
        progress("contours")
    doc = contours_document(contours, units)
    report = {"format": "liptorch-register/1", "scan": str(scan_path), "units": units,
              "model": str(model.source), **reg.report,
              "landmarks_used": sorted(int(i) for i in landmarks) if landmarks else [],
              "contours": contours["report"],
              "time_s": round(time.perf_counter() - t0, 2)}
    return RegisterOutcome(registration=reg, contours=doc, report=report, units=units)
