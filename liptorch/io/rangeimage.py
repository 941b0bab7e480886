"""The range image r(θ, z) of a cylindrical laser scan, and its ``.npz`` file.

The data type the virtual scanner (:mod:`liptorch.sources.scanner`) makes and the fit
(:mod:`liptorch.fitting.scanio`) reads, so neither stage imports the other.

Frame (the same as :mod:`liptorch.geometry.cylinder`): ``up`` = axis direction, ``front`` = direction from
the axis toward the face (θ = 0 there), ``side = up × front``; a point at (r, θ, z) is
``origin + z·up + r·(cos θ·front + sin θ·side)``.  Units: millimetres, θ in radians.

Range image files (``.npz``): keys ``r`` (Nθ, Nz) mm with NaN where nothing was hit, ``theta``
(Nθ,) radians increasing, ``z`` (Nz,) mm increasing, ``axis_origin`` (3,), ``axis_direction``
(3,), ``front`` (3,), ``units`` ("mm").  On reading, ``axis`` of shape (2, 3) = [origin,
direction] (or (3, 3) = [origin, direction, front]) is accepted instead of the three axis keys,
and ``units`` may be "mm", "cm" or "m" (r, z and the origin are converted to mm).
"""
from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ..errors import ConfigError, ScanError
from .outputs import atomic_path

log = logging.getLogger(__name__)

#: Default largest range difference (mm) between two grid neighbours that :meth:`RangeImage.to_mesh`
#: still joins by a triangle; larger jumps (the lip margin in front of the mouth's back wall, a nose
#: side seen edge-on) become cuts.
DEFAULT_MAX_JUMP_MM = 3.0
UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
#: Largest range image (θ steps × z steps) a scan makes or a file may hold: 4 million rays
#: (the default 0.7° × 0.6 mm scan of a head is about 10^5).
MAX_RAYS = 4_000_000

__all__ = ["DEFAULT_MAX_JUMP_MM", "MAX_RAYS", "RangeImage", "UNITS", "load_range_image"]


# --------------------------------------------------------------------------- helpers
def check_vec3(name: str, value, error=ConfigError) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{name}: expected 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not np.isfinite(v).all():
        raise error(f"{name}: expected 3 finite numbers, got {np.asarray(value).tolist()!r}")
    return v


def check_frame(origin, direction, front, error=ConfigError) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated (origin, unit up, unit front ⟂ up), each (3,) float64."""
    o = check_vec3("axis_origin", origin, error)
    d = check_vec3("axis_direction", direction, error)
    f = check_vec3("front", front, error)
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        raise error(f"axis_direction: expected a non-zero vector, got {d.tolist()}")
    d = d / n
    f = f - float(f @ d) * d
    fn = float(np.linalg.norm(f))
    if fn < 1e-9:
        raise error(f"front: expected a direction not parallel to the axis {d.tolist()}, got {np.asarray(front).tolist()}")
    return o, d, f / fn


def check_positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number > 0, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{name}: expected a finite number > 0, got {value!r}")
    return v

# --------------------------------------------------------------------------- range image
@dataclass(eq=False)
class RangeImage:
    """A cylindrical range image r(θ, z).

    r: (Nθ, Nz) float64 mm, NaN where the ray hit nothing; theta: (Nθ,) radians, strictly
    increasing; z: (Nz,) mm along the axis from its origin, strictly increasing; axis_origin: (3,);
    axis_direction: (3,) (normalised on construction); front: (3,) (made ⟂ axis and unit).
    Invalid arrays raise :class:`ScanError`.
    """

    r: np.ndarray
    theta: np.ndarray
    z: np.ndarray
    axis_origin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    axis_direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))
    front: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    def __post_init__(self):
        self.r = np.array(self.r, dtype=np.float64)
        self.theta = np.array(self.theta, dtype=np.float64).reshape(-1)
        self.z = np.array(self.z, dtype=np.float64).reshape(-1)
        if self.r.ndim != 2:
            raise ScanError(f"r: expected a (Nθ, Nz) array, got shape {self.r.shape}")
        if self.r.shape != (len(self.theta), len(self.z)):
            raise ScanError(f"r: expected shape (len(theta), len(z)) = ({len(self.theta)}, {len(self.z)}), "
                            f"got {self.r.shape}")
        for name, a in (("theta", self.theta), ("z", self.z)):
            if len(a) < 1 or not np.isfinite(a).all():
                raise ScanError(f"{name}: expected at least one finite value, got {a.size} values "
                                f"({int((~np.isfinite(a)).sum())} not finite)")
            if len(a) > 1 and not (np.diff(a) > 0).all():
                raise ScanError(f"{name}: expected strictly increasing values, got a step of "
                                f"{float(np.diff(a).min()):.6g}")
        if np.isinf(self.r).any():
            raise ScanError(f"r: expected finite ranges or NaN, got {int(np.isinf(self.r).sum())} infinite values")
        if (self.r < 0).any():
            raise ScanError(f"r: expected ranges >= 0, got a minimum of {float(np.nanmin(self.r)):.6g}")
        o, d, f = check_frame(self.axis_origin, self.axis_direction, self.front, ScanError)
        self.axis_origin, self.axis_direction, self.front = o, d, f

    @property
    def side(self) -> np.ndarray:
        """(3,) ``axis_direction × front``: the direction of increasing θ at θ = 0."""
        return np.cross(self.axis_direction, self.front)

    @property
    def valid(self) -> np.ndarray:
        """(Nθ, Nz) bool: where a surface was hit."""
        return ~np.isnan(self.r)

    def points(self) -> np.ndarray:
        """(Nθ, Nz, 3) world coordinates (mm) of every grid node; NaN where nothing was hit."""
        radial = (np.cos(self.theta)[:, None] * self.front[None] + np.sin(self.theta)[:, None] * self.side[None])
        return (self.axis_origin[None, None] + self.z[None, :, None] * self.axis_direction[None, None]
                + self.r[:, :, None] * radial[:, None, :])

    def _wraps(self) -> bool:
        if len(self.theta) < 3:
            return False
        step = float(np.median(np.diff(self.theta)))
        return abs(self.theta[-1] + step - self.theta[0] - 2 * math.pi) < 1e-6 * max(1.0, step)

    def to_mesh(self, max_jump_mm: float = DEFAULT_MAX_JUMP_MM) -> trimesh.Trimesh:
        """Triangulate the grid: two triangles per grid cell, none across a gap.

        A triangle is kept only when its three nodes were hit and their ranges differ by at most
        ``max_jump_mm`` (mm); a cell with one missing corner keeps the one triangle it can.  Face
        normals point toward the scanner (away from the axis); unreferenced vertices are
        dropped.  A full 360° image is closed across θ.  Raises :class:`ScanError` when no
        triangle is left.
        """
        max_jump = check_positive("max_jump_mm", max_jump_mm)
        nt, nz = self.r.shape
        if nt < 2 or nz < 2:
            raise ScanError(f"r: expected at least a 2 × 2 grid to triangulate, got {nt} × {nz}")
        idx = np.arange(nt * nz).reshape(nt, nz)
        if self._wraps():
            idx = np.concatenate([idx, idx[:1]], 0)
        a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()  # (θ, z), (θ + 1, z)
        c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()  # (θ + 1, z + 1), (θ, z + 1)
        r = self.r.ravel()
        ok = ~np.isnan(r)
        # default diagonal a–c; where a or c is missing the b–d diagonal can still keep a triangle
        use_bd = ~(ok[a] & ok[c])
        t1 = np.where(use_bd[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
        t2 = np.where(use_bd[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
        tris = np.concatenate([t1, t2], 0)
        rt = r[tris]
        with np.errstate(invalid="ignore"):
            keep = ok[tris].all(1) & (np.ptp(rt, axis=1) <= max_jump)  # NaN spreads compare False
        tris = tris[keep]
        if len(tris) == 0:
            raise ScanError(f"range image: expected some neighbouring hits within {max_jump:g} mm to triangulate, "
                            f"got none ({int(ok.sum())} hits in {nt} × {nz})")
        used, inverse = np.unique(tris, return_inverse=True)
        verts = self.points().reshape(-1, 3)[used]
        mesh = trimesh.Trimesh(verts, inverse.reshape(-1, 3), process=False)
        log.debug("range image %d × %d → %d vertices, %d triangles", nt, nz, len(verts), len(tris))
        return mesh

    def save_npz(self, path: str | os.PathLike) -> Path:
        """Write the image as an ``.npz`` file (keys documented in the module), atomically."""
        path = Path(path)
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, r=self.r, theta=self.theta, z=self.z, axis_origin=self.axis_origin,
                         axis_direction=self.axis_direction, front=self.front, units=np.array("mm"))
        return path


def load_range_image(path: str | os.PathLike) -> RangeImage:
    """Read a range image ``.npz`` (see the module docstring); bad files raise :class:`ScanError`.

    The archive is checked before anything is read (:func:`liptorch.io.npzsafe.open_npz`: no
    pickles, declared sizes, zip bombs); ``r`` may hold at most :data:`MAX_RAYS` values.
    """
    from .npzsafe import open_npz

    path = Path(path)
    if not path.is_file():
        raise ScanError(f"range image: file not found: {path}")
    with open_npz(path, "range image", error=ScanError) as npz:
        for key, ndim in (("r", 2), ("theta", 1), ("z", 1)):
            if key in npz and (len(npz.shape(key)) != ndim or npz.dtype(key).kind not in "biuf"):
                raise ScanError(f"range image {path.name}: {key} must be a {ndim}-d array of numbers, got "
                                f"shape {npz.shape(key)} of {npz.dtype(key)}")
        if "r" in npz and int(np.prod(npz.shape("r"), dtype=np.int64)) > MAX_RAYS:
            raise ScanError(f"range image {path.name}: r has {npz.shape('r')} values, more than the limit of "
                            f"{MAX_RAYS} rays")
        for key in ("units", "axis", "axis_origin", "axis_direction", "front"):
            if key in npz and int(np.prod(npz.shape(key), dtype=np.int64)) > 16:
                raise ScanError(f"range image {path.name}: {key} must be small, got shape {npz.shape(key)}")
        data = {k: npz[k] for k in npz.files}
    for key in ("r", "theta", "z"):
        if key not in data:
            raise ScanError(f"range image {path.name}: missing key '{key}' (has {sorted(data)})")
    units = "mm"
    if "units" in data:
        u = data["units"]
        units = str(u.item()) if u.shape == () else str(u.tolist())
        if units not in UNITS:
            raise ScanError(f"units: expected one of {sorted(UNITS)}, got {units!r}")
    scale = UNITS[units]
    front = np.array([0.0, 0.0, 1.0])
    if "axis_origin" in data or "axis_direction" in data:
        for key in ("axis_origin", "axis_direction"):
            if key not in data:
                raise ScanError(f"range image {path.name}: missing key '{key}' (has {sorted(data)})")
        origin, direction = data["axis_origin"], data["axis_direction"]
        if "front" in data:
            front = data["front"]
    elif "axis" in data:
        axis = np.asarray(data["axis"])
        if axis.shape not in ((2, 3), (3, 3)):
            raise ScanError(f"axis: expected shape (2, 3) = [origin, direction] or (3, 3) with front, got {axis.shape}")
        origin, direction = axis[0], axis[1]
        front = axis[2] if axis.shape[0] == 3 else data.get("front", front)
    else:
        raise ScanError(f"range image {path.name}: missing key 'axis' or 'axis_origin'/'axis_direction' "
                        f"(has {sorted(data)})")
    for key in ("r", "theta", "z"):
        if not np.issubdtype(data[key].dtype, np.number):
            raise ScanError(f"{key}: expected numbers, got dtype {data[key].dtype}")
    try:
        origin = np.asarray(origin, dtype=np.float64)
    except (TypeError, ValueError):
        raise ScanError(f"axis_origin: expected 3 numbers, got {origin!r}") from None
    theta = np.asarray(data["theta"], dtype=np.float64)
    if theta.size and not (np.isfinite(theta).all() and theta.min() >= -2 * math.pi and theta.max() <= 2 * math.pi
                           and theta.max() - theta.min() <= 2 * math.pi):
        raise ScanError(f"range image {path.name}: theta must be radians within one turn (±2π, spanning at most "
                        f"2π), got {float(np.nanmin(theta)):.6g} … {float(np.nanmax(theta)):.6g}")
    image = RangeImage(r=data["r"].astype(np.float64) * scale, theta=data["theta"],
                       z=data["z"].astype(np.float64) * scale, axis_origin=origin * scale,
                       axis_direction=direction, front=front)
    if units != "mm":
        log.info("range image %s: converted from %s to mm", path.name, units)
    return image
