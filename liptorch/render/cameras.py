"""The named camera positions (azimuth about the face, degrees: 0 looks at the face from the front,
90 from the speaker's left).  No numpy here: the CLI builds its options from these names."""
from __future__ import annotations

__all__ = ["CAMERAS", "NAMED_CAMERAS"]

#: camera name -> azimuth in degrees
NAMED_CAMERAS = {"front": 0.0, "three-quarter": 45.0, "profile": 90.0}

#: the camera names, in the order the CLI and the manifest list them
CAMERAS = tuple(NAMED_CAMERAS)
