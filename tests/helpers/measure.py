"""Independent lip measures read from a frames file alone."""
from __future__ import annotations

import numpy as np


def gap_mid(lips, ff) -> np.ndarray:
    """Independent measure from frames.npz alone: over the middle third of the mouth (ICT axis,
    y up, x across), the upper lip's lowest visible vertex minus the lower lip's highest, mm."""
    vis = ff.region == 0
    upper = ff.lip == 0
    x = lips[..., 0]
    lo, hi = x[0, vis].min(), x[0, vis].max()
    mid = (x > lo + (hi - lo) / 3) & (x < hi - (hi - lo) / 3) & vis
    return np.array([lips[f, mid[f] & upper, 1].min() - lips[f, mid[f] & ~upper, 1].max()
                     for f in range(len(lips))])
