"""The labiodental constraint: in /f v/ frames the lower lip meets the upper incisors' edge.

"Labiodentals bring the lower lip under the upper incisors' edge" (issue 11).  A viseme target
alone does not do it reliably: the coarticulation blend seldom reaches a short phone's target, and
every speaker's lips sit differently against the teeth.  :class:`LabiodentalTuck` corrects the
motion coefficients of the requested frames so that the animated lower lip's top reaches the
incisal edge:

1. **The incisor edge** (:func:`incisor_edge`), in the speaker's cylinder frame (origin, up,
   front): the upper teeth are the vertices of the face's ``teeth`` region that the motion model
   never moves (less than :attr:`LabiodentalSettings.static_mm` at one standard deviation of
   every component: the upper teeth are fixed to the skull, the lower ones move with the jaw);
   among those within ``midline_mm`` of the midline (the mouth corners' midpoint) and within
   ``band_mm`` of the front-most, the lowest point is the edge — the incisal edge of the central
   incisors.
2. **The lower lip's top** (:meth:`LabiodentalTuck.measure`): over the middle third of the mouth
   (θ about the axis, as for the closure gap), the highest visible vertex of the lower lip of the
   animated lips; its height and front position are compared with the edge.
3. **The correction** (:meth:`LabiodentalTuck.tuck`): in each requested frame the lower lip's top
   is brought to ``under_mm`` below and ``behind_mm`` behind the edge (just under and behind it:
   the lower lip contacting the incisal edge).  The lower lip's inner contour follows the
   coefficients linearly, so the step is the smallest coefficient change (in units of each
   component's standard deviation, ridge ``ridge``) that moves the middle of the inner lower
   contour (height and front) by the remaining error; the lips are then animated again and the
   step repeated (``iterations``, stopping within ``tol_mm``), which absorbs the lip model's own
   response to its contours.  The upper lip is free: it is not brought to the lower one (no
   seal), and the step keeps its contour where it was as far as the motion model allows (a soft
   term of weight ``hold_upper``: a 12-component model moves both lips together, and the
   cheapest change alone lifts the upper lip 5-10 mm).  The change is faded in and out over ``ramp_frames`` frames on each side
   (raised cosine), so the lip does not jump at the phone's edges.

The correction works on the *coefficients*, so the face of every frame (rebuilt from them by the
renderer) follows the lip: jaw, chin and the skin around the mouth stay one surface with the
lips.  A speaker without teeth (the built-in synthetic speaker: its motion model has no ``teeth``
region) gets no correction; its labiodental is the viseme target alone.

Shapes: T frames, P motion components, V lip vertices.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import torch

from ..errors import ConfigError

log = logging.getLogger(__name__)

#: the middle of the mouth in θ (between the corners), where the lower lip meets the incisors
MIDDLE = (1.0 / 3.0, 2.0 / 3.0)


@dataclass(frozen=True)
class LabiodentalSettings:
    """Where the lower lip goes and how the edge is found (mm unless stated).

    ``under_mm`` / ``behind_mm``: the lower lip's top is put this far below / behind the
    incisor edge; ``tol_mm``: the iterations stop when the top is this close to that target;
    ``iterations``: animate-and-correct rounds (≥ 1); ``ridge``: weight of the coefficient change
    (in standard deviations) against the contour error (mm²); ``ramp_frames``: frames over which
    the change fades in before and out after a run of requested frames (0: none); ``ramp_ms``:
    with the frame rate given to :meth:`LabiodentalTuck.tuck`, the fade lasts at least this
    long (3 frames were 30 ms at 100 fps: the lip left the incisors at 290 mm/s, faster than a
    talker's lips move);
    ``hold_upper``: weight (against the lower lip's error) of keeping the upper lip's contour
    vertices where they are (0: the upper lip moves however the cheapest change moves it); ``static_mm``,
    ``midline_mm``, ``band_mm``: the edge search (module docstring).
    """

    under_mm: float = 0.4
    behind_mm: float = 0.4
    tol_mm: float = 0.1
    iterations: int = 4
    ridge: float = 0.1
    ramp_frames: int = 3
    ramp_ms: float = 100.0
    hold_upper: float = 1.0
    static_mm: float = 0.05
    midline_mm: float = 5.0
    band_mm: float = 3.0

    def __post_init__(self):
        from ..settings import check_float, check_int

        for name, hi in (("under_mm", 5.0), ("behind_mm", 5.0)):
            check_float(name, getattr(self, name), -5.0, hi)
        check_float("tol_mm", self.tol_mm, 0.0, 5.0, lo_open=True)
        check_int("iterations", self.iterations, 1, 50)
        check_float("ridge", self.ridge, 0.0, 1e6, lo_open=True)
        check_int("ramp_frames", self.ramp_frames, 0, 1000)
        check_float("ramp_ms", self.ramp_ms, 0.0, 1000.0)
        check_float("hold_upper", self.hold_upper, 0.0, 1e6)
        check_float("static_mm", self.static_mm, 0.0, 10.0, lo_open=True)
        check_float("midline_mm", self.midline_mm, 0.0, 50.0, lo_open=True)
        check_float("band_mm", self.band_mm, 0.0, 50.0, lo_open=True)


@dataclass(frozen=True)
class IncisorEdge:
    """The upper incisors' edge: ``point (3,)`` float64 mm; ``height`` and ``front`` (mm along
    the frame's up and front from its origin); ``vertex``: its index in the face mesh."""

    point: np.ndarray
    height: float
    front: float
    vertex: int


def _frame(animator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    o, u, f = (t.detach().cpu().double().numpy().reshape(3) for t in
               (animator.origin, animator.up, animator.front))
    u = u / np.linalg.norm(u)
    f = f - (f @ u) * u
    f = f / np.linalg.norm(f)
    return o, u, f, np.cross(u, f)


def incisor_edge(motion, animator, settings: LabiodentalSettings | None = None) -> IncisorEdge | None:
    """The upper incisors' edge of ``motion``'s face (a :class:`~liptorch.motion.pca.MotionModel`)
    in ``animator``'s frame (a :class:`~.animator.LipAnimator`), or None when the face has no
    ``teeth`` region or no upper teeth near the midline (module docstring)."""
    s = LabiodentalSettings() if settings is None else settings
    if "teeth" not in motion.regions:
        return None
    a, b = motion.regions["teeth"]
    comps = motion.components[:, a:b].detach().cpu().double()              # (P, n, 3)
    sigma = motion.explained_variance.detach().cpu().double().clamp_min(0).sqrt()
    moves = (comps.norm(dim=-1) * sigma[:, None]).amax(0).numpy()           # (n,) mm at 1 σ
    upper = np.flatnonzero(moves < s.static_mm) + a
    if not len(upper):
        return None
    o, u, f, side = _frame(animator)
    mean = motion.mean.detach().cpu().double().numpy()
    ou = motion.paths["outer_upper"].cpu().numpy()
    centre = 0.5 * (mean[ou[0]] + mean[ou[-1]]) - o                          # the mouth's middle
    rel = mean[upper] - o
    near = np.abs((rel - centre) @ side) < s.midline_mm
    if not near.any():
        return None
    rel, upper = rel[near], upper[near]
    fr = rel @ f
    band = fr > fr.max() - s.band_mm
    h = np.where(band, rel @ u, np.inf)
    i = int(np.argmin(h))
    return IncisorEdge(point=mean[upper[i]].copy(), height=float(h[i]), front=float(fr[i]),
                       vertex=int(upper[i]))


class LabiodentalTuck:
    """The labiodental correction of one speaker and motion model (module docstring).

    ``animator``: the speaker's :class:`~.animator.LipAnimator` (its frame and lips); ``motion``:
    the :class:`~liptorch.motion.pca.MotionModel` it was made with; :attr:`edge` is None for a
    speaker without teeth, and :meth:`tuck` then returns the coefficients unchanged.
    """

    def __init__(self, animator, motion, settings: LabiodentalSettings | None = None):
        if not isinstance(settings, (LabiodentalSettings, type(None))):
            raise ConfigError(f"settings: expected LabiodentalSettings, got {type(settings).__name__}")
        if motion.n_components != animator.n_components:
            raise ConfigError(f"motion: expected the animator's {animator.n_components} "
                              f"components, got {motion.n_components}")
        self.settings = LabiodentalSettings() if settings is None else settings
        self.animator = animator
        self.edge = incisor_edge(motion, animator, self.settings)
        o, u, f, side = _frame(animator)
        self._frame = (o, u, f, side)
        il = motion.paths["inner_lower"].cpu().long()
        mean = motion.mean.detach().cpu().double()[il].numpy()
        th = np.arctan2((mean - o) @ side, (mean - o) @ f)
        lo, hi = th[0], th[-1]                   # the inner contours run corner to corner
        lo, hi = min(lo, hi), max(lo, hi)
        mid = (th > lo + (hi - lo) * MIDDLE[0]) & (th < lo + (hi - lo) * MIDDLE[1])
        if not mid.any():                        # a coarse contour: its vertex nearest the middle
            mid = np.arange(len(th)) == int(np.argmin(np.abs(th - 0.5 * (lo + hi))))
        comps = motion.components.detach().cpu().double()[:, il[torch.from_numpy(mid)]]  # (P, n, 3)
        # d(height, front)/dc of the middle of the inner lower contour: (2, P)
        jac = torch.stack([comps @ torch.from_numpy(u), comps @ torch.from_numpy(f)]).mean(-1)
        self._jac = jac
        # the upper lip's contour vertices (x, y, z): (3·n_u, P), held where they are
        iu = torch.cat([motion.paths[k].cpu().long() for k in ("inner_upper", "outer_upper")])
        up_rows = motion.components.detach().cpu().double()[:, iu].reshape(motion.n_components, -1).T
        self._upper = up_rows * math.sqrt(self.settings.hold_upper / len(iu))
        self._sigma = motion.explained_variance.detach().cpu().double().clamp_min(1e-12).sqrt()
        if self.edge is None:
            log.info("labiodental: no upper teeth in the motion model's face: the labiodental "
                     "is the viseme target alone")
        else:
            log.info("labiodental: upper incisor edge at height %.2f mm, front %.2f mm (vertex "
                     "%d)", self.edge.height, self.edge.front, self.edge.vertex)

    @property
    def target(self) -> tuple[float, float] | None:
        """``(height, front)`` mm where the lower lip's top is put, or None without teeth."""
        if self.edge is None:
            return None
        return (self.edge.height - self.settings.under_mm, self.edge.front - self.settings.behind_mm)

    def measure(self, lips) -> np.ndarray:
        """``lips: (T, V, 3)`` (tensor or array, mm) → ``(T, 2)`` float64: the lower lip's top
        over the middle third of the mouth, ``[height, front]`` mm in the speaker's frame."""
        a = self.animator
        x = lips.detach().cpu().double().numpy() if isinstance(lips, torch.Tensor) \
            else np.asarray(lips, dtype=np.float64)
        if x.ndim != 3 or x.shape[1:] != (a.region.numel(), 3):
            raise ConfigError(f"lips: expected (T, {a.region.numel()}, 3), got {x.shape}")
        o, u, f, side = self._frame
        vis = a.region.cpu().numpy() == 0
        lower = a.lip.cpu().numpy() == 1
        rel = x - o
        th = np.arctan2(rel @ side, rel @ f)                    # (T, V)
        thv = np.where(vis, th, np.nan)
        lo, hi = np.nanmin(thv, 1, keepdims=True), np.nanmax(thv, 1, keepdims=True)
        mid = vis & lower & (th > lo + (hi - lo) * MIDDLE[0]) & (th < lo + (hi - lo) * MIDDLE[1])
        z = np.where(mid, rel @ u, -np.inf)
        top = np.argmax(z, 1)
        pts = rel[np.arange(len(x)), top]
        return np.stack([pts @ u, pts @ f], -1)

    def edge_offset(self, lips) -> np.ndarray:
        """``(T, 3)`` float64 mm: how far the lower lip's top is ``[under, behind]`` the edge
        (positive: below it, behind it) and its distance from the edge in the (up, front)
        plane; NaN without teeth."""
        top = self.measure(lips)
        if self.edge is None:
            return np.full((len(top), 3), np.nan)
        under = self.edge.height - top[:, 0]
        behind = self.edge.front - top[:, 1]
        return np.stack([under, behind, np.hypot(under, behind)], -1)

    def ramp_frames(self, fps=None) -> int:
        """The frames the change fades over on each side: ``ramp_frames``, and with ``fps`` at
        least ⌈ramp_ms · fps / 1000⌉."""
        n = self.settings.ramp_frames
        if fps is None or self.settings.ramp_ms == 0:
            return n
        rate = float(fps)
        if not math.isfinite(rate) or rate <= 0:
            raise ConfigError(f"fps: expected a frame rate > 0, got {fps!r}")
        return max(n, int(math.ceil(self.settings.ramp_ms * rate / 1000.0 - 1e-9)))

    def _lips(self, coeffs: torch.Tensor) -> np.ndarray:
        from .animator import run_animation

        return run_animation(self.animator, coeffs)[0]

    def tuck(self, coeffs: torch.Tensor, frames, fps=None) -> torch.Tensor:
        """``coeffs: (T, P)`` float, ``frames: (T,)`` bool (the labiodental requests), ``fps``
        the frame rate or None → corrected ``(T, P)`` coefficients (same dtype and device).
        Unchanged without teeth or requests.  The change fades in and out over
        ``ramp_frames`` frames, or with ``fps`` over at least ``ramp_ms``."""

        if not isinstance(coeffs, torch.Tensor) or coeffs.dim() != 2 \
                or coeffs.shape[1] != self.animator.n_components or not coeffs.is_floating_point():
            raise ConfigError(f"coeffs: expected a (T, {self.animator.n_components}) float tensor, "
                              f"got {getattr(coeffs, 'shape', type(coeffs).__name__)}")
        req = torch.as_tensor(frames)
        if req.dtype != torch.bool or tuple(req.shape) != (coeffs.shape[0],):
            raise ConfigError(f"frames: expected ({coeffs.shape[0]},) bool (one flag per frame), "
                              f"got {tuple(req.shape)} {req.dtype}")
        req = req.cpu().numpy()
        if self.edge is None or not req.any():
            return coeffs
        s = self.settings
        idx = np.flatnonzero(req)
        c = coeffs.detach().to(device="cpu", dtype=torch.float64)[idx].clone()    # (F, P)
        target = torch.tensor(self.target, dtype=torch.float64)
        a = self._jac * self._sigma                                               # (2, P)
        h = self._upper * self._sigma                                             # (3·n_u, P)
        # least squares in σ units: u = (AᵀA + HᵀH + λI)⁻¹ Aᵀ e, Δc = σ·u (H holds the upper lip)
        eye = torch.eye(a.shape[1], dtype=torch.float64)
        solve = torch.linalg.inv(a.T @ a + h.T @ h + s.ridge * eye) @ a.T
        for _ in range(s.iterations):
            top = torch.from_numpy(self.measure(self._lips(c.to(coeffs.dtype))))  # (F, 2)
            err = target - top
            if float(err.norm(dim=1).max()) <= s.tol_mm:
                break
            c = c + (err @ solve.T) * self._sigma
        delta = torch.zeros(coeffs.shape, dtype=torch.float64)
        delta[idx] = c - coeffs.detach().to(device="cpu", dtype=torch.float64)[idx]
        delta = _ramp(delta, req, self.ramp_frames(fps))
        log.info("labiodental: %d frames tucked under the incisor edge", len(idx))
        return (coeffs.detach().to(torch.float64).cpu() + delta).to(device=coeffs.device,
                                                                    dtype=coeffs.dtype)


def _ramp(delta: torch.Tensor, req: np.ndarray, n: int) -> torch.Tensor:
    """Fade ``delta (T, P)`` (nonzero at the ``req (T,)`` frames) in and out over ``n`` frames
    beside each run of requested frames: a raised cosine toward the nearest requested frame's
    change."""
    if n == 0:
        return delta
    T = len(req)
    idx = np.flatnonzero(req)
    out = delta.clone()
    for k in range(T):
        if req[k]:
            continue
        j = idx[np.argmin(np.abs(idx - k))]
        d = abs(int(j) - k)
        if d <= n:
            out[k] = delta[j] * 0.5 * (1.0 + math.cos(math.pi * d / (n + 1)))
    return out


__all__ = ["IncisorEdge", "LabiodentalSettings", "LabiodentalTuck", "incisor_edge"]
