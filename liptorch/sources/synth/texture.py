"""Synthetic speaker: the skin and lip texture image and its layout."""
from __future__ import annotations

import numpy as np

from .mouth import MouthGeometry, gaussian
from .params import H_RANGE_MM, MOUTH_STEPS, SpeakerParams, TEXTURE_SIZE, THETA_MAX_DEG


def mouth_columns() -> tuple[np.ndarray, np.ndarray]:
    """Mouth column positions x (sorted, 0 and 1 included) and their step index k (−1 for refined)."""
    k = np.arange(MOUTH_STEPS + 1)
    extra = np.array([0.1, 0.25, 0.5]) / MOUTH_STEPS
    x = np.concatenate([k / MOUTH_STEPS, extra, 1 - extra])
    kk = np.concatenate([k, -np.ones(2 * len(extra), dtype=int)])
    order = np.argsort(x, kind="stable")
    return x[order], kk[order]


def make_texture(m: MouthGeometry, p: SpeakerParams) -> tuple[np.ndarray, dict]:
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
    blend(sl, 0.55 * np.exp(-(((np.abs(T) - 0.30) / 0.14) ** 4)) * gaussian(Z - 67.0, 1.8), (95, 66, 50))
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
