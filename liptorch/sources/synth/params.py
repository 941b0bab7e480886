"""Synthetic speaker: the speaker and articulation parameters and the shape constants."""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields

import numpy as np

from ...errors import ConfigError

__all__ = ["SpeakerParams", "Articulation", "ARTICULATION_NAMES"]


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
#: Allowed (not sampled) ranges of the :class:`SpeakerParams` fields, for validation.
PARAM_RANGES = {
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
        for name, (lo, hi) in PARAM_RANGES.items():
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


#: Allowed ranges of the :class:`Articulation` fields.
ARTICULATION_RANGES = {"opening_mm": (-5.0, 25.0), "spread": (-0.3, 0.3), "protrusion_mm": (0.0, 6.0),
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
        for name, (lo, hi) in ARTICULATION_RANGES.items():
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


def check_params(params) -> SpeakerParams:
    """``params`` (None: the defaults) as a SpeakerParams, else a ConfigError naming it."""
    params = SpeakerParams() if params is None else params
    if not isinstance(params, SpeakerParams):
        raise ConfigError(f"params: expected a SpeakerParams, got {type(params).__name__}")
    return params


def check_articulation(art, name: str = "articulation") -> Articulation:
    """``art`` when it is an Articulation, else a ConfigError naming ``name``."""
    if not isinstance(art, Articulation):
        raise ConfigError(f"{name}: expected an Articulation, got {type(art).__name__}")
    return art


def axis_array() -> np.ndarray:
    """(3, 3) float64 rows: the scanner axis origin, its direction and the face's front."""
    return np.array([AXIS_ORIGIN, AXIS_DIRECTION, FRONT], dtype=np.float64)
