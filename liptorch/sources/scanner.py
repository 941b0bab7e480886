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

The range image itself and its ``.npz`` file: :mod:`liptorch.io.rangeimage` (a data type the fit
reads too).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np
import trimesh

from ..errors import ConfigError, ScanError
from ..io.rangeimage import (DEFAULT_MAX_JUMP_MM, MAX_RAYS, UNITS, RangeImage,  # noqa: F401
                            check_frame, check_positive, check_vec3, load_range_image)

log = logging.getLogger(__name__)

#: Rays start this far (mm) outside the mesh's largest distance from the axis.
RAY_MARGIN_MM = 10.0
__all__ = ["DEFAULT_MAX_JUMP_MM", "RangeImage", "ScanSettings", "load_range_image", "scan_mesh", "virtual_scan"]


# --------------------------------------------------------------------------- helpers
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
        o, d, f = check_frame(self.axis_origin, self.axis_direction, self.front)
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
