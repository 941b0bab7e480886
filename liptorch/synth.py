"""The built-in synthetic speaker: a smooth face whose lips roll into the mouth, with exact truth.

Frame: the scanner axis is the y axis through the origin (``direction`` (0, 1, 0)), the face
looks toward +z (``front`` (0, 0, 1)), x is the speaker's left; θ = atan2(x, z), z_cyl = y.
The mouth centre (between the lips) is at y = 0.  Units: mm.

Geometry (all in the cylindrical half-plane of one θ, coordinates (ρ, h) = (distance from the
axis, height)):

* The face is a smooth height field ρ = r_face(θ, h): a rounded head of radius
  ``head_radius_mm`` with Gaussian nose, chin, cheeks, brow and eye sockets, and a skin roll that
  rises toward the vermilion border (half of the lip protrusion).
* Each lip section (upper and lower, for every θ between the mouth corners) runs from the outer
  contour O (vermilion border, on the face) forward over the lip to the lip margin M (the point
  nearest the opening: what a scanner sees as the inner contour), then back into the mouth and
  down (lower lip) / up (upper lip) to the deepest point E, ``inner_depth_mm`` behind O.  The
  curve family is NOT a B-spline: O → front → M → back is a superellipse |Δρ/a|^n + |Δh/b|^n = 1
  (exponent ``upper_exponent`` / ``lower_exponent`` in [2, 5], non-integer by default; semi-axes
  differ per quadrant, the curve stays C¹) centred on the margin's ρ, and back → E is a quarter ellipse that leaves
  the superellipse tangentially.  Upper and lower margins share their ρ, so closed lips touch.
* Behind the lips is the mouth cavity: a floor from E(lower) inward, a back wall about
  ``inner_depth_mm + 20`` mm behind the lips, a ceiling back to E(upper).  Rays through the
  opening hit the back wall.  Toward the corners every size tapers to zero, so both outer
  contours meet at the same point.

The whole surface is one structured grid (θ columns × a simple polyline per column: face below,
lower lip, cavity, upper lip, face above), so triangles are consistently oriented (normals toward
the air) and the lips never cross (the lower lip stays below its margin, the upper above its
own); the lips' and cavity's rows collapse to one point per column outside the mouth.

Mouth shape along the mouth (normalised position x = 0 at the speaker's right corner (−x, smaller
θ) to 1 at the left corner): mouth line h0 = corner_lift·(2x − 1)²; opening
g = opening·sin(πx')^0.7 between the inner corners (x' = (x − inset)/(1 − 2·inset)); margins
h0 ± g/2; upper border = upper margin + sin(πx)^0.8·(upper height + Cupid's bow), bow =
bow_depth·(1 − exp(−((x − ½)/0.075)²)); lower border = lower margin − sin(πx)^0.7·lower height.
"""
from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import trimesh

from .errors import ConfigError
from .fileio import atomic_path, write_text_atomic
from .scanner import ScanSettings, virtual_scan

log = logging.getLogger(__name__)

__all__ = ["SpeakerParams", "SynthSpeaker", "default_scan_settings", "make_speaker", "write_speaker"]

CONTOUR_FORMAT = "liptorch-contours/1"
AXIS_ORIGIN = (0.0, 0.0, 0.0)
AXIS_DIRECTION = (0.0, 1.0, 0.0)
FRONT = (0.0, 0.0, 1.0)

# ground-truth mesh extent and resolution
THETA_MAX_DEG = 120.0  #: the face mesh spans θ ∈ [−120°, 120°]
H_RANGE_MM = (-80.0, 100.0)  #: and heights (y) −80 … 100 mm
FACE_DTHETA_DEG = 0.8  #: column spacing away from the mouth
MOUTH_STEPS = 180  #: mouth columns at x = k / 180 (plus a few refined ones at the corners)
N_FACE_BELOW, N_FACE_ABOVE = 80, 110  #: face vertices per column below / above the lips
LIP_SEGMENTS = (8, 14, 10, 8)  #: O→front, front→M, M→back, back→E (vertices per segment)
CAVITY_SEGMENTS = (5, 8, 5)  #: floor, back wall, ceiling
CONTOUR_STRIDE = 3  #: contour points every 3rd mouth step (61 outer points)

# shape constants
SKIN_ROLL = 0.5  #: fraction of the lip protrusion that the skin rises toward the vermilion border
SKIN_ROLL_DECAY_MM = 3.5
KAPPA = 0.45  #: share of the visible lip height between the most protruding point and the margin
DESCENT = 0.7  #: height of the inner quarter ellipse, in visible lip heights
BACK_WALL_EXTRA_MM = 20.0
BOW_WIDTH = 0.075

# texture
TEXTURE_SIZE = (900, 1440)  #: (H, W) pixels: 5 px/mm in z, 6 px/degree in θ


# --------------------------------------------------------------------------- parameters
_RANGES = {  # allowed (not sampled) ranges, for validation
    "mouth_width_mm": (20.0, 90.0), "upper_lip_height_mm": (2.0, 20.0), "lower_lip_height_mm": (2.0, 20.0),
    "upper_lip_protrusion_mm": (0.5, 10.0), "lower_lip_protrusion_mm": (0.5, 10.0), "bow_depth_mm": (0.0, 5.0),
    "opening_mm": (0.0, 25.0), "head_radius_mm": (50.0, 150.0), "inner_depth_mm": (6.0, 30.0),
    "corner_lift_mm": (-5.0, 5.0), "upper_exponent": (2.0, 5.0), "lower_exponent": (2.0, 5.0),
    "inner_corner_inset": (1.0 / MOUTH_STEPS, 0.2), "contour_noise_r_mm": (0.0, 5.0),
    "contour_noise_tz_mm": (0.0, 2.0),
}


@dataclass
class SpeakerParams:
    """Shape of one synthetic speaker (mm unless noted).  The defaults are seed 0's "average" speaker.

    mouth_width_mm: corner-to-corner distance.  upper/lower_lip_height_mm: visible vermilion
    height at the middle (outer to inner contour, along the axis).  upper/lower_lip_protrusion_mm:
    how far the lip's most forward point lies in front of the bare face at its border (half of it
    is a skin roll, half the lip proper).  bow_depth_mm: depth of the Cupid's bow notch.
    opening_mm: gap between the lip margins at the middle (0 = closed, lips touching).
    head_radius_mm: face radius about the axis.  inner_depth_mm: depth of the inner lip surface
    behind the outer contour at the middle (the paper's d_c).  corner_lift_mm: height of the
    corners above the mouth centre.  upper/lower_exponent: superellipse exponents (> 2) of the lip
    sections.  inner_corner_inset: distance of each inner corner from its outer corner, as a
    fraction of the mouth (rounded to 1/180).  contour_noise_r_mm / contour_noise_tz_mm: standard
    deviations of the inner contour's noise in depth (r) and in (θ, z).  seed: seeds the noise.
    """

    seed: int = 0
    mouth_width_mm: float = 51.0
    upper_lip_height_mm: float = 8.0
    lower_lip_height_mm: float = 10.0
    upper_lip_protrusion_mm: float = 4.0
    lower_lip_protrusion_mm: float = 4.5
    bow_depth_mm: float = 1.2
    opening_mm: float = 3.0
    head_radius_mm: float = 82.0
    inner_depth_mm: float = 12.0
    corner_lift_mm: float = 0.5
    upper_exponent: float = 2.4
    lower_exponent: float = 2.3
    inner_corner_inset: float = 0.06
    contour_noise_r_mm: float = 0.7
    contour_noise_tz_mm: float = 0.1

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ConfigError(f"seed: expected an integer >= 0, got {self.seed!r}")
        self.seed = int(self.seed)
        for name, (lo, hi) in _RANGES.items():
            value = getattr(self, name)
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise ConfigError(f"{name}: expected a number in [{lo:g}, {hi:g}], got {value!r}") from None
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"{name}: expected a number in [{lo:g}, {hi:g}], got {value!r}")
            setattr(self, name, v)

    @classmethod
    def from_seed(cls, seed: int) -> "SpeakerParams":
        """Seed 0: the default "average" speaker (mouth 3 mm open); other seeds: random speakers.

        Sampled ranges: width 45–58, upper height 6–10, lower height 8–12, protrusions 2–6, bow
        0–2.5, opening 0 (a quarter of the seeds) or 0.5–12, head radius 75–90, inner depth 10–15,
        corner lift ±1.5, exponents 2.1–3.0, inner corner inset 0.03–0.08.
        """
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ConfigError(f"seed: expected an integer >= 0, got {seed!r}")
        if seed == 0:
            return cls()
        rng = np.random.default_rng([int(seed), 0x11B5])
        u = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
        closed = rng.uniform() < 0.25
        return cls(
            seed=int(seed), mouth_width_mm=u(45, 58), upper_lip_height_mm=u(6, 10), lower_lip_height_mm=u(8, 12),
            upper_lip_protrusion_mm=u(2, 6), lower_lip_protrusion_mm=u(2, 6), bow_depth_mm=u(0, 2.5),
            opening_mm=0.0 if closed else u(0.5, 12), head_radius_mm=u(75, 90), inner_depth_mm=u(10, 15),
            corner_lift_mm=u(-1.5, 1.5), upper_exponent=u(2.1, 3.0), lower_exponent=u(2.1, 3.0),
            inner_corner_inset=u(0.03, 0.08),
        )

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# --------------------------------------------------------------------------- analytic model
def _g(v, s):
    return np.exp(-0.5 * (v / s) ** 2)


def _face_base(theta, h, radius: float):
    """Bare face radius ρ (mm) at (θ rad, h mm), any broadcastable shapes."""
    r = radius * (1.0 - 0.12 * (1.0 - np.cos(theta)))
    r = r * np.sqrt(np.clip(1.0 - (h / (2.4 * radius)) ** 2, 0.2, None))
    r = r + 5.0 * _g(theta, 0.32) * _g(h + 3.0, 20.0)  # muzzle
    r = r + 17.0 * _g(theta, 0.10) * _g(h - 34.0, 8.0)  # nose
    r = r + 7.0 * _g(theta, 0.085) * _g(h - 52.0, 10.0)  # nasal bridge
    r = r + 6.0 * _g(theta, 0.28) * _g(h + 42.0, 10.0)  # chin
    r = r - 2.5 * _g(theta, 0.35) * _g(h + 24.0, 5.0)  # mentolabial sulcus
    r = r - 6.0 * _g(np.abs(theta) - 0.33, 0.12) * _g(h - 56.0, 6.0)  # eye sockets
    r = r + 3.0 * _g(theta, 0.5) * _g(h - 68.0, 6.0)  # brow ridge
    r = r + 3.0 * _g(np.abs(theta) - 0.6, 0.22) * _g(h - 22.0, 14.0)  # cheeks
    return r


def _taper(x, e):
    """sin(πx)^e on [0, 1], 0 outside."""
    return np.sin(np.pi * np.clip(x, 0.0, 1.0)) ** e


class _Mouth:
    """Closed-form mouth of one :class:`SpeakerParams` (all functions vectorised over x or θ)."""

    def __init__(self, p: SpeakerParams):
        self.p = p
        self.k_inset = max(1, int(round(p.inner_corner_inset * MOUTH_STEPS)))
        self.x_inset = self.k_inset / MOUTH_STEPS
        hc = p.corner_lift_mm
        alpha = p.mouth_width_mm / (2 * p.head_radius_mm)
        for _ in range(30):
            ratio = p.mouth_width_mm / (2 * float(_face_base(alpha, hc, p.head_radius_mm)))
            if ratio >= 1:
                raise ConfigError(f"mouth_width_mm: expected less than the face's diameter, got {p.mouth_width_mm}")
            alpha = math.asin(ratio)
        self.alpha = alpha  # corner half-angle (rad)
        self.delta_m = 1.0 + 0.125 * (p.upper_lip_protrusion_mm + p.lower_lip_protrusion_mm)

    # --- along the mouth
    def theta(self, x):
        return -self.alpha + 2 * self.alpha * np.asarray(x, dtype=np.float64)

    def x_of(self, theta):
        return (np.asarray(theta, dtype=np.float64) + self.alpha) / (2 * self.alpha)

    def heights(self, x) -> dict:
        """Heights (mm) of the borders and margins at mouth positions x: each shaped like x."""
        p = self.p
        x = np.asarray(x, dtype=np.float64)
        h0 = p.corner_lift_mm * (2 * x - 1) ** 2
        xp = (x - self.x_inset) / (1 - 2 * self.x_inset)
        gap = p.opening_mm * _taper(xp, 0.7)
        h_mu, h_ml = h0 + 0.5 * gap, h0 - 0.5 * gap
        bow = p.bow_depth_mm * (1 - np.exp(-((x - 0.5) / BOW_WIDTH) ** 2))
        h_ou = h_mu + _taper(x, 0.8) * (p.upper_lip_height_mm + bow)
        h_ol = h_ml - _taper(x, 0.7) * p.lower_lip_height_mm
        return {"outer_upper": h_ou, "outer_lower": h_ol, "inner_upper": h_mu, "inner_lower": h_ml}

    def t_size(self, x):
        return _taper(x, 0.8)

    def t_depth(self, x):
        return _taper(x, 0.35)

    # --- the face
    def face_r(self, theta, h):
        """Face radius (with the skin roll toward the lip borders) at (θ, h); same shapes broadcast."""
        theta, h = np.broadcast_arrays(np.asarray(theta, dtype=np.float64), np.asarray(h, dtype=np.float64))
        r = _face_base(theta, h, self.p.head_radius_mm)
        x = self.x_of(theta)
        hs = self.heights(x)
        ts = self.t_size(x)
        above = np.clip(h - hs["outer_upper"], 0.0, None)
        below = np.clip(hs["outer_lower"] - h, 0.0, None)
        # split at the middle of the lip band (robust to rounding at the borders themselves)
        up = h >= 0.5 * (hs["outer_upper"] + hs["outer_lower"])
        roll_u = SKIN_ROLL * self.p.upper_lip_protrusion_mm * ts * np.exp(-above / SKIN_ROLL_DECAY_MM)
        roll_l = SKIN_ROLL * self.p.lower_lip_protrusion_mm * ts * np.exp(-below / SKIN_ROLL_DECAY_MM)
        return r + np.where(up, roll_u, roll_l)

    # --- sections
    def section_frame(self, x) -> dict:
        """Per-column quantities of the lip sections at interior mouth positions x (0 < x < 1)."""
        p = self.p
        x = np.asarray(x, dtype=np.float64)
        th = self.theta(x)
        hs = self.heights(x)
        ts, td = self.t_size(x), self.t_depth(x)
        rho_ou = self.face_r(th, hs["outer_upper"])
        rho_ol = self.face_r(th, hs["outer_lower"])
        front = np.minimum(rho_ou, rho_ol)
        return {
            "theta": th, **hs, "rho_ou": rho_ou, "rho_ol": rho_ol,
            "rho_m": front - self.delta_m * ts,
            "depth": p.inner_depth_mm * td,
            "rho_back": front - (p.inner_depth_mm + BACK_WALL_EXTRA_MM) * td,
            "t_u": (1 - SKIN_ROLL) * p.upper_lip_protrusion_mm * ts,
            "t_l": (1 - SKIN_ROLL) * p.lower_lip_protrusion_mm * ts,
        }

    def lip_section(self, fr: dict, lip: str, segments=LIP_SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
        """(ρ, h), each (K, P), of the lip sections from O to E; P = sum(segments) + 1.

        The margin M is point ``segments[0] + segments[1]``; O and M are set exactly.
        """
        if lip == "lower":
            sig, rho_o, h_o, h_m, t_eff, n = 1.0, fr["rho_ol"], fr["outer_lower"], fr["inner_lower"], fr["t_l"], self.p.lower_exponent
        else:
            sig, rho_o, h_o, h_m, t_eff, n = -1.0, fr["rho_ou"], fr["outer_upper"], fr["inner_upper"], fr["t_u"], self.p.upper_exponent
        rho_m, depth = fr["rho_m"], fr["depth"]
        dlt = rho_o - rho_m  # > 0: the margin lies behind the border
        a_f = dlt + t_eff
        c = (dlt / a_f) ** (n / 2)
        s = np.sqrt(1 - c * c)
        height = sig * (h_m - h_o)
        b_t = KAPPA * height
        b_b = (1 - KAPPA) * height / s ** (2 / n)
        h_c = h_m - sig * b_t
        a_b = 0.5 * (depth - dlt)
        a_2 = 0.5 * (depth - dlt)
        b_2 = DESCENT * height
        phi_o = -np.arccos(c)
        n0, n1, n2, n3 = segments
        u0 = np.linspace(0, 1, n0 + 1)[:-1]
        phi = np.concatenate([phi_o[:, None] * (1 - u0)[None],
                              np.broadcast_to(np.linspace(0, np.pi / 2, n1 + 1), (len(c), n1 + 1)),
                              np.broadcast_to(np.linspace(np.pi / 2, np.pi, n2 + 1)[1:], (len(c), n2))], 1)
        cp, sp = np.cos(phi), np.sin(phi)
        ex = 2 / n
        col = lambda a: a[:, None]  # noqa: E731
        rho = col(rho_m) + np.where(cp >= 0, col(a_f), col(a_b)) * np.sign(cp) * np.abs(cp) ** ex
        h = col(h_c) + sig * np.where(sp >= 0, col(b_t), col(b_b)) * np.sign(sp) * np.abs(sp) ** ex
        psi = np.linspace(0, np.pi / 2, n3 + 1)[1:]
        rho_d = col(rho_m - a_b - a_2) + col(a_2) * np.cos(psi)[None]
        h_d = col(h_c) - sig * col(b_2) * np.sin(psi)[None]
        rho, h = np.concatenate([rho, rho_d], 1), np.concatenate([h, h_d], 1)
        m = n0 + n1
        rho[:, 0], h[:, 0] = rho_o, h_o
        rho[:, m], h[:, m] = rho_m, h_m
        return rho, h

    def check(self, fr: dict) -> None:
        """Raise ConfigError when the inner depth leaves no room behind the lip margin."""
        behind = np.maximum(fr["rho_ou"], fr["rho_ol"]) - fr["rho_m"]  # margin depth behind the border
        ratio = behind / np.maximum(fr["depth"], 1e-12)
        i = int(np.argmax(ratio))
        if ratio[i] > 0.8 or (behind <= 0).any():
            raise ConfigError(f"inner_depth_mm: expected a depth well beyond the lip margin (at least "
                              f"{1.25 * behind[i] / max(fr['depth'][i] / self.p.inner_depth_mm, 1e-12):.1f} mm "
                              f"for these lips), got {self.p.inner_depth_mm:g}")


def _cyl_to_world(rho, theta, h) -> np.ndarray:
    rho, theta, h = np.broadcast_arrays(rho, theta, h)
    return np.stack([rho * np.sin(theta), h, rho * np.cos(theta)], -1)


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
    _mouth: _Mouth = field(repr=False)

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
        pts = _cyl_to_world(rho[0], th, h[0])
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        q = np.linspace(0, s[-1], n)
        return np.stack([np.interp(q, s, pts[:, i]) for i in range(3)], 1)


def _mouth_columns() -> tuple[np.ndarray, np.ndarray]:
    """Mouth column positions x (sorted, 0 and 1 included) and their step index k (−1 for refined)."""
    k = np.arange(MOUTH_STEPS + 1)
    extra = np.array([0.1, 0.25, 0.5]) / MOUTH_STEPS
    x = np.concatenate([k / MOUTH_STEPS, extra, 1 - extra])
    kk = np.concatenate([k, -np.ones(2 * len(extra), dtype=int)])
    order = np.argsort(x, kind="stable")
    return x[order], kk[order]


def _texture(m: _Mouth, p: SpeakerParams) -> tuple[np.ndarray, dict]:
    """(H, W, 3) uint8 cylindrical texture and its map; row 0 is the top (z_hi), column 0 θ_lo."""
    H, W = TEXTURE_SIZE
    lo, hi = -THETA_MAX_DEG, THETA_MAX_DEG
    zlo, zhi = H_RANGE_MM
    th = np.radians(lo + (np.arange(W) + 0.5) / W * (hi - lo))  # (W,)
    z = zhi - (np.arange(H) + 0.5) / H * (zhi - zlo)  # (H,) row 0 = top
    rng = np.random.default_rng([p.seed, 0x7E47])
    ph = rng.uniform(0, 2 * np.pi, 4)
    skin = (np.array([224.0, 176.0, 150.0]) + rng.uniform(-8, 8, 3)).astype(np.float32)
    # low-frequency shading (separable products) and a faint grid every 10° / 10 mm
    shade = (1 + 0.035 * np.outer(np.sin(z / 13 + ph[1]), np.sin(7 * th + ph[0]))
             + 0.02 * (np.outer(np.cos(z / 29), np.sin(17 * th + ph[2])) + np.outer(np.sin(z / 29), np.cos(17 * th + ph[2])))
             + 0.012 * np.outer(np.sin(z / 4.3), np.sin(41 * th + ph[3]))).astype(np.float32)
    deg = np.degrees(th)
    grid_t = np.abs(deg - 10 * np.round(deg / 10)) < 0.5 * (hi - lo) / W
    grid_z = np.abs(z - 10 * np.round(z / 10)) < 0.5 * (zhi - zlo) / H
    shade[:, grid_t] *= 0.93
    shade[grid_z, :] *= 0.93
    img = shade[..., None] * skin

    def window(th_lo, th_hi, z_lo, z_hi):
        cols = np.flatnonzero((th >= th_lo) & (th <= th_hi))
        rows = np.flatnonzero((z >= z_lo) & (z <= z_hi))
        sl = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
        return sl, th[sl[1]][None, :], z[sl[0]][:, None]

    def blend(sl, w, rgb):
        img[sl] = img[sl] * (1 - w[..., None]) + w[..., None] * np.asarray(rgb, dtype=np.float32)

    # eyebrows, eyes, nostrils
    sl, T, Z = window(-0.7, 0.7, 58, 76)
    blend(sl, 0.55 * np.exp(-(((np.abs(T) - 0.30) / 0.14) ** 4)) * _g(Z - 67.0, 1.8), (95, 66, 50))
    reye = p.head_radius_mm * 0.9
    for sgn in (-1, 1):
        sl, T, Z = window(sgn * 0.33 - 0.15, sgn * 0.33 + 0.15, 50, 62)
        dx, dz = (T - sgn * 0.33) * reye, Z - 56.0
        white = (dx / 9.0) ** 2 + (dz / 4.0) ** 2 < 1
        d = np.hypot(dx, dz)
        eye = np.where(d[..., None] < 1.3, np.float32([18, 14, 12]),
                       np.where(d[..., None] < 3.3, np.float32([88, 62, 44]), np.float32([236, 232, 226])))
        blend(sl, white.astype(np.float32), 0)
        img[sl] += white[..., None] * eye
        sl, T, Z = window(sgn * 0.075 - 0.05, sgn * 0.075 + 0.05, 24, 30)
        nost = ((T - sgn * 0.075) * p.head_radius_mm / 2.2) ** 2 + ((Z - 27.0) / 1.4) ** 2 < 1
        img[sl] *= np.where(nost, 0.35, 1.0)[..., None].astype(np.float32)
    # lips and the mouth opening
    sl, T, Z = window(-m.alpha, m.alpha, -40, 40)
    x = m.x_of(T[0])
    hs = m.heights(np.clip(x, 0, 1))
    soft = lambda d, w: np.clip(0.5 + d / w, 0.0, 1.0)  # noqa: E731
    lipw = soft(hs["outer_upper"][None] - Z, 0.5) * soft(Z - hs["outer_lower"][None], 0.5)
    wrinkle = 1 - 0.07 * (0.5 + 0.5 * np.cos(2 * np.pi * T * p.head_radius_mm / 1.4))
    lip_rgb = np.float32([178, 80, 86]) * wrinkle[..., None]
    img[sl] = img[sl] * (1 - lipw[..., None]) + lipw[..., None] * lip_rgb
    gap = soft(hs["inner_upper"][None] - Z, 0.3) * soft(Z - hs["inner_lower"][None], 0.3)
    blend(sl, gap * (hs["inner_upper"] > hs["inner_lower"])[None], (50, 22, 28))
    texture = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return texture, {"theta_range_deg": [lo, hi], "z_range_mm": [zlo, zhi]}


def make_speaker(params: SpeakerParams | None = None) -> SynthSpeaker:
    """Build the synthetic speaker of ``params`` (default: seed 0).  Deterministic."""
    params = SpeakerParams() if params is None else params
    if not isinstance(params, SpeakerParams):
        raise ConfigError(f"params: expected a SpeakerParams, got {type(params).__name__}")
    t0 = time.perf_counter()
    m = _Mouth(params)
    hlo, hhi = H_RANGE_MM

    # --- columns: face | mouth (x in [0, 1]) | face
    xm, km = _mouth_columns()
    th_max = math.radians(THETA_MAX_DEG)
    n_side = int(math.ceil((th_max - m.alpha) / math.radians(FACE_DTHETA_DEG)))
    th_right = np.linspace(-th_max, -m.alpha, n_side + 1)[:-1]
    th_left = np.linspace(m.alpha, th_max, n_side + 1)[1:]
    theta = np.concatenate([th_right, m.theta(xm), th_left])
    x_all = np.concatenate([np.full(n_side, -1.0), xm, np.full(n_side, 2.0)])
    nt = len(theta)
    interior = (x_all > 0) & (x_all < 1)
    mouth_cols = (x_all >= 0) & (x_all <= 1)

    n_lip = sum(LIP_SEGMENTS) + 1
    n_cav = sum(CAVITY_SEGMENTS)
    nf_b, nf_a = N_FACE_BELOW, N_FACE_ABOVE
    j_lip_l = nf_b
    j_cav = j_lip_l + n_lip
    j_lip_u = j_cav + n_cav
    j_top = j_lip_u + n_lip
    ns = j_top + nf_a

    # --- border heights per column (collapsed columns: the corner height)
    h_ou = np.full(nt, params.corner_lift_mm)
    h_ol = np.full(nt, params.corner_lift_mm)
    hs = m.heights(xm)
    h_ou[mouth_cols], h_ol[mouth_cols] = hs["outer_upper"], hs["outer_lower"]
    h_ou[~interior] = h_ol[~interior] = params.corner_lift_mm  # exact at the corners
    rho = np.empty((nt, ns))
    h = np.empty((nt, ns))
    # face below / above
    fb = np.arange(nf_b) / nf_b
    h[:, :j_lip_l] = hlo + (h_ol[:, None] - hlo) * fb[None]
    fa = np.arange(1, nf_a + 1) / nf_a
    h[:, j_top:] = h_ou[:, None] + (hhi - h_ou[:, None]) * fa[None]
    for sl in (slice(0, j_lip_l), slice(j_top, ns)):
        rho[:, sl] = m.face_r(theta[:, None], h[:, sl])
    # collapsed columns: every lip / cavity vertex at the corner line
    rho_c = m.face_r(theta[~interior], params.corner_lift_mm)
    rho[~interior, j_lip_l:j_top] = rho_c[:, None]
    h[~interior, j_lip_l:j_top] = params.corner_lift_mm
    # mouth columns
    fr = m.section_frame(x_all[interior])
    m.check(fr)
    rl, hl = m.lip_section(fr, "lower")
    ru, hu = m.lip_section(fr, "upper")
    nfl, nwall, nceil = CAVITY_SEGMENTS
    rb = fr["rho_back"][:, None]
    floor_u = np.linspace(0, 1, nfl + 1)[1:][None]
    wall_u = np.linspace(0, 1, nwall + 2)[1:-1][None]
    ceil_u = np.linspace(0, 1, nceil + 1)[:-1][None]
    r_cav = np.concatenate([rl[:, -1:] + (rb - rl[:, -1:]) * floor_u, np.broadcast_to(rb, (len(rb), nwall)),
                            rb + (ru[:, -1:] - rb) * ceil_u], 1)
    h_cav = np.concatenate([np.broadcast_to(hl[:, -1:], (len(rb), nfl)), hl[:, -1:] + (hu[:, -1:] - hl[:, -1:]) * wall_u,
                            np.broadcast_to(hu[:, -1:], (len(rb), nceil))], 1)
    rho[interior, j_lip_l:j_cav], h[interior, j_lip_l:j_cav] = rl, hl
    rho[interior, j_cav:j_lip_u], h[interior, j_cav:j_lip_u] = r_cav, h_cav
    rho[interior, j_lip_u:j_top], h[interior, j_lip_u:j_top] = ru[:, ::-1], hu[:, ::-1]
    verts = _cyl_to_world(rho, theta[:, None], h).reshape(-1, 3)

    # --- labels per (column, row)
    lab_lip = np.zeros((nt, ns), bool)
    lab_in = np.zeros((nt, ns), bool)
    lab_cav = np.zeros((nt, ns), bool)
    m_idx = LIP_SEGMENTS[0] + LIP_SEGMENTS[1]
    lab_lip[mouth_cols, j_lip_l:j_cav] = True
    lab_lip[mouth_cols, j_lip_u:j_top] = True
    lab_in[interior, j_lip_l + m_idx + 1:j_cav] = True
    lab_in[interior, j_lip_u:j_top - m_idx - 1] = True
    lab_cav[interior, j_cav:j_lip_u] = True

    # --- triangles of the structured grid; collapsed blocks map onto one vertex
    idx = np.arange(nt * ns).reshape(nt, ns)
    remap = idx.copy()
    remap[~interior, j_lip_l:j_top] = idx[~interior, j_lip_l][:, None]
    a, b = remap[:-1, :-1].ravel(), remap[1:, :-1].ravel()
    c, d = remap[1:, 1:].ravel(), remap[:-1, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    good = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
    tris = tris[good]
    used, inverse = np.unique(tris, return_inverse=True)
    gt = trimesh.Trimesh(verts[used], inverse.reshape(-1, 3), process=False)
    lip_mask = lab_lip.ravel()[used]
    lip_inside = lab_in.ravel()[used]
    cavity = lab_cav.ravel()[used]

    # --- contours
    col_of_k = {int(k): i for i, k in enumerate(km) if k >= 0}
    mouth_start = n_side  # column index of x = 0
    ks_outer = np.arange(0, MOUTH_STEPS + 1, CONTOUR_STRIDE)
    if ks_outer[-1] != MOUTH_STEPS:
        ks_outer = np.append(ks_outer, MOUTH_STEPS)
    k_i = m.k_inset
    ks_inner = np.unique(np.append(np.arange(k_i, MOUTH_STEPS - k_i, CONTOUR_STRIDE), MOUTH_STEPS - k_i))
    cols_outer = np.array([mouth_start + col_of_k[int(k)] for k in ks_outer])
    cols_inner = np.array([mouth_start + col_of_k[int(k)] for k in ks_inner])
    vgrid = verts.reshape(nt, ns, 3)
    outer_upper = vgrid[cols_outer, j_top - 1]
    outer_lower = vgrid[cols_outer, j_lip_l]
    true_iu = vgrid[cols_inner, j_top - 1 - m_idx]
    true_il = vgrid[cols_inner, j_lip_l + m_idx]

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
    inner_upper = _cyl_to_world(ru_n, tu_n, zu_n)
    inner_lower = _cyl_to_world(rl_n, tl_n, zl_n)

    texture, texture_map = _texture(m, params)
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

    scan.ply is the triangulated :func:`~liptorch.scanner.virtual_scan` of ``speaker.gt`` with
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
