"""The lip geometry of the method: scanner cylinder, contours, sections, B-splines, thickness,
surface and the lip model that regenerates the mesh from its parameters.

Its names load lazily (each imports its module, and torch, when first used).
"""
from __future__ import annotations

from ..exports import lazy_exports

_EXPORTS = {
    "LipConfig": ".model",
    "LipMesh": ".model",
    "LipModel": ".model",
    "generate": ".model",
    "lip_mesh_arrays": ".model",
    "Contours": ".contours",
    "TextureMap": ".contours",
    "contours_from_dict": ".contours",
    "load_contours": ".contours",
    "save_contours": ".contours",
    "SectionLayout": ".sections",
    "CylinderFrame": ".cylinder",
    "load_prior": ".prior",
    "ContourSmoothing": ".contour_smoothing",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
