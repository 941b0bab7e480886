"""Synthetic speaker: the analytic face and mouth geometry (cylindrical coordinates, mm)."""
from __future__ import annotations

import math

import numpy as np

from ...errors import ConfigError
from .params import (
    Articulation, BACK_WALL_EXTRA_MM, BOW_WIDTH, DESCENT, JAW_BAND_MM, JAW_THETA, KAPPA, LIP_EVERSION,
    LIP_SEGMENTS, LIP_THINNING, MOUTH_STEPS, NECK_BAND_MM, NECK_MM, PUCKER_DECAY_MM, PUCKER_WIDTH,
    PUSH_TIP, SKIN_ROLL, SKIN_ROLL_DECAY_MM, SMILE_LIFT_MM, SpeakerParams,
)


# --------------------------------------------------------------------------- analytic model
def gaussian(v, s):
    """The unnormalised Gaussian exp(−½ (v / s)²), elementwise."""
    return np.exp(-0.5 * (v / s) ** 2)


def _face_base(theta, h, radius: float):
    """Bare face radius ρ (mm) at (θ rad, h mm), any broadcastable shapes."""
    r = radius * (1.0 - 0.12 * (1.0 - np.cos(theta)))
    r = r * np.sqrt(np.clip(1.0 - (h / (2.4 * radius)) ** 2, 0.2, None))
    r = r + 5.0 * gaussian(theta, 0.32) * gaussian(h + 3.0, 20.0)  # muzzle
    r = r + 17.0 * gaussian(theta, 0.10) * gaussian(h - 34.0, 8.0)  # nose
    r = r + 7.0 * gaussian(theta, 0.085) * gaussian(h - 52.0, 10.0)  # nasal bridge
    r = r + 6.0 * gaussian(theta, 0.28) * gaussian(h + 42.0, 10.0)  # chin
    r = r - 2.5 * gaussian(theta, 0.35) * gaussian(h + 24.0, 5.0)  # mentolabial sulcus
    r = r - 6.0 * gaussian(np.abs(theta) - 0.33, 0.12) * gaussian(h - 56.0, 6.0)  # eye sockets
    r = r + 3.0 * gaussian(theta, 0.5) * gaussian(h - 68.0, 6.0)  # brow ridge
    r = r + 3.0 * gaussian(np.abs(theta) - 0.6, 0.22) * gaussian(h - 22.0, 14.0)  # cheeks
    return r


def _taper(x, e):
    """sin(πx)^e on [0, 1], 0 outside."""
    return np.sin(np.pi * np.clip(x, 0.0, 1.0)) ** e


class MouthGeometry:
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
            gaussian(max(abs(hc - self.push_centre) - self.push_half, 0.0), PUCKER_DECAY_MM))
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
        u = (self.jaw_delta * gaussian(theta, JAW_THETA) * 0.25 * (1 - np.tanh((h - self.p.corner_lift_mm) / JAW_BAND_MM))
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
        return self.push * lateral * gaussian(np.clip(np.abs(h - self.push_centre) - self.push_half, 0.0, None),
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


def cyl_to_world(rho, theta, h) -> np.ndarray:
    """(..., 3) points (x, y, z) from cylindrical (ρ, θ, h) about the y axis (θ = atan2(x, z))."""
    rho, theta, h = np.broadcast_arrays(rho, theta, h)
    return np.stack([rho * np.sin(theta), h, rho * np.cos(theta)], -1)
