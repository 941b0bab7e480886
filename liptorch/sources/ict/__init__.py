"""The ICT Face Model Light as a source of real lip geometry with a known inside of the mouth.

A laser range scanner sees only the outside of the lips.  The ICT face model (USC ICT-FaceKit,
MIT licence) has a full mouth: the lips roll into a mouth socket with gums, tongue and teeth, so
a posed ICT face gives both a realistic "scan" (the ``face`` region) and the ground truth of the
inner lip surface that a scanner cannot see.

Loading
-------
* :meth:`ICTModel.from_npz` reads the packed ``ict_face_dev.npz`` of this project
  (see ``shared/data/ict/README.md``).
* :meth:`ICTModel.from_facekit` reads an original ICT-FaceKit checkout (its ``FaceXModel/``
  OBJ files).  The OBJ files carry geometry only; landmarks and region ranges come from, in
  order: a ``template=`` packed npz (or :class:`ICTModel`), the checkout's own
  ``FaceXModel/vertex_indices.json`` (``idx_to_landmark_verts``; it has no region ranges), and
  finally the conventions of the packed npz (:data:`ICT_LIGHT_LANDMARKS68`,
  :data:`ICT_LIGHT_REGIONS`), used only when the vertex count fits them.  Note: the public
  ``vertex_indices.json`` describes the full 26,719-vertex model and its landmark numbers do not
  land on the lips of the packed 21,451-vertex geometry, so pass ``template=`` whenever the
  topology is the one of the packed npz.

Units: the model keeps its arrays as loaded (float32, centimetres, ``units == "cm"``); every
function that returns a posed face returns **millimetres** (float64), the unit of liptorch.
The face looks along +z, y is up, x is the speaker's left.

Lip contours
------------
The Multi-PIE landmarks 48..67 are joined by shortest paths along edges of the ``face``
region of the *neutral* mesh (Dijkstra, edge length weights).  The vertex index paths are
computed once per model and evaluated on any posed face:

* ``outer_upper``: 48 -> 49..53 -> 54, ``outer_lower``: 48 -> 59..55 -> 54 (both from the
  speaker's right corner, -x, to the left corner; they share their first and last vertex);
* ``inner_upper``: 60 -> 61..63 -> 64, ``inner_lower``: 60 -> 67..65 -> 64.

In the ICT mesh the inner landmarks sit on the lip margin where the upper and lower lips meet
(the front of the mouth slit, about 0.8 mm apart at the middle of the neutral face).

Parts: :mod:`.obj` (constants and the OBJ parser), :mod:`.model` (:class:`ICTModel`: loading,
blendshape evaluation), :mod:`.lippaths` (the lip-path graph search, lip-region masks) and :mod:`.faces` (what is made of a posed
face: scanner axis, contours, meshes, masks, and the output files).
"""
from __future__ import annotations

from .obj import (
    CONTOUR_FORMAT, ICT_EXPRESSION_NAMES, ICT_LIGHT_LANDMARKS68, ICT_LIGHT_REGIONS,
    LIP_LANDMARK_SEQUENCES, read_obj,
)
from .model import ICTModel
from .faces import face_mesh, ict_contours, lip_masks, lip_region_mask, scanner_axis, write_ict

__all__ = ["ICTModel", "ICT_EXPRESSION_NAMES", "ICT_LIGHT_LANDMARKS68", "ICT_LIGHT_REGIONS", "LIP_LANDMARK_SEQUENCES", "CONTOUR_FORMAT", "read_obj", "scanner_axis", "ict_contours", "face_mesh", "lip_region_mask", "lip_masks", "write_ict"]
