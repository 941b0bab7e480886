"""The registered face's lip contours in the scan's frame, on the scan's surface.

The contours are those of ``liptorch ict`` (:func:`liptorch.sources.ict.ict_contours`: the
model's lip paths, the outer ones smoothed) evaluated on the registered face in the model's
frame, then moved into the scan's frame by the pose.  Where the scan has surface near a contour
point (its closest scan vertex within :data:`PROJECT_MM`, not on the scan's boundary) the point
is projected onto the tangent plane there; elsewhere (holes, the mouth's slit) it stays on the
registered face.
"""
from __future__ import annotations

import logging

import numpy as np

from ..geometry.contours import KEYS, UNITS, contours_from_dict
from ..sources.ict import ict_contours
from .register import Registration
from .scan import ScanCloud

log = logging.getLogger(__name__)

__all__ = ["registered_contours", "contours_document", "PROJECT_MM"]

#: a contour point is projected onto the scan when its closest scan vertex is this near (mm)
PROJECT_MM = 1.5


def registered_contours(reg: Registration, scan: ScanCloud | None = None) -> dict:
    """``{"axis": {...}, key: (N, 3) mm, "report": {...}}`` in the scan's frame (mm); with
    ``scan`` the points are projected onto it where it has surface; ``report`` says how many
    and how far the final contours moved from the model's fit (mm)."""
    model = reg.template.model
    doc = ict_contours(model, reg.face_model_frame())
    ax = doc["axis"]
    pose = reg.pose
    out = {"axis": {"origin": pose.apply(np.asarray(ax["origin"])).tolist(),
                    "direction": pose.rotate(np.asarray(ax["direction"])).tolist(),
                    "front": pose.rotate(np.asarray(ax["front"])).tolist()}}
    moved, projected, fit = [], 0, {}
    for k in KEYS:
        p = pose.apply(np.asarray(doc[k], dtype=np.float64))
        fit[k] = p
        if scan is not None:
            d, i = scan.closest(p)
            ok = (d <= PROJECT_MM) & ~scan.boundary[i]
            n = scan.normals[i]
            q = p - n * np.einsum("ij,ij->i", p - scan.points[i], n)[:, None]
            p = np.where(ok[:, None], q, p)
            projected += int(ok.sum())
        out[k] = p
        moved.append(np.linalg.norm(out[k] - fit[k], axis=1))
    m = np.concatenate(moved)
    out["report"] = {"points": int(len(m)), "projected_onto_scan": projected,
                     "moved_from_model_fit_mm": {"mean": float(m.mean()), "max": float(m.max())},
                     "refinement": "projection onto the scan's tangent plane"}
    return out


def contours_document(contours: dict, units: str) -> dict:
    """The ``liptorch-contours/1`` JSON of :func:`registered_contours` in the scan's ``units``
    (checked by :func:`~liptorch.geometry.contours.contours_from_dict` before it is returned)."""
    f = UNITS[units]
    doc = {"format": "liptorch-contours/1", "units": units,
           "axis": {"origin": (np.asarray(contours["axis"]["origin"]) / f).tolist(),
                    "direction": contours["axis"]["direction"], "front": contours["axis"]["front"]}}
    for k in KEYS:
        doc[k] = (np.asarray(contours[k]) / f).tolist()
    contours_from_dict(doc, source="registered contours")
    return doc
