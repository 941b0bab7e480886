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

Articulation (:class:`Articulation`; the speaker's own posture is :meth:`Articulation.from_params`):
with τ = sin(πx')^0.7 as above, the lower margin is h0 − (jaw − press/2)·τ and the upper margin
h0 − (jaw − press/2)·τ + opening·τ, press = max(−opening, 0): a negative opening makes the margins
cross (pressed lips interpenetrate by |opening|, both lips pushed |opening|/2 past the line at
jaw 0).  ``spread`` scales the mouth width by (1 + spread), lifts the corners by 8·spread mm and
thins the lips (heights × (1 − 0.6·spread)); ``protrusion_mm`` pushes the lip borders (and with
them the margins and the outer lip) forward by protrusion·exp(−½(θ/0.9α)²) (α: the corner
angle; flat over the height of the lips at the middle, the skin above and below following with a
7 mm Gaussian), makes the lips 4 %/mm taller and their tips 0.3 mm/mm more prominent, while the
back wall and the deepest inner lip points stay; ``jaw_mm`` beyond the speaker's own
(opening_mm / 2) moves the chin (the face below the mouth line, fading out toward the neck and
the ears) down.  The mesh topology (vertex count, triangles, contour vertex paths) is the same for
every articulation of a speaker: :func:`synth_face` gives the face of any articulation,
:func:`synth_postures` a posture set, :func:`syllable_track` a b/m/p syllable sequence.
"""
from __future__ import annotations

import functools
import json
import logging
import math
import numbers
import os
import time
from dataclasses import dataclass, field, fields, replace
from fractions import Fraction
from pathlib import Path
from typing import Sequence

import numpy as np
import trimesh

from ..errors import ConfigError
from ..io.outputs import atomic_path, write_text_atomic
from .scanner import ScanSettings, virtual_scan

log = logging.getLogger(__name__)

__all__ = ["SpeakerParams", "Articulation", "ARTICULATION_NAMES", "SynthSpeaker", "default_scan_settings",
           "make_speaker", "write_speaker", "synth_face", "articulation_faces", "synth_postures",
           "syllable_track"]

CONTOUR_FORMAT = "liptorch-contours/1"
AXIS_ORIGIN = (0.0, 0.0, 0.0)
AXIS_DIRECTION = (0.0, 1.0, 0.0)
FRONT = (0.0, 0.0, 1.0)

# ground-truth mesh extent and resolution
THETA_MAX_DEG = 120.0  #: the face mesh spans θ ∈ [−120°, 120°]
H_RANGE_MM = (-80.0, 100.0)  #: and heights (y) −80 … 100 mm
#: face columns on each side of the mouth, evenly from ±120° to the corner (a fixed count: the
#: topology never depends on the mouth width)
N_SIDE = 128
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

# articulation constants (see the module docstring)
SMILE_LIFT_MM = 8.0  #: corner lift per unit of spread
LIP_THINNING = 0.6  #: relative lip height loss per unit of spread
LIP_EVERSION = 0.04  #: relative lip height gain per mm of protrusion
PUSH_TIP = 0.3  #: extra forward lip tip per mm of protrusion
PUCKER_DECAY_MM = 7.0  #: Gaussian width (mm) of the protrusion push over the skin away from the borders
PUCKER_WIDTH = 0.9  #: lateral Gaussian width of the protrusion push, in corner half-angles
JAW_THETA = 0.7  #: angular (rad) Gaussian width of the chin motion
JAW_BAND_MM = 6.0  #: half width of the transition from the still upper face to the moving chin
NECK_MM, NECK_BAND_MM = -62.0, 6.0  #: the chin motion fades out below NECK_MM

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
            value = getattr(self, name)  # a number (not a bool, not a string)
            if isinstance(value, (bool, str, bytes)) or not isinstance(value, numbers.Real):
                raise ConfigError(f"{name}: expected a number in [{lo:g}, {hi:g}], got {value!r}")
            v = float(value)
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


#: Field order of :meth:`Articulation.as_array` (and of the synthetic posture sets' expr_weights).
ARTICULATION_NAMES = ("opening_mm", "spread", "protrusion_mm", "jaw_mm")
_ART_RANGES = {"opening_mm": (-5.0, 25.0), "spread": (-0.3, 0.3), "protrusion_mm": (0.0, 6.0),
               "jaw_mm": (0.0, 25.0)}


@dataclass(frozen=True)
class Articulation:
    """One lip / jaw posture of a synthetic speaker (see the module docstring for the geometry).

    opening_mm: vertical gap between the lip margins at the middle (mm, −5 … 25); 0 = lips just
    touching; negative = the raw geometry pushes the lips into each other by that much (pressed
    lips interpenetrate, like ICT's mouthPress; the lip model's contact correction must fix it).
    spread: relative mouth width change (−0.3 … 0.3; about −0.15 pucker … +0.15 smile).
    protrusion_mm: forward push of the lips (rounding / pucker, 0 … 6 mm).
    jaw_mm: how far the lower lip margin drops below the mouth line at the middle (0 … 25 mm),
    the jaw and chin going with it; the upper margin lies opening_mm above the lower one.
    """

    opening_mm: float = 0.0
    spread: float = 0.0
    protrusion_mm: float = 0.0
    jaw_mm: float = 0.0

    def __post_init__(self):
        for name, (lo, hi) in _ART_RANGES.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ConfigError(f"{name}: expected a number in [{lo:g}, {hi:g}], got {value!r}")
            v = float(value)
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ConfigError(f"{name}: expected a number in [{lo:g}, {hi:g}], got {value!r}")
            object.__setattr__(self, name, v)

    @classmethod
    def from_params(cls, params: SpeakerParams) -> "Articulation":
        """The speaker's own (scanned) posture: its opening, jaw = opening / 2, no spread or push."""
        if not isinstance(params, SpeakerParams):
            raise ConfigError(f"params: expected a SpeakerParams, got {type(params).__name__}")
        return cls(opening_mm=params.opening_mm, jaw_mm=0.5 * params.opening_mm)

    @classmethod
    def from_array(cls, values) -> "Articulation":
        """From ``(4,)`` values in :data:`ARTICULATION_NAMES` order."""
        try:
            a = np.asarray(values, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise ConfigError(f"values: expected {len(ARTICULATION_NAMES)} numbers {ARTICULATION_NAMES}, "
                              f"got {values!r}") from None
        if a.shape != (len(ARTICULATION_NAMES),):
            raise ConfigError(f"values: expected {len(ARTICULATION_NAMES)} numbers {ARTICULATION_NAMES}, "
                              f"got shape {np.shape(values)}")
        return cls(*(float(v) for v in a))

    def as_array(self) -> np.ndarray:
        """``(4,) float64`` in :data:`ARTICULATION_NAMES` order."""
        return np.array([getattr(self, n) for n in ARTICULATION_NAMES], dtype=np.float64)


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
    """Closed-form mouth of one :class:`SpeakerParams` in one :class:`Articulation` (default: its
    own, :meth:`Articulation.from_params`); all functions vectorised over x or θ."""

    def __init__(self, p: SpeakerParams, art: Articulation | None = None):
        art = Articulation.from_params(p) if art is None else art
        self.p, self.art = p, art
        self.k_inset = max(1, int(round(p.inner_corner_inset * MOUTH_STEPS)))
        self.x_inset = self.k_inset / MOUTH_STEPS
        # effective shape of this articulation (all exactly the speaker's own for from_params)
        self.width = p.mouth_width_mm * (1.0 + art.spread)
        self.corner_lift = p.corner_lift_mm + SMILE_LIFT_MM * art.spread
        shape = (1.0 - LIP_THINNING * art.spread) * (1.0 + LIP_EVERSION * art.protrusion_mm)
        self.upper_height = p.upper_lip_height_mm * shape
        self.lower_height = p.lower_lip_height_mm * shape
        self.opening = art.opening_mm
        self.lower_drop = art.jaw_mm - 0.5 * max(-art.opening_mm, 0.0)
        self.push = art.protrusion_mm
        self.jaw_delta = art.jaw_mm - 0.5 * p.opening_mm  # chin motion relative to the speaker's own
        hc = self.corner_lift
        mid = self.heights(np.array(0.5))  # the protrusion's flat top: the lip band at the middle
        self.push_centre = 0.5 * (float(mid["outer_upper"]) + float(mid["outer_lower"]))
        self.push_half = 0.5 * (float(mid["outer_upper"]) - float(mid["outer_lower"]))
        alpha = self.width / (2 * p.head_radius_mm)
        push_c = self.push * math.exp(-0.5 / PUCKER_WIDTH ** 2) * float(  # the corners' forward push
            _g(max(abs(hc - self.push_centre) - self.push_half, 0.0), PUCKER_DECAY_MM))
        for _ in range(30):
            ratio = self.width / (2 * (float(self.bare_r(alpha, hc)) + push_c))
            if ratio >= 1:
                raise ConfigError(f"mouth_width_mm: expected less than the face's diameter (with spread "
                                  f"{art.spread:g}), got {p.mouth_width_mm}")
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
        h0 = self.corner_lift * (2 * x - 1) ** 2
        xp = (x - self.x_inset) / (1 - 2 * self.x_inset)
        tau = _taper(xp, 0.7)
        h_ml = h0 - self.lower_drop * tau
        h_mu = h_ml + self.opening * tau
        bow = p.bow_depth_mm * (1 - np.exp(-((x - 0.5) / BOW_WIDTH) ** 2))
        h_ou = h_mu + _taper(x, 0.8) * (self.upper_height + bow)
        h_ol = h_ml - _taper(x, 0.7) * self.lower_height
        return {"outer_upper": h_ou, "outer_lower": h_ol, "inner_upper": h_mu, "inner_lower": h_ml}

    def t_size(self, x):
        return _taper(x, 0.8)

    def t_depth(self, x):
        return _taper(x, 0.35)

    # --- the face
    def bare_r(self, theta, h):
        """Bare face radius at (θ, h) with the chin moved by the jaw; shapes broadcast."""
        if self.jaw_delta == 0.0:
            return _face_base(theta, h, self.p.head_radius_mm)
        u = (self.jaw_delta * _g(theta, JAW_THETA) * 0.25 * (1 - np.tanh((h - self.p.corner_lift_mm) / JAW_BAND_MM))
             * (1 + np.tanh((h - NECK_MM) / NECK_BAND_MM)))
        return _face_base(theta, h + u, self.p.head_radius_mm)

    def face_r(self, theta, h):
        """Face radius (with the skin roll toward the lip borders) at (θ, h); shapes broadcast.

        Per-column quantities are computed on theta's own shape (pass theta as (N, 1) for a grid).
        """
        theta, h = np.asarray(theta, dtype=np.float64), np.asarray(h, dtype=np.float64)
        r = self.bare_r(theta, h)
        x = self.x_of(theta)
        hs = self.heights(x)
        ts = self.t_size(x)
        above = np.clip(h - hs["outer_upper"], 0.0, None)
        below = np.clip(hs["outer_lower"] - h, 0.0, None)
        # split at the middle of the lip band (robust to rounding at the borders themselves)
        up = h >= 0.5 * (hs["outer_upper"] + hs["outer_lower"])
        roll_u = SKIN_ROLL * self.p.upper_lip_protrusion_mm * ts * np.exp(-above / SKIN_ROLL_DECAY_MM)
        roll_l = SKIN_ROLL * self.p.lower_lip_protrusion_mm * ts * np.exp(-below / SKIN_ROLL_DECAY_MM)
        if self.push:
            r = r + self.push_r(theta, h)
        return r + np.where(up, roll_u, roll_l)

    def push_r(self, theta, h):
        """Forward push (mm) of the protrusion at (θ, h), smooth across the corners: a lateral
        Gaussian in θ times a flat top over the lip band of the middle with Gaussian flanks."""
        theta, h = np.asarray(theta, dtype=np.float64), np.asarray(h, dtype=np.float64)
        if not self.push:
            return np.zeros(np.broadcast_shapes(theta.shape, h.shape))
        lateral = np.exp(-0.5 * (theta / (PUCKER_WIDTH * self.alpha)) ** 2)
        return self.push * lateral * _g(np.clip(np.abs(h - self.push_centre) - self.push_half, 0.0, None),
                                        PUCKER_DECAY_MM)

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
        # the borders' forward push: the back wall and the deepest points E stay
        front_still = np.minimum(rho_ou - self.push_r(th, hs["outer_upper"]),
                                 rho_ol - self.push_r(th, hs["outer_lower"]))
        pushed = front - front_still
        return {
            "theta": th, **hs, "rho_ou": rho_ou, "rho_ol": rho_ol,
            "rho_m": front - self.delta_m * ts,
            "depth": p.inner_depth_mm * td + pushed,
            "rho_back": front_still - (p.inner_depth_mm + BACK_WALL_EXTRA_MM) * td,
            "t_u": (1 - SKIN_ROLL) * p.upper_lip_protrusion_mm * ts + PUSH_TIP * self.push * ts,
            "t_l": (1 - SKIN_ROLL) * p.lower_lip_protrusion_mm * ts + PUSH_TIP * self.push * ts,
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


# --------------------------------------------------------------------------- the fixed mesh topology
@dataclass(frozen=True, eq=False)
class _Topology:
    """The structured grid shared by every synthetic face (all speakers, all articulations).

    nt columns (N_SIDE face columns | the mouth columns x ∈ [0, 1] | N_SIDE face columns) × ns
    rows (face below, lower lip O→E, cavity, upper lip E→O, face above).  Outside the open mouth
    (x ∉ (0, 1)) the lip and cavity rows collapse onto row ``j_lip_l``.  Grid index g = column ·
    ns + row; ``used`` (V,) are the grid indices of the mesh vertices (sorted), ``mesh_of_grid``
    (nt·ns,) the mesh index of each grid index (−1: collapsed away), ``remap`` (nt, ns) the grid
    index each grid point is merged into.
    """

    x_all: np.ndarray
    km: np.ndarray
    interior: np.ndarray
    mouth_cols: np.ndarray
    nt: int
    ns: int
    j_lip_l: int
    j_cav: int
    j_lip_u: int
    j_top: int
    remap: np.ndarray
    used: np.ndarray
    mesh_of_grid: np.ndarray
    faces: np.ndarray
    lip_mask: np.ndarray
    lip_inside_mask: np.ndarray
    cavity_mask: np.ndarray


def _readonly(*arrays):
    for a in arrays:
        a.flags.writeable = False


@functools.lru_cache(maxsize=1)
def _topology() -> _Topology:
    xm, km = _mouth_columns()
    x_all = np.concatenate([np.full(N_SIDE, -1.0), xm, np.full(N_SIDE, 2.0)])
    nt = len(x_all)
    interior = (x_all > 0) & (x_all < 1)
    mouth_cols = (x_all >= 0) & (x_all <= 1)
    n_lip = sum(LIP_SEGMENTS) + 1
    j_lip_l = N_FACE_BELOW
    j_cav = j_lip_l + n_lip
    j_lip_u = j_cav + sum(CAVITY_SEGMENTS)
    j_top = j_lip_u + n_lip
    ns = j_top + N_FACE_ABOVE
    # labels per (column, row)
    m_idx = LIP_SEGMENTS[0] + LIP_SEGMENTS[1]
    lab_lip = np.zeros((nt, ns), bool)
    lab_in = np.zeros((nt, ns), bool)
    lab_cav = np.zeros((nt, ns), bool)
    lab_lip[mouth_cols, j_lip_l:j_cav] = True
    lab_lip[mouth_cols, j_lip_u:j_top] = True
    lab_in[interior, j_lip_l + m_idx + 1:j_cav] = True
    lab_in[interior, j_lip_u:j_top - m_idx - 1] = True
    lab_cav[interior, j_cav:j_lip_u] = True
    # triangles of the structured grid; collapsed blocks map onto one vertex
    idx = np.arange(nt * ns).reshape(nt, ns)
    remap = idx.copy()
    remap[~interior, j_lip_l:j_top] = idx[~interior, j_lip_l][:, None]
    a, b = remap[:-1, :-1].ravel(), remap[1:, :-1].ravel()
    c, d = remap[1:, 1:].ravel(), remap[:-1, 1:].ravel()
    tris = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    good = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
    tris = tris[good]
    used, inverse = np.unique(tris, return_inverse=True)
    mesh_of_grid = np.full(nt * ns, -1, dtype=np.int64)
    mesh_of_grid[used] = np.arange(len(used))
    topo = _Topology(x_all=x_all, km=km, interior=interior, mouth_cols=mouth_cols, nt=nt, ns=ns,
                     j_lip_l=j_lip_l, j_cav=j_cav, j_lip_u=j_lip_u, j_top=j_top, remap=remap, used=used,
                     mesh_of_grid=mesh_of_grid, faces=inverse.reshape(-1, 3).astype(np.int64),
                     lip_mask=lab_lip.ravel()[used], lip_inside_mask=lab_in.ravel()[used],
                     cavity_mask=lab_cav.ravel()[used])
    _readonly(topo.x_all, topo.km, topo.interior, topo.mouth_cols, topo.remap, topo.used, topo.mesh_of_grid,
              topo.faces, topo.lip_mask, topo.lip_inside_mask, topo.cavity_mask)
    return topo


@functools.lru_cache(maxsize=64)
def _contour_columns(k_inset: int) -> tuple[np.ndarray, np.ndarray]:
    """Grid columns of the outer contour points (every CONTOUR_STRIDE-th mouth step, 0 … 180) and
    of the inner ones (k_inset … 180 − k_inset, symmetric about the middle step 90)."""
    topo = _topology()
    col_of_k = {int(k): N_SIDE + i for i, k in enumerate(topo.km) if k >= 0}
    ks_outer = np.arange(0, MOUTH_STEPS + 1, CONTOUR_STRIDE)
    if ks_outer[-1] != MOUTH_STEPS:
        ks_outer = np.append(ks_outer, MOUTH_STEPS)
    half = MOUTH_STEPS // 2
    ks_inner = np.unique(np.concatenate([[k_inset], np.arange(half, k_inset, -CONTOUR_STRIDE),
                                         np.arange(half, MOUTH_STEPS - k_inset, CONTOUR_STRIDE),
                                         [MOUTH_STEPS - k_inset]]))
    cols = (np.array([col_of_k[int(k)] for k in ks_outer]), np.array([col_of_k[int(k)] for k in ks_inner]))
    _readonly(*cols)
    return cols


def _contour_rows(topo: _Topology) -> dict[str, int]:
    m_idx = LIP_SEGMENTS[0] + LIP_SEGMENTS[1]
    return {"outer_upper": topo.j_top - 1, "outer_lower": topo.j_lip_l,
            "inner_upper": topo.j_top - 1 - m_idx, "inner_lower": topo.j_lip_l + m_idx}


def _paths(k_inset: int) -> dict[str, np.ndarray]:
    """The four contour vertex paths ``{key: (n,) int64}`` (mesh indices) for this inner inset.

    Outer paths: the vermilion border vertices, right corner (−x) → left corner, the corner
    vertices shared.  Inner paths: the lip margin vertices between the inner corners; at the
    inner corners the margins coincide and both paths use the upper margin's vertex.
    """
    topo = _topology()
    cols_outer, cols_inner = _contour_columns(k_inset)
    rows = _contour_rows(topo)
    out = {}
    for key, row in rows.items():
        cols = cols_outer if key.startswith("outer") else cols_inner
        out[key] = topo.mesh_of_grid[topo.remap[cols, row]]
    out["inner_lower"][[0, -1]] = out["inner_upper"][[0, -1]]
    if any((p < 0).any() for p in out.values()):  # cannot happen: every contour vertex is in a triangle
        raise RuntimeError("synthetic face: a contour vertex is not a mesh vertex")
    return out


def _grid_vertices(m: _Mouth) -> np.ndarray:
    """(nt, ns, 3) float64 grid points of the face of ``m`` (its speaker and articulation), mm."""
    topo = _topology()
    hlo, hhi = H_RANGE_MM
    nt, ns = topo.nt, topo.ns
    j_lip_l, j_cav, j_lip_u, j_top = topo.j_lip_l, topo.j_cav, topo.j_lip_u, topo.j_top
    interior, mouth_cols, x_all = topo.interior, topo.mouth_cols, topo.x_all
    th_max = math.radians(THETA_MAX_DEG)
    xm = x_all[N_SIDE:nt - N_SIDE]
    theta = np.concatenate([np.linspace(-th_max, -m.alpha, N_SIDE + 1)[:-1], m.theta(xm),
                            np.linspace(m.alpha, th_max, N_SIDE + 1)[1:]])
    # border heights per column (collapsed columns: the corner height)
    hc = m.corner_lift
    h_ou = np.full(nt, hc)
    h_ol = np.full(nt, hc)
    hs = m.heights(xm)
    h_ou[mouth_cols], h_ol[mouth_cols] = hs["outer_upper"], hs["outer_lower"]
    h_ou[~interior] = h_ol[~interior] = hc  # exact at the corners
    rho = np.empty((nt, ns))
    h = np.empty((nt, ns))
    # face below / above
    fb = np.arange(N_FACE_BELOW) / N_FACE_BELOW
    h[:, :j_lip_l] = hlo + (h_ol[:, None] - hlo) * fb[None]
    fa = np.arange(1, N_FACE_ABOVE + 1) / N_FACE_ABOVE
    h[:, j_top:] = h_ou[:, None] + (hhi - h_ou[:, None]) * fa[None]
    for sl in (slice(0, j_lip_l), slice(j_top, ns)):
        rho[:, sl] = m.face_r(theta[:, None], h[:, sl])
    # collapsed columns: every lip / cavity vertex at the corner line
    rho_c = m.face_r(theta[~interior], hc)
    rho[~interior, j_lip_l:j_top] = rho_c[:, None]
    h[~interior, j_lip_l:j_top] = hc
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
    out = np.empty((nt, ns, 3))
    out[..., 0] = rho * np.sin(theta)[:, None]
    out[..., 1] = h
    out[..., 2] = rho * np.cos(theta)[:, None]
    return out


def _check_params(params) -> SpeakerParams:
    params = SpeakerParams() if params is None else params
    if not isinstance(params, SpeakerParams):
        raise ConfigError(f"params: expected a SpeakerParams, got {type(params).__name__}")
    return params


def _check_articulation(art, name: str = "articulation") -> Articulation:
    if not isinstance(art, Articulation):
        raise ConfigError(f"{name}: expected an Articulation, got {type(art).__name__}")
    return art


def _axis_array() -> np.ndarray:
    return np.array([AXIS_ORIGIN, AXIS_DIRECTION, FRONT], dtype=np.float64)


def make_speaker(params: SpeakerParams | None = None, articulation: Articulation | None = None) -> SynthSpeaker:
    """Build the synthetic speaker of ``params`` (default: seed 0).  Deterministic.

    ``articulation`` (default :meth:`Articulation.from_params`, the speaker's own posture) poses
    the whole speaker (mesh, contours, texture, truth); ``gt`` always has the vertices and
    triangles of :func:`synth_face` for the same speaker and articulation.
    """
    params = _check_params(params)
    art = Articulation.from_params(params) if articulation is None else _check_articulation(articulation)
    t0 = time.perf_counter()
    m = _Mouth(params, art)
    topo = _topology()
    vgrid = _grid_vertices(m)
    gt = trimesh.Trimesh(vgrid.reshape(-1, 3)[topo.used], topo.faces.copy(), process=False)
    lip_mask, lip_inside, cavity = (topo.lip_mask.copy(), topo.lip_inside_mask.copy(), topo.cavity_mask.copy())

    # --- contours
    cols_outer, cols_inner = _contour_columns(m.k_inset)
    rows = _contour_rows(topo)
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


# --------------------------------------------------------------------------- articulated faces
def synth_face(params: SpeakerParams,
               art: Articulation) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """The face of speaker ``params`` in articulation ``art``: ``(verts, faces, paths, axis)``.

    * ``verts: (V, 3) float64`` mm (the whole mesh: face, both lips with their inside, the cavity);
    * ``faces: (F, 3) int64`` triangles (normals toward the air);
    * ``paths: {outer_upper, outer_lower, inner_upper, inner_lower: (n,) int64}`` vertex paths:
      outer = vermilion border, inner = lip margin, each from the speaker's right corner (−x) to
      the left one, the outer pair sharing the mouth corners, the inner pair the inner corners;
    * ``axis: (3, 3) float64`` rows origin, direction, front of the scanner axis.

    ``faces`` and ``paths`` are the same for every articulation of a speaker (the same V, F and
    indices), and ``faces`` for every speaker; ``verts`` equals ``make_speaker(params, art).gt``'s.
    """
    params = _check_params(params)
    art = _check_articulation(art, "art")
    topo = _topology()
    m = _Mouth(params, art)
    verts = _grid_vertices(m).reshape(-1, 3)[topo.used]
    return verts, topo.faces.copy(), _paths(m.k_inset), _axis_array()


def articulation_faces(params: SpeakerParams, articulations: Sequence[Articulation]) -> np.ndarray:
    """``(T, V, 3) float32`` mm: :func:`synth_face` vertices of each of the T articulations."""
    params = _check_params(params)
    arts = list(articulations) if not isinstance(articulations, Articulation) else None
    if arts is None:
        raise ConfigError("articulations: expected a sequence of Articulation, got a single Articulation")
    for i, a in enumerate(arts):
        _check_articulation(a, f"articulations[{i}]")
    topo = _topology()
    out = np.empty((len(arts), len(topo.used), 3), dtype=np.float32)
    for i, a in enumerate(arts):
        out[i] = _grid_vertices(_Mouth(params, a)).reshape(-1, 3)[topo.used]
    return out


#: Sampling of :func:`synth_postures` (besides posture 0, the speaker's own articulation).
POSTURE_PRESSED_SHARE = 0.25  #: share of the postures with pressed / touching lips, opening −2 … 0 mm
POSTURE_OPENING_MM = (-2.0, 15.0)
POSTURE_SPREAD = (-0.15, 0.15)
POSTURE_PROTRUSION_MM = (0.0, 4.0)
POSTURE_JAW_SHARE = (0.25, 0.75)  #: jaw = share · max(opening, 0) + uniform(0, 1) mm


def _random_articulation(rng: np.random.Generator) -> Articulation:
    lo, hi = POSTURE_OPENING_MM
    opening = float(rng.uniform(lo, 0.0)) if rng.random() < POSTURE_PRESSED_SHARE else float(rng.uniform(0.0, hi))
    spread = float(rng.uniform(*POSTURE_SPREAD))
    protrusion = float(rng.uniform(*POSTURE_PROTRUSION_MM))
    jaw = max(opening, 0.0) * float(rng.uniform(*POSTURE_JAW_SHARE)) + float(rng.uniform(0.0, 1.0))
    return Articulation(opening_mm=opening, spread=spread, protrusion_mm=protrusion, jaw_mm=jaw)


def synth_postures(seed: int, count: int, rng_seed: int | None = None):
    """``count`` postures of the synthetic speaker ``seed``, a :class:`~liptorch.motion.postures.PostureSet`.

    Posture 0 is the speaker's own articulation (:meth:`Articulation.from_params`, the face of
    :func:`make_speaker`); the others are random, deterministic from ``rng_seed`` (default:
    ``seed``): with probability 0.25 pressed / touching lips (opening uniform in −2 … 0 mm), else
    open (0 … 15 mm); spread uniform ±0.15, protrusion 0 … 4 mm, jaw = U(0.25, 0.75)·max(opening,
    0) + U(0, 1) mm.  ``expr_weights`` (P, 4) float32 holds each posture's articulation in
    :data:`ARTICULATION_NAMES` order (opening_mm, spread, protrusion_mm, jaw_mm); synthetic
    speakers have no ``neutral`` / ``expression_modes``.  ``verts`` (P, V, 3) float32 is the whole
    synthetic mesh (lips, their inside and the mouth cavity are interleaved with the face in the
    grid order), so ``face_region`` and ``regions["face"]`` are all vertices.
    """
    from ..io.postureset import PATH_KEYS, PostureSet, validate_postures

    params = SpeakerParams.from_seed(seed)
    if isinstance(count, bool) or not isinstance(count, numbers.Integral) or count < 1:
        raise ConfigError(f"count: expected an integer >= 1, got {count!r}")
    base = params.seed if rng_seed is None else rng_seed
    if isinstance(base, bool) or not isinstance(base, numbers.Integral) or base < 0:
        raise ConfigError(f"rng_seed: expected None or an integer >= 0, got {rng_seed!r}")
    rng = np.random.default_rng([int(base), 0x5A27])
    t0 = time.perf_counter()
    arts = [Articulation.from_params(params)] + [_random_articulation(rng) for _ in range(int(count) - 1)]
    verts = articulation_faces(params, arts)
    _, faces, paths, axis = synth_face(params, arts[0])
    n_v = verts.shape[1]
    ps = PostureSet(verts=verts, faces=faces.astype(np.int32), axis=axis,
                    **{k: paths[k].astype(np.int32) for k in PATH_KEYS},
                    expr_weights=np.stack([a.as_array() for a in arts]).astype(np.float32),
                    face_region=(0, n_v), regions={"face": (0, n_v)})
    log.info("synthetic postures: speaker seed %d, %d postures of %d vertices, %.2f s", params.seed, len(arts),
             n_v, time.perf_counter() - t0)
    return validate_postures(ps, "synthetic postures")


# --------------------------------------------------------------------------- syllables
#: Bilabial closures: consonant → (closure opening mm (negative: pressed), closure hold s).
CONSONANTS: dict[str, tuple[float, float]] = {"p": (-1.5, 0.11), "b": (-1.2, 0.10), "m": (-0.6, 0.09)}
#: Vowel targets: vowel → Articulation.
VOWELS: dict[str, Articulation] = {
    "a": Articulation(opening_mm=11.0, spread=0.0, protrusion_mm=0.0, jaw_mm=5.5),
    "e": Articulation(opening_mm=7.0, spread=0.06, protrusion_mm=0.0, jaw_mm=3.5),
    "i": Articulation(opening_mm=4.0, spread=0.12, protrusion_mm=0.0, jaw_mm=1.5),
    "o": Articulation(opening_mm=8.0, spread=-0.08, protrusion_mm=2.5, jaw_mm=4.0),
    "u": Articulation(opening_mm=3.0, spread=-0.12, protrusion_mm=3.5, jaw_mm=1.0),
}
CLOSE_S = 0.05  #: rest → closure
RELEASE_S = 0.04  #: closure → vowel
VOWEL_S = 0.07  #: vowel hold
OFFSET_S = 0.07  #: vowel → rest
LEAD_S = 0.3  #: silence at the start and at the end


def _parse_syllables(text) -> list[tuple[str, str]]:
    if not isinstance(text, str):
        raise ConfigError(f"text: expected a string of syllables such as 'ba ma pa', got {type(text).__name__}")
    out = []
    for tok in text.lower().split():
        if len(tok) != 2 or tok[0] not in CONSONANTS or tok[1] not in VOWELS:
            raise ConfigError(f"text: expected space-separated syllables of a consonant in "
                              f"{''.join(CONSONANTS)} and a vowel in {''.join(VOWELS)}, got {tok!r} in {text!r}")
        out.append((tok[0], tok[1]))
    if not out:
        raise ConfigError(f"text: expected at least one syllable such as 'ba', got {text!r}")
    return out


def syllable_track(text: str = "ba ma pa", fps=Fraction(30), params: SpeakerParams | None = None,
                   syllable_s: float = 0.4) -> tuple[list[Articulation], np.ndarray, list[tuple[float, float]]]:
    """A built-in bilabial syllable sequence: ``(articulations, times, burst_times)``.

    ``text``: space-separated syllables, consonant b / m / p + vowel a / e / i / o / u.  The
    speaker (``params``, default seed 0) rests in its own articulation (:meth:`Articulation.from_params`)
    for :data:`LEAD_S` = 0.3 s at the start and at the end and between syllables.  Each syllable
    takes ``syllable_s`` s: the lips close in 0.05 s to the consonant's :data:`CONSONANTS` opening
    (pressed: p −1.5, b −1.2, m −0.6 mm, jaw 0, half the vowel's spread and protrusion anticipated),
    hold it (p 0.11, b 0.10, m 0.09 s), release in 0.04 s into the vowel (:data:`VOWELS`: a 11 mm
    open, i 4 mm spread, u 3 mm protruded, ...), hold it 0.07 s, return to rest in 0.07 s and
    pause for the rest of the slot.  All transitions are cosine ramps of every articulation value.

    ``times``: ``(T,) float64`` s, frame k at k / fps (T = ceil(duration · fps), duration =
    2 · 0.3 + n · syllable_s); ``articulations``: T :class:`Articulation`; ``burst_times``: per
    syllable ``(start, stop)`` s of the release burst + vowel: from the instant the lips part
    (the opening crosses 0 during the release) to halfway back to rest.
    """
    from ..io.rates import parse_fps

    sylls = _parse_syllables(text)
    fps = parse_fps(fps)
    if fps <= 0:
        raise ConfigError(f"fps: expected a positive rate, got {fps}")
    params = _check_params(params)
    gesture = CLOSE_S + max(h for _, h in CONSONANTS.values()) + RELEASE_S + VOWEL_S + OFFSET_S
    if isinstance(syllable_s, bool) or not isinstance(syllable_s, numbers.Real) or not (
            math.isfinite(syllable_s) and gesture <= syllable_s <= 5.0):
        raise ConfigError(f"syllable_s: expected seconds in [{gesture:g}, 5], got {syllable_s!r}")
    rest = Articulation.from_params(params).as_array()
    key_t, key_v = [0.0], [rest]
    bursts = []
    for i, (c, v) in enumerate(sylls):
        c_open, hold = CONSONANTS[c]
        vow = VOWELS[v]
        closure = Articulation(opening_mm=c_open, spread=0.5 * vow.spread, protrusion_mm=0.5 * vow.protrusion_mm,
                               jaw_mm=0.0).as_array()
        t = LEAD_S + i * float(syllable_s)
        t_close, t_rel = t + CLOSE_S, t + CLOSE_S + hold
        t_vow = t_rel + RELEASE_S
        t_off = t_vow + VOWEL_S
        key_t += [t, t_close, t_rel, t_vow, t_off, t_off + OFFSET_S]
        key_v += [rest, closure, closure, vow.as_array(), vow.as_array(), rest]
        # the lips part where the cosine ramp of the opening crosses 0
        q = -c_open / (vow.opening_mm - c_open)
        t_part = t_rel + RELEASE_S * math.acos(1.0 - 2.0 * q) / math.pi
        bursts.append((t_part, t_off + 0.5 * OFFSET_S))
    duration = 2 * LEAD_S + len(sylls) * float(syllable_s)
    key_t.append(duration)
    key_v.append(rest)
    key_t, key_v = np.asarray(key_t), np.stack(key_v)
    n_frames = int(math.ceil(Fraction(duration).limit_denominator(10 ** 6) * fps))
    times = np.array([float(Fraction(k) / fps) for k in range(n_frames)])
    seg = np.clip(np.searchsorted(key_t, times, side="right") - 1, 0, len(key_t) - 2)
    t0, t1 = key_t[seg], key_t[seg + 1]
    s = np.where(t1 > t0, (times - t0) / np.where(t1 > t0, t1 - t0, 1.0), 1.0)
    w = (0.5 * (1.0 - np.cos(np.pi * np.clip(s, 0.0, 1.0))))[:, None]
    vals = key_v[seg] * (1.0 - w) + key_v[seg + 1] * w
    lo = np.array([_ART_RANGES[n][0] for n in ARTICULATION_NAMES])
    hi = np.array([_ART_RANGES[n][1] for n in ARTICULATION_NAMES])
    arts = [Articulation.from_array(np.clip(v, lo, hi)) for v in vals]
    return arts, times, bursts
