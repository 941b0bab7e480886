"""The lip geometry of the method: scanner cylinder, contours, sections, B-splines, thickness,
surface and the lip model that regenerates the mesh from its parameters."""
