"""Closures of graded strength: ``σ·sealed + (1 − σ)·unsealed`` lips per frame.

A capture does not switch a closure on in one frame: ARKit's MouthClose rises toward JawOpen
over several frames (:func:`liptorch.motion.arkit.arkit_seal_strength`).  :func:`run_with_strength`
animates a sequence whose frames carry a closure strength σ in [0, 1]: the frames with σ > 0
sealed (the animator's requested closure), those with 0 < σ < 1 once more unsealed, and their
lips mixed vertex by vertex.  σ = 1 is the sealed frame, σ = 0 the motion model's own lips, and
a σ that rises continuously closes the lips continuously (a seal switched on within one frame
showed as a 2.7 mm step of the gap).  The penetration of a mixed frame is the animator's own
margin measure of the mixed lips.

Shapes: T frames, P motion components, V lip vertices.
"""
from __future__ import annotations

import numpy as np
import torch

from ..errors import ConfigError
from .animator import run_animation


def check_strength(strength, T: int) -> np.ndarray:
    """strength: (T,) bool or float in [0, 1] (tensor or array) → (T,) float64."""
    s = strength.detach().cpu().numpy() if isinstance(strength, torch.Tensor) else np.asarray(strength)
    if s.shape != (T,) or not (s.dtype == bool or np.issubdtype(s.dtype, np.floating)):
        raise ConfigError(f"strength: expected ({T},) bool or float (one per frame), got "
                          f"{s.shape} {s.dtype}")
    s = s.astype(np.float64)
    if not np.isfinite(s).all() or (s < 0).any() or (s > 1).any():
        raise ConfigError("strength: expected values in [0, 1], got "
                          f"{float(np.nanmin(s)) if np.isfinite(s).any() else 'NaN'} .. "
                          f"{float(np.nanmax(s)) if np.isfinite(s).any() else 'NaN'}")
    return s


def run_with_strength(animator, coeffs: torch.Tensor, strength, progress=None) -> tuple:
    """:func:`~.animator.run_animation` with a closure strength per frame.

    coeffs: (T, P) float; strength: (T,) bool or float in [0, 1] (bool: sealed or not, the
    plain requested closure) → (lips (T, V, 3) float32, corrected (T,) bool, report): the report
    is run_animation's (``frames`` = T, ``sealed_frames`` the frames with σ = 1) plus
    ``partial_frames`` (0 < σ < 1) and ``max_penetration_after_mm`` over the mixed lips too."""
    T = int(coeffs.shape[0])
    s = check_strength(strength, T)
    partial = (s > 0) & (s < 1)
    if not partial.any():
        seal = torch.from_numpy(s >= 1)
        lips, corrected, report = run_animation(animator, coeffs, progress=progress,
                                                seal=seal if bool(seal.any()) else None)
        report["partial_frames"] = 0
        return lips, corrected, report
    idx = torch.from_numpy(np.flatnonzero(partial))
    run = torch.cat([coeffs, coeffs[idx]])
    seal = torch.from_numpy(np.concatenate([s > 0, np.zeros(len(idx), bool)]))

    def counted(n):  # the progress of the T frames, not of the unsealed repeats
        if progress is not None:
            progress(n * T / len(run))

    lips, corrected, report = run_animation(animator, run, progress=counted, seal=seal,
                                            per_frame=True)
    pen = report.pop("penetration_after_mm")
    sealed, unsealed = lips[:T], lips[T:]
    w = s[partial].astype(np.float32)[:, None, None]
    out = sealed.copy()
    out[partial] = w * sealed[partial] + (1 - w) * unsealed
    corr = corrected[:T].copy()
    corr[partial] |= corrected[T:]
    pen = pen[:T].copy()
    with torch.no_grad():
        pen[partial] = animator.penetration(torch.from_numpy(out[partial]).double()).cpu().numpy()
    report.update(frames=T, sealed_frames=int((s >= 1).sum()), partial_frames=int(partial.sum()),
                  corrected_frames=int(corr.sum()), max_penetration_after_mm=float(pen.max()))
    return out, corr, report


__all__ = ["check_strength", "run_with_strength"]
