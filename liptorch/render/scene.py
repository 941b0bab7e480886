"""Render settings and the camera: what the renderer is told and where it looks from."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..settings import check_float
from .cameras import NAMED_CAMERAS

__all__ = ["RenderSettings", "camera_pose"]


_SHADING_MODES = ("smooth", "unlit")


MAX_PIXELS = 7680 * 4320


# --------------------------------------------------------------------------------------------
# Settings and topology
# --------------------------------------------------------------------------------------------

def _vec3(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name}: expected 3 finite numbers, got {value!r}")
    return arr


@dataclass
class RenderSettings:
    """How to render: image size, camera, framing, lights, shading.

    camera: ``"front"``, ``"three-quarter"`` (45 deg about the vertical y axis, towards +x, the
        speaker's left), ``"profile"`` (90 deg), a number (azimuth in degrees about y), or a (4, 4)
        camera-to-world pose (OpenGL convention: the camera looks along its -z, y up), used as is.
    elevation_deg: raises named / azimuth cameras above the target (degrees).
    yfov_deg: vertical field of view.
    background: RGB in [0, 1].
    target_center: (3,) mm, the point every named camera looks at; None = centre of the bounding
        box of the first rendered frame (then fixed for the whole video, so the view never jitters).
    target_radius: mm, radius of the sphere that must fit in the frame; None = from the first frame.
    distance_mm: camera distance from the target; None = just fit the target sphere
        (``margin * radius / sin(half the smaller field of view)``).
    key_light: (3,) direction towards the key light, in camera coordinates (x right, y up,
        z towards the viewer) when ``light_space == "camera"``, else in world coordinates.
    key_intensity, ambient: Lambert term ``ambient + key_intensity * max(n.l, 0)``.
    specular, shininess: Blinn-Phong highlight added on top (white).
    rim: strength of a soft rim light ``rim * (1 - n.v)^3`` (white).
    shading: ``"smooth"`` (per-vertex lighting, Gouraud-interpolated) or ``"unlit"`` (base colours
        only, e.g. for masks).
    antialias: 4x multisampling (pyrender's default).  On llvmpipe it roughly doubles the GPU part
        of a frame; False renders single-sampled (jagged edges, ~1.6x faster).
    """

    width: int = 640
    height: int = 480
    camera: Any = "front"
    elevation_deg: float = 0.0
    yfov_deg: float = 30.0
    background: tuple[float, float, float] = (0.22, 0.22, 0.25)
    target_center: tuple[float, float, float] | None = None
    target_radius: float | None = None
    distance_mm: float | None = None
    margin: float = 1.0
    key_light: tuple[float, float, float] = (0.35, 0.45, 1.0)
    light_space: str = "camera"
    key_intensity: float = 0.72
    ambient: float = 0.28
    specular: float = 0.10
    shininess: float = 24.0
    rim: float = 0.06
    shading: str = "smooth"
    antialias: bool = True

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 8192:
                raise ConfigError(f"{name}: expected an integer in 1..8192, got {v!r}")
        if self.width * self.height > MAX_PIXELS:  # 4x multisampled RGBA + depth: about 1 GB there
            raise ConfigError(f"width × height: expected at most {MAX_PIXELS} pixels (7680 × 4320), "
                              f"got {self.width} × {self.height}")
        self.yfov_deg = check_float("yfov_deg", self.yfov_deg, 1.0, 150.0)
        bg = np.asarray(self.background, dtype=np.float64)
        if (bg.shape != (3,) or not np.all((bg >= 0) & (bg <= 1))
                or any(isinstance(v, bool) for v in np.ravel(np.asarray(self.background, dtype=object)))):
            raise ConfigError(f"background: expected 3 numbers in [0, 1], got {self.background!r}")
        if isinstance(self.camera, str):
            if self.camera not in NAMED_CAMERAS:
                raise ConfigError(f"camera: expected one of {tuple(NAMED_CAMERAS)}, a number "
                                  f"(azimuth deg) or a 4x4 pose, got {self.camera!r}")
        elif isinstance(self.camera, (int, float)) and not isinstance(self.camera, bool):
            if not math.isfinite(self.camera):
                raise ConfigError(f"camera: expected a finite azimuth, got {self.camera!r}")
        else:
            pose = np.asarray(self.camera, dtype=np.float64)
            if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
                raise ConfigError(f"camera: expected a (4, 4) finite pose, got shape "
                                  f"{pose.shape}")
            rot = pose[:3, :3]
            if (not np.allclose(rot.T @ rot, np.eye(3), atol=1e-4)
                    or np.linalg.det(rot) < 0 or not np.allclose(pose[3], [0, 0, 0, 1])):
                raise ConfigError("camera: expected a rigid camera-to-world pose (orthonormal "
                                  "rotation, det +1, last row 0 0 0 1), got another 4x4 matrix")
        self.elevation_deg = check_float("elevation_deg", self.elevation_deg, -89.0, 89.0)
        if self.target_center is not None:
            _vec3("target_center", self.target_center)
        for name in ("target_radius", "distance_mm"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v))):
                raise ConfigError(f"{name}: expected a positive number of mm or None, got {v!r}")
        self.margin = check_float("margin", self.margin, 0.2, 10.0)
        kl = _vec3("key_light", self.key_light)
        if np.linalg.norm(kl) < 1e-9:
            raise ConfigError(f"key_light: expected a non-zero direction, got {self.key_light!r}")
        if self.light_space not in ("camera", "world"):
            raise ConfigError(f"light_space: expected 'camera' or 'world', "
                              f"got {self.light_space!r}")
        for name in ("key_intensity", "ambient", "specular", "rim"):
            setattr(self, name, check_float(name, getattr(self, name), 0.0, 4.0))
        self.shininess = check_float("shininess", self.shininess, 1.0, 512.0)
        if not isinstance(self.antialias, bool):
            raise ConfigError(f"antialias: expected True or False, got {self.antialias!r}")
        if self.shading not in _SHADING_MODES:
            raise ConfigError(f"shading: expected one of {_SHADING_MODES}, got {self.shading!r}")

    @property
    def background_u8(self) -> np.ndarray:
        """(3,) uint8: the background as it appears in rendered images."""
        return np.round(np.asarray(self.background, dtype=np.float64) * 255).astype(np.uint8)


def _look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    z = eye - target
    z = z / np.linalg.norm(z)
    x = np.cross(np.asarray(up, dtype=np.float64), z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
    return pose


def camera_pose(settings: RenderSettings, center: np.ndarray, radius: float) -> np.ndarray:
    """(4, 4) camera-to-world pose for ``settings.camera`` looking at the framing target."""
    if not isinstance(settings.camera, (str, int, float)):
        return np.asarray(settings.camera, dtype=np.float64)
    az = NAMED_CAMERAS[settings.camera] if isinstance(settings.camera, str) else settings.camera
    az, el = math.radians(float(az)), math.radians(float(settings.elevation_deg))
    dist = _camera_distance(settings, radius)
    direction = np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
    return _look_at(center + dist * direction, center)


def _camera_distance(settings: RenderSettings, radius: float) -> float:
    if settings.distance_mm is not None:
        return float(settings.distance_mm)
    half_y = math.radians(settings.yfov_deg) / 2
    half_x = math.atan(math.tan(half_y) * settings.width / settings.height)
    return settings.margin * radius / math.sin(min(half_x, half_y))
