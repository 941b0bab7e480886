"""Requested closures of the animator (a bilabial, a sealed rest).

:class:`LipSeals` is the seal half of :class:`~.animator.LipAnimator` (a mixin): which frames
are sealed (:meth:`LipSeals.check_seal`), which sections a seal closes and the level meeting
line it closes them to; the correction itself is the contact correction's
(:meth:`~.contact.LipContact._correct`).

Shapes: T frames, F sealed frames, S sections, Nu / Nl the upper / lower strip's sections
(+ 2 corners).
"""
from __future__ import annotations

import torch

from ..errors import ConfigError
from ..geometry.contours import interp_monotone


class LipSeals:
    """Requested closures of :class:`~.animator.LipAnimator` (module docstring)."""

    #: a requested closure closes the gaps of the sections between this share of the mouth's
    #: width from each corner and the other corner's (the corners keep their own shape)
    SEAL_CORNER_MARGIN = 0.06
    #: the level seal's blend: from this share of the width from a corner (weight 0) to this
    #: one (weight 1, the level meeting height; :meth:`_level`)
    SEAL_LEVEL = (0.06, 0.1)

    def _sealable(self, q: torch.Tensor):
        """q: (F, S, 2) margins → (F, Nu+2), (F, Nl+2) bool: the strip sections a seal closes.

        The outer 6 % of the mouth's width on each side is left as the lips are: there the two
        lips converge to the shared corner anyway, and pressing the lower lip's last section
        (2.5 mm from the corner, the sections there are sparse) up to the meeting line made its
        long triangles to the corner rise over the upper lip's last sections between their
        vertices (0.27 mm of surface overlap on ICT identity 4242, 0.07 mm with the margin)."""
        su, sl = self.strip_upper, self.strip_lower
        a, b = q[:, :1, 0], q[:, self.config.layout.corner_b:self.config.layout.corner_b + 1, 0]
        span = b - a
        span = torch.where(span.abs() < 1e-9, torch.full_like(span, 1e-9), span)
        m = self.SEAL_CORNER_MARGIN

        def inner(th):
            s = (th - a) / span
            return (s >= m) & (s <= 1 - m)

        return inner(q[:, su, 0]), inner(q[:, sl, 0])

    def _level(self, q: torch.Tensor, z_u: torch.Tensor, z_l: torch.Tensor, shut: torch.Tensor):
        """The pseudo inner contour of a sealed frame, level across the middle of the mouth.

        q: (F, S, 2) margins; z_u, z_l: (F, Nu+2), (F, Nl+2) the meeting heights at the upper and
        lower strip sections; shut: (F, 1) bool → (the levelled heights (F, Nu+2), (F, Nl+2),
        and where they apply (F, Nu+2), (F, Nl+2) bool: the sections of shut frames in the
        middle two thirds).  They are computed once, from the meeting line before correction,
        and stay the targets of those sections through every pass.

        Over the mouth but its outer tenths (θ between ``SEAL_LEVEL[1]`` and 1 − that of the
        way from corner to corner) the lips of a requested closure meet at one height, the mean
        meeting height there; from ``SEAL_LEVEL[0]`` (the sealable sections' edge) a
        raised-cosine blend joins it to the meeting heights toward the corners.  A sealed mouth
        then reads as sealed by any measure of the middle (the upper lip's lowest point minus
        the lower lip's highest ≈ 0, and the contact line over the middle two thirds), not only
        section by section (the free contact line sags by up to 0.5 mm across the middle on
        ICT speakers, the tubercle of the upper lip).  The level must cover the middle two
        thirds: on a sloping contact line the slice separation keeps the lips apart by the
        slope times its window (:mod:`.separation`), a slit of 0.1-0.2 mm.
        """
        su, sl = self.strip_upper, self.strip_lower
        a, b = q[:, :1, 0], q[:, self.config.layout.corner_b:self.config.layout.corner_b + 1, 0]
        span = (b - a).abs().clamp_min(1e-9)

        lo, hi = self.SEAL_LEVEL

        def weight(th):
            s = ((th - a) / span * torch.sign(b - a)).clamp(0, 1)
            d = torch.minimum(s, 1 - s)  # distance from the nearer corner, 0..0.5
            t = ((d - lo) / (hi - lo)).clamp(0, 1)  # 0 at lo (and 1 − lo), 1 at hi (and 1 − hi)
            return 0.5 - 0.5 * torch.cos(torch.pi * t)

        w_u, w_l = weight(q[:, su, 0]), weight(q[:, sl, 0])
        full = torch.cat([w_u, w_l], 1) >= 1 - 1e-9
        z_all = torch.cat([z_u, z_l], 1)
        level = (z_all * full).sum(1, keepdim=True) / full.sum(1, keepdim=True).clamp_min(1)
        has = full.any(1, keepdim=True) & shut
        lvl_l = z_l + w_l * (level - z_l)
        # the upper lip's targets on the lower lip's target line (piecewise linear in θ between
        # the lower sections), so an upper margin at its target lies exactly on the lower margin line
        tu = torch.cummax(q[:, su, 0], 1).values
        tl = torch.cummax(q[:, sl, 0], 1).values
        lvl_u = interp_monotone(tu, tl, lvl_l.unsqueeze(-1)).squeeze(-1)
        return lvl_u, lvl_l, has & (w_u > 0), has & (w_l > 0)


    def _press(self, verts: torch.Tensor, q: torch.Tensor, seal: torch.Tensor) -> torch.Tensor:
        """Sealed frames' sections pressed onto their meeting line: the whole margin, not only
        its samples.  verts: (B, V, 3) after the section correction; q: (B, S, 2) the margins
        before it; seal: (B,) bool → verts (B, V, 3).

        The correction puts each section's *margin* (its curve's extreme along the section
        plane's height axis) on the level meeting line, but a section's curve runs on past its
        margin: inside the mouth the upper lip's samples dip below the meeting height and the
        lower lip's rise above it (0.2-0.6 mm on ICT identity 4242), so the slice separation,
        which is vertical, parts the lips by that overlap and lifts the margins off the line (a
        slit of 0.6 mm at a /p/, 0.9 mm at rest, the teeth visible through it).  Here every
        sealable section of a sealed frame (:meth:`_level`'s weight > 0) is pressed onto its
        target height c: its margin to c exactly, the upper lip's other samples to at least c,
        the lower lip's to at most c (moved along the up axis; pressed lips flatten against each
        other).  Where the meeting line is level both lips' envelopes are c in every slice, so
        the separation moves nothing and the margins, and the chords between them, stay on c."""
        frames = seal.nonzero().squeeze(1)
        if not len(frames):
            return verts
        qs = q[frames]
        _, _, z_u, z_l = self._overlap(qs)
        lvl_u, lvl_l, at_u, at_l = self._level(qs, z_u, z_l, torch.ones_like(qs[:, :1, 0], dtype=torch.bool))
        S, M, mv = qs.shape[1], self.config.samples, self.config.visible_samples
        dt = verts.dtype
        c = torch.full((len(frames), S), float("nan"), dtype=dt, device=verts.device)
        c[:, self.strip_lower] = torch.where(at_l, lvl_l, c[:, self.strip_lower])
        c[:, self.strip_upper] = torch.where(at_u, lvl_u, c[:, self.strip_upper])
        up = self.up.to(dt)
        v = verts[frames].reshape(len(frames), S, M, 3)
        h = (v - self.origin.to(dt)) @ up                                   # (F, S, M)
        c = torch.where(torch.isnan(c), h[..., mv - 1], c)  # the others at their own margin
        upper = (self.lip.reshape(S, M)[:, 0] == 0)[None, :, None]
        margin = torch.arange(M, device=verts.device) == mv - 1
        press = torch.where(upper, torch.maximum(h, c[..., None]), torch.minimum(h, c[..., None]))
        press = torch.where(margin, c[..., None], press)
        dh = press - h
        out = verts.clone()
        out[frames] = (v + dh[..., None] * up).reshape(len(frames), S * M, 3)
        return out

    def check_seal(self, seal, coeffs: torch.Tensor) -> torch.Tensor | None:
        """None, or seal as a (T,) bool tensor on the coefficients' device."""
        if seal is None:
            return None
        seal = torch.as_tensor(seal, device=coeffs.device)
        if seal.dtype != torch.bool or tuple(seal.shape) != (coeffs.shape[0],):
            raise ConfigError(f"seal: expected ({coeffs.shape[0]},) bool (one flag per frame), got "
                              f"{tuple(seal.shape)} {seal.dtype}")
        if not bool(seal.any()):
            return None
        if not self.contact:
            raise ConfigError("seal: requested closures need contact correction; got contact=False")
        if self.backend == "native":
            raise ConfigError("backend: expected the native kernel to apply, got: requested closures "
                              "(seal) run on the PyTorch path")
        return seal



__all__ = ["LipSeals"]
