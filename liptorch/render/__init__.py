"""The render stage: offscreen OpenGL rendering of the face with the lips stitched in.

Modules: :mod:`.backend` (OpenGL platform choice), :mod:`.scene` (settings, camera), :mod:`.lighting`
(normals, shading), :mod:`.renderer` (:class:`FaceRenderer`), :mod:`.compose` (the stitched face +
lips mesh), :mod:`.seams` and :mod:`.junction` (where lips and face meet).
"""
