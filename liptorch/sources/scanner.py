"""A virtual Cyberware-style laser range scanner.

A Cyberware head scanner turns around a vertical axis and measures, for every angle θ and height
z, the distance r(θ, z) from the axis to the first surface it sees along a horizontal ray.  This
module does the same to a triangle mesh: for every grid node (θ, z) a ray starts outside the mesh,
perpendicular to the axis, and travels toward the axis; its FIRST hit gives r (plus Gaussian range
noise).  Surfaces that face away (the inside of the lips, the mouth behind them) are never seen,
which is exactly why the lip model has to invent them.

Frame (the same as :mod:`liptorch.geometry.cylinder`): ``up`` = axis direction, ``front`` = direction from
the axis toward the face (θ = 0 there), ``side = up × front``; a point at (r, θ, z) is
``origin + z·up + r·(cos θ·front + sin θ·side)``.  Units: millimetres, θ in radians inside
arrays (settings take degrees).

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
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ..errors import ConfigError, ScanError
from ..io.outputs import atomic_path

log = logging.getLogger(__name__)

#: Default largest range difference (mm) between two grid neighbours that :meth:`RangeImage.to_mesh`
#: still joins by a triangle; larger jumps (the lip margin in front of the mouth's back wall, a nose
#: side seen edge-on) become cuts.
DEFAULT_MAX_JUMP_MM = 3.0
#: Rays start this far (mm) outside the mesh's largest distance from the axis.
RAY_MARGIN_MM = 10.0
UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
#: Largest range image (θ steps × z steps) a scan makes or a file may hold: 4 million rays
#: (the default 0.7° × 0.6 mm scan of a head is about 10^5).
MAX_RAYS = 4_000_000

__all__ = ["DEFAULT_MAX_JUMP_MM", "RangeImage", "ScanSettings", "load_range_image", "scan_mesh", "virtual_scan"]


# --------------------------------------------------------------------------- helpers
def _vec3(name: str, value, error=ConfigError) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{name}: expected 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not np.isfinite(v).all():
        raise error(f"{name}: expected 3 finite numbers, got {np.asarray(value).tolist()!r}")
    return v


def _frame(origin, direction, front, error=ConfigError) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validated (origin, unit up, unit front ⟂ up), each (3,) float64."""
    o = _vec3("axis_origin", origin, error)
    d = _vec3("axis_direction", direction, error)
    f = _vec3("front", front, error)
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        raise error(f"axis_direction: expected a non-zero vector, got {d.tolist()}")
    d = d / n
    f = f - float(f @ d) * d
    fn = float(np.linalg.norm(f))
    if fn < 1e-9:
        raise error(f"front: expected a direction not parallel to the axis {d.tolist()}, got {np.asarray(front).tolist()}")
    return o, d, f / fn


def _positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a number > 0, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{name}: expected a finite number > 0, got {value!r}")
    return v


def _pair(name: str, value) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected a pair (lo, hi), got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        raise ConfigError(f"{name}: expected finite lo < hi, got {value!r}")
    return lo, hi


def _grid(lo: float, hi: float, step: float) -> np.ndarray:
    """lo, lo + step, ... up to hi (inclusive within 1e-9 of a step)."""
    n = int(math.floor((hi - lo) / step + 1e-9)) + 1
    return lo + step * np.arange(n, dtype=np.float64)


# --------------------------------------------------------------------------- settings
@dataclass
class ScanSettings:
    """Settings of :func:`virtual_scan`.

    axis_origin, axis_direction: the scanner's turning axis (3 numbers each, mm); stored
    normalised.  front: direction from the axis toward the face, θ = 0 there (its component along
    the axis is removed, then normalised).  dtheta_deg: angular step (degrees > 0).  dz_mm: step
    along the axis (mm > 0).  noise_mm: standard deviation of the Gaussian range noise (mm ≥ 0).
    seed: seed of the noise generator (int ≥ 0; same seed = same scan).  theta_range_deg: (lo, hi)
    degrees, within [-180, 180].  z_range_mm: (lo, hi) along the axis from its origin, None = the
    mesh's extent.  max_range_mm: rays start at this distance from the axis, so nothing farther
    out is seen; None = the mesh's largest distance from the axis + RAY_MARGIN_MM.  max_jump_mm:
    range difference between grid neighbours above which :func:`scan_mesh` cuts the surface.
    """

    axis_origin: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_direction: tuple[float, float, float] = (0.0, 1.0, 0.0)
    front: tuple[float, float, float] = (0.0, 0.0, 1.0)
    dtheta_deg: float = 0.7
    dz_mm: float = 0.6
    noise_mm: float = 0.1
    seed: int = 0
    theta_range_deg: tuple[float, float] = (-100.0, 100.0)
    z_range_mm: tuple[float, float] | None = None
    max_range_mm: float | None = None
    max_jump_mm: float = DEFAULT_MAX_JUMP_MM

    def __post_init__(self):
        o, d, f = _frame(self.axis_origin, self.axis_direction, self.front)
        self.axis_origin, self.axis_direction, self.front = (tuple(float(x) for x in v) for v in (o, d, f))
        from ..settings import check_float, check_int, check_optional_float

        # a step below 0.01 (degree / mm) is no scanner's; with a z range it bounds the rays
        self.dtheta_deg = check_float("dtheta_deg", self.dtheta_deg, 0.01, 90.0)
        self.dz_mm = check_float("dz_mm", self.dz_mm, 0.01, 100.0, unit="mm")
        self.noise_mm = check_float("noise_mm", self.noise_mm, 0.0, 50.0, unit="mm")
        self.seed = check_int("seed", self.seed, 0, 2**63 - 1)
        lo, hi = _pair("theta_range_deg", self.theta_range_deg)
        if lo < -180 or hi > 180:
            raise ConfigError(f"theta_range_deg: expected a range within [-180, 180], got {self.theta_range_deg!r}")
        self.theta_range_deg = (lo, hi)
        if self.z_range_mm is not None:
            self.z_range_mm = _pair("z_range_mm", self.z_range_mm)
            if self.z_range_mm[1] - self.z_range_mm[0] > 10000.0:
                raise ConfigError(f"z_range_mm: expected a range of at most 10 m, got {self.z_range_mm!r}")
            check_ray_count(self, *self.z_range_mm)
        self.max_range_mm = check_optional_float("max_range_mm", self.max_range_mm, 0.0, 10000.0, lo_open=True,
                                                 unit="mm")
        self.max_jump_mm = check_float("max_jump_mm", self.max_jump_mm, 0.0, 10000.0, lo_open=True, unit="mm")


def check_ray_count(settings: ScanSettings, zlo: float, zhi: float) -> None:
    """Refuse a grid of more than :data:`MAX_RAYS` rays (θ steps × z steps)."""
    lo, hi = settings.theta_range_deg
    n_theta = math.floor((hi - lo) / settings.dtheta_deg + 1e-9) + 1
    n_z = math.floor((zhi - zlo) / settings.dz_mm + 1e-9) + 1
    if n_theta * n_z > MAX_RAYS:
        raise ConfigError(f"dtheta_deg, dz_mm: expected a range image of at most {MAX_RAYS} rays, got "
                          f"{n_theta} θ steps × {n_z} z steps ({settings.dtheta_deg:g}° over {hi - lo:g}°, "
                          f"{settings.dz_mm:g} mm over {zhi - zlo:.4g} mm)")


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
        o, d, f = _frame(self.axis_origin, self.axis_direction, self.front, ScanError)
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
        max_jump = _positive("max_jump_mm", max_jump_mm)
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
    from ..io.npzsafe import open_npz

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


# --------------------------------------------------------------------------- scanning
def _check_mesh(mesh) -> None:
    if not isinstance(mesh, trimesh.Trimesh):
        raise ScanError(f"mesh: expected a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ScanError(f"mesh: expected triangles to scan, got {len(mesh.vertices)} vertices and {len(mesh.faces)} faces")
    bad = ~np.isfinite(np.asarray(mesh.vertices)).all(1)
    if bad.any():
        raise ScanError(f"mesh: expected finite vertex coordinates, got {int(bad.sum())} vertices with NaN/inf "
                        f"(first: {int(np.flatnonzero(bad)[0])})")


def virtual_scan(mesh: trimesh.Trimesh, settings: ScanSettings | None = None) -> RangeImage:
    """Scan ``mesh`` (vertices (V, 3) mm, faces (F, 3)) like a Cyberware scanner.

    One horizontal ray per (θ, z) grid node, from ``max_range_mm`` (or just outside the mesh)
    toward the axis; the first hit before the axis gives r = its distance from the axis, plus
    N(0, noise_mm²) range noise drawn from ``settings.seed``.  Returns a :class:`RangeImage` whose
    θ grid is ``theta_range_deg[0] + k·dtheta_deg`` (a full turn leaves out the repeated last
    column, so :meth:`RangeImage.to_mesh` closes it) and z grid ``z_lo + k·dz_mm``.
    """
    settings = ScanSettings() if settings is None else settings
    if not isinstance(settings, ScanSettings):
        raise ConfigError(f"settings: expected a ScanSettings, got {type(settings).__name__}")
    _check_mesh(mesh)
    t0 = time.perf_counter()
    o, up, front = (np.asarray(v, dtype=np.float64) for v in (settings.axis_origin, settings.axis_direction, settings.front))
    side = np.cross(up, front)
    rel = np.asarray(mesh.vertices, dtype=np.float64) - o
    along = rel @ up
    radial_dist = np.linalg.norm(rel - along[:, None] * up, axis=1)
    if settings.z_range_mm is None:
        zlo, zhi = float(along.min()), float(along.max())
    else:
        zlo, zhi = settings.z_range_mm
    n_theta = math.floor((settings.theta_range_deg[1] - settings.theta_range_deg[0]) / settings.dtheta_deg + 1e-9) + 1
    n_z = math.floor((zhi - zlo) / settings.dz_mm + 1e-9) + 1 if math.isfinite(zhi - zlo) else math.inf
    if n_theta * n_z > MAX_RAYS:
        raise ConfigError(f"dtheta_deg, dz_mm: expected a range image of at most {MAX_RAYS} rays, got "
                          f"{n_theta} θ steps × {n_z} z steps = {n_theta * n_z:.3g} rays "
                          f"({settings.dtheta_deg:g}° over {settings.theta_range_deg}, {settings.dz_mm:g} mm over "
                          f"{zhi - zlo:.4g} mm)")
    theta_deg = _grid(*settings.theta_range_deg, settings.dtheta_deg)
    if len(theta_deg) > 1 and theta_deg[-1] >= theta_deg[0] + 360.0 - 1e-9:
        theta_deg = theta_deg[:-1]  # a full turn: the last column would repeat the first
    theta = np.radians(theta_deg)
    z = _grid(zlo, zhi, settings.dz_mm)
    r_start = settings.max_range_mm if settings.max_range_mm is not None else float(radial_dist.max()) + RAY_MARGIN_MM

    radial = np.cos(theta)[:, None] * front[None] + np.sin(theta)[:, None] * side[None]  # (Nθ, 3)
    origins = (o[None, None] + z[None, :, None] * up[None, None] + r_start * radial[:, None, :]).reshape(-1, 3)
    directions = np.broadcast_to(-radial[:, None, :], (len(theta), len(z), 3)).reshape(-1, 3)
    if not trimesh.ray.has_embree:
        log.warning("embreex not available: ray casting uses trimesh's slow pure-numpy intersector")
    locations, index_ray, _ = mesh.ray.intersects_location(origins, directions, multiple_hits=False)
    r = np.full(len(origins), np.nan)
    if len(index_ray):
        hit_rel = locations - o
        t_along = np.einsum("ij,ij->i", locations - origins[index_ray], directions[index_ray])
        dist = np.linalg.norm(hit_rel - (hit_rel @ up)[:, None] * up, axis=1)
        before_axis = t_along <= r_start + 1e-9
        r[index_ray[before_axis]] = dist[before_axis]
    r = r.reshape(len(theta), len(z))
    if settings.noise_mm > 0:
        noise = np.random.default_rng(settings.seed).normal(0.0, settings.noise_mm, size=r.shape)
        r = np.where(np.isnan(r), np.nan, np.maximum(r + noise, 0.0))
    hits = int((~np.isnan(r)).sum())
    if hits == 0:
        log.warning("virtual scan: no ray hit the mesh (θ %s°, z %.1f..%.1f mm)", settings.theta_range_deg, zlo, zhi)
    log.debug("virtual scan: %d × %d rays, %d hits, %.2f s", len(theta), len(z), hits, time.perf_counter() - t0)
    return RangeImage(r=r, theta=theta, z=z, axis_origin=o, axis_direction=up, front=front)


def scan_mesh(mesh: trimesh.Trimesh, settings: ScanSettings | None = None) -> trimesh.Trimesh:
    """``virtual_scan(mesh, settings).to_mesh(settings.max_jump_mm)``: the scan as a triangle mesh."""
    settings = ScanSettings() if settings is None else settings
    return virtual_scan(mesh, settings).to_mesh(settings.max_jump_mm)
