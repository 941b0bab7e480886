"""The render stage: offscreen OpenGL rendering of the face with the lips stitched in.

Modules: :mod:`.backend` (OpenGL platform choice), :mod:`.scene` (settings, camera), :mod:`.lighting`
(normals, shading), :mod:`.renderer` (:class:`FaceRenderer`), :mod:`.compose` (the stitched face +
lips mesh), :mod:`.seams` and :mod:`.junction` (where lips and face meet).

Its names load lazily: OpenGL is imported only after a backend is chosen.
"""
from __future__ import annotations

from ..exports import lazy_exports

_EXPORTS = {
    "backend_info": ".backend",
    "select_backend": ".backend",
    "RenderSettings": ".scene",
    "camera_pose": ".scene",
    "FaceRenderer": ".renderer",
    "RenderPart": ".renderer",
    "Colors": ".compose",
    "Composer": ".compose",
    "CompositionTopology": ".topology",
    "compose_topology": ".topology",
    "junction_report": ".junction",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
