"""Synthetic speaker: building one speaker, writing its files and scanning it."""
from __future__ import annotations

import logging
import json
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh

from ...errors import ConfigError
from ...io.outputs import atomic_path, write_text_atomic
from ..scanner import ScanSettings, virtual_scan
from .mouth import MouthGeometry, cyl_to_world
from .params import (
    AXIS_DIRECTION, AXIS_ORIGIN, Articulation, CONTOUR_FORMAT, FRONT, SpeakerParams, check_articulation,
    check_params,
)
from .texture import make_texture
from .topology import contour_columns, contour_rows, grid_vertices, grid_topology

log = logging.getLogger(__name__)

__all__ = ["SynthSpeaker", "default_scan_settings", "make_speaker", "write_speaker"]


# --------------------------------------------------------------------------- the speaker
@dataclass(eq=False)
class SynthSpeaker:
    """One synthetic speaker with its exact ground truth.

    gt: the whole face mesh (mm) including the true inner lip surfaces and the mouth cavity.
    contours: the ``liptorch-contours/1`` document (inner contours with noise mostly in depth).
    texture: (H, W, 3) uint8 cylindrical texture; texture_map: ``{"theta_range_deg": [lo, hi],
    "z_range_mm": [lo, hi]}`` with u = (θ − lo)/(hi − lo) left → right, v = (z − lo)/(hi − lo)
    bottom → top (image row 0 is the top).  axis_origin, axis_direction, front: (3,) float.
    true_inner_upper / true_inner_lower: (Ni, 3) noise-free inner contours (lip margins, on gt).
    lip_mask: (V,) bool, the gt vertices of both lip surfaces (visible and inside);
    lip_inside_mask: (V,) bool, lip vertices beyond the margin (inside the mouth);
    cavity_mask: (V,) bool, the mouth's floor, back wall and ceiling.
    """

    params: SpeakerParams
    gt: trimesh.Trimesh
    contours: dict
    texture: np.ndarray
    texture_map: dict
    axis_origin: np.ndarray
    axis_direction: np.ndarray
    front: np.ndarray
    true_inner_upper: np.ndarray
    true_inner_lower: np.ndarray
    lip_mask: np.ndarray
    lip_inside_mask: np.ndarray
    cavity_mask: np.ndarray
    _mouth: MouthGeometry = field(repr=False)

    @property
    def corner_theta(self) -> tuple[float, float]:
        """θ (rad) of the right and left mouth corners."""
        return (-self._mouth.alpha, self._mouth.alpha)

    def _theta_array(self, theta, name="theta") -> np.ndarray:
        try:
            th = np.asarray(theta, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError(f"{name}: expected angles in radians, got {theta!r}") from None
        if not np.isfinite(th).all():
            raise ConfigError(f"{name}: expected finite angles, got {theta!r}")
        return th

    def contour_heights(self, theta) -> dict:
        """Heights (mm along the axis) of the four contours at angles theta: (N,) rad → dict of (N,).

        Keys ``outer_upper``, ``outer_lower``, ``inner_upper``, ``inner_lower``; NaN outside the
        mouth corners (outer) or outside the inner corners (inner).
        """
        th = self._theta_array(theta)
        x = self._mouth.x_of(th)
        out = self._mouth.heights(x)
        outer_ok = (x >= 0) & (x <= 1)
        inner_ok = (x >= self._mouth.x_inset) & (x <= 1 - self._mouth.x_inset)
        return {k: np.where(outer_ok if k.startswith("outer") else inner_ok, v, np.nan) for k, v in out.items()}

    def back_wall_r(self, theta) -> np.ndarray:
        """Distance (mm) of the mouth's back wall from the axis at angles theta: (N,) → (N,); NaN outside."""
        th = self._theta_array(theta)
        x = self._mouth.x_of(th)
        ok = (x > 0) & (x < 1)
        r = np.full(th.shape, np.nan)
        if ok.any():
            r[ok] = self._mouth.section_frame(x[ok])["rho_back"]
        return r

    def margin_r(self, theta) -> np.ndarray:
        """Distance (mm) of the lip margins (shared by both lips) from the axis: (N,) rad → (N,); NaN outside."""
        th = self._theta_array(theta)
        x = self._mouth.x_of(th)
        ok = (x > 0) & (x < 1)
        r = np.full(th.shape, np.nan)
        if ok.any():
            r[ok] = self._mouth.section_frame(x[ok])["rho_m"]
        return r

    def true_profile(self, lip: str, theta: float, n: int = 64) -> np.ndarray:
        """(n, 3) points of the true lip section at angle theta (rad), equally spaced in arc length.

        From the outer contour (on the face) over the lip margin to the deepest inside point.
        ``lip``: "upper" or "lower"; theta strictly between the mouth corners.
        """
        if lip not in ("upper", "lower"):
            raise ConfigError(f"lip: expected 'upper' or 'lower', got {lip!r}")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
            raise ConfigError(f"n: expected an integer >= 2, got {n!r}")
        th = float(self._theta_array(theta))
        x = float(self._mouth.x_of(th))
        if not 0 < x < 1:
            raise ConfigError(f"theta: expected an angle strictly between the mouth corners "
                              f"({-self._mouth.alpha:.4f}, {self._mouth.alpha:.4f}) rad, got {th:.4f}")
        fr = self._mouth.section_frame(np.array([x]))
        rho, h = self._mouth.lip_section(fr, lip, segments=(200, 400, 300, 300))
        pts = cyl_to_world(rho[0], th, h[0])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        q = np.linspace(0, s[-1], n)
        return np.stack([np.interp(q, s, pts[:, i]) for i in range(3)], 1)


def make_speaker(params: SpeakerParams | None = None, articulation: Articulation | None = None) -> SynthSpeaker:
    """Build the synthetic speaker of ``params`` (default: seed 0).  Deterministic.

    ``articulation`` (default :meth:`Articulation.from_params`, the speaker's own posture) poses
    the whole speaker (mesh, contours, texture, truth); ``gt`` always has the vertices and
    triangles of :func:`synth_face` for the same speaker and articulation.
    """
    params = check_params(params)
    art = Articulation.from_params(params) if articulation is None else check_articulation(articulation)
    t0 = time.perf_counter()
    m = MouthGeometry(params, art)
    topo = grid_topology()
    vgrid = grid_vertices(m)
    gt = trimesh.Trimesh(vgrid.reshape(-1, 3)[topo.used], topo.faces.copy(), process=False)
    lip_mask, lip_inside, cavity = (topo.lip_mask.copy(), topo.lip_inside_mask.copy(), topo.cavity_mask.copy())

    # --- contours
    cols_outer, cols_inner = contour_columns(m.k_inset)
    rows = contour_rows(topo)
    outer_upper = vgrid[cols_outer, rows["outer_upper"]]
    outer_lower = vgrid[cols_outer, rows["outer_lower"]]
    true_iu = vgrid[cols_inner, rows["inner_upper"]]
    true_il = vgrid[cols_inner, rows["inner_lower"]]

    rng = np.random.default_rng([params.seed, 0xC047])
    noisy = []
    for true in (true_iu, true_il):
        r_ = np.hypot(true[:, 0], true[:, 2])
        th_ = np.arctan2(true[:, 0], true[:, 2])
        noisy.append([r_ + rng.normal(0, params.contour_noise_r_mm, len(r_)),
                      th_ + rng.normal(0, params.contour_noise_tz_mm, len(r_)) / r_,
                      true[:, 1] + rng.normal(0, params.contour_noise_tz_mm, len(r_))])
    (ru_n, tu_n, zu_n), (rl_n, tl_n, zl_n) = noisy
    for e in (0, -1):  # the inner corners are shared
        rl_n[e], tl_n[e], zl_n[e] = ru_n[e], tu_n[e], zu_n[e]
    cross = zu_n < zl_n
    mid = 0.5 * (zu_n + zl_n)
    zu_n, zl_n = np.where(cross, mid, zu_n), np.where(cross, mid, zl_n)
    inner_upper = cyl_to_world(ru_n, tu_n, zu_n)
    inner_lower = cyl_to_world(rl_n, tl_n, zl_n)

    texture, texture_map = make_texture(m, params)
    r6 = lambda a: np.round(np.asarray(a, dtype=np.float64), 6).tolist()  # noqa: E731
    contours = {
        "format": CONTOUR_FORMAT, "units": "mm",
        "axis": {"origin": list(AXIS_ORIGIN), "direction": list(AXIS_DIRECTION), "front": list(FRONT)},
        "outer_upper": r6(outer_upper), "outer_lower": r6(outer_lower),
        "inner_upper": r6(inner_upper), "inner_lower": r6(inner_lower),
        "texture": texture_map,
    }
    log.debug("synthetic speaker seed %d: %d vertices, %d triangles, %.2f s", params.seed, len(gt.vertices),
              len(gt.faces), time.perf_counter() - t0)
    return SynthSpeaker(params=params, gt=gt, contours=contours, texture=texture, texture_map=texture_map,
                        axis_origin=np.array(AXIS_ORIGIN), axis_direction=np.array(AXIS_DIRECTION),
                        front=np.array(FRONT), true_inner_upper=true_iu, true_inner_lower=true_il,
                        lip_mask=lip_mask, lip_inside_mask=lip_inside, cavity_mask=cavity, _mouth=m)


def default_scan_settings(speaker: SynthSpeaker, noise_mm: float = 0.1) -> ScanSettings:
    """The face-restricted scan of :func:`write_speaker`: 0.7°, 0.6 mm, θ ±100°, z −70 … 90 mm."""
    return ScanSettings(axis_origin=tuple(speaker.axis_origin), axis_direction=tuple(speaker.axis_direction),
                        front=tuple(speaker.front), dtheta_deg=0.7, dz_mm=0.6, noise_mm=noise_mm,
                        seed=speaker.params.seed, theta_range_deg=(-100.0, 100.0), z_range_mm=(-70.0, 90.0))


def write_speaker(speaker: SynthSpeaker, out_dir: str | os.PathLike, scan_settings: ScanSettings | None = None,
                  noise_mm: float | None = None) -> dict[str, Path]:
    """Write ``scan.ply``, ``gt.ply``, ``contours.json`` and ``texture.png`` into ``out_dir``, atomically.

    scan.ply is the triangulated :func:`~liptorch.sources.scanner.virtual_scan` of ``speaker.gt`` with
    ``scan_settings`` (default :func:`default_scan_settings`); ``noise_mm`` (if given) replaces
    its range noise (default 0.1 mm).  Returns ``{"scan", "gt", "contours", "texture"}`` → path.
    """
    from PIL import Image

    if not isinstance(speaker, SynthSpeaker):
        raise ConfigError(f"speaker: expected a SynthSpeaker, got {type(speaker).__name__}")
    if scan_settings is None:
        scan_settings = default_scan_settings(speaker, 0.1 if noise_mm is None else noise_mm)
    elif not isinstance(scan_settings, ScanSettings):
        raise ConfigError(f"scan_settings: expected a ScanSettings, got {type(scan_settings).__name__}")
    elif noise_mm is not None:
        scan_settings = replace(scan_settings, noise_mm=noise_mm)
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"scan": out / "scan.ply", "gt": out / "gt.ply", "contours": out / "contours.json",
             "texture": out / "texture.png"}
    scan = virtual_scan(speaker.gt, scan_settings).to_mesh(scan_settings.max_jump_mm)
    for key, mesh in (("scan", scan), ("gt", speaker.gt)):
        with atomic_path(paths[key]) as tmp:
            mesh.export(tmp, file_type="ply")
    write_text_atomic(paths["contours"], json.dumps(speaker.contours, indent=1) + "\n")
    with atomic_path(paths["texture"]) as tmp:
        Image.fromarray(speaker.texture, "RGB").save(tmp, format="PNG", compress_level=3)
    log.info("synthetic speaker seed %d written to %s (%.2f s)", speaker.params.seed, out, time.perf_counter() - t0)
    return paths
