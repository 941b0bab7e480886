"""Lip contact of the animator (steps 3-4 of :mod:`.animator` and its last step).

:class:`LipContact` is the contact half of :class:`~.animator.LipAnimator` (a mixin: it reads
the animator's buffers): the lip margins in (θ, z), the group bounding boxes, the per-section
overlap test, the section correction toward the pseudo inner contour, the slice separation of
:mod:`.separation` and the margin step after it, and liptorch's penetration measure.

Shapes: B (or F, a subset of the) frames, S sections, Nu / Nl the upper / lower strip's
sections (+ 2 corners), G groups, M samples per section, V lip vertices.
"""
from __future__ import annotations

from dataclasses import replace

import torch

from ..geometry.contours import interp_monotone
from ..geometry.cylinder import CylinderFrame
from ..geometry.sections import q_coords
from ..geometry.thickness import turn_toward
from .result import AnimationResult
from .separation import separate

#: contact groups per lip across the mouth
N_GROUPS = 4


class LipContact:
    """Contact detection and correction of :class:`~.animator.LipAnimator` (module docstring)."""

    def _separate(self, res: AnimationResult) -> AnimationResult:
        """The slice-by-slice separation of both backends' output (:mod:`.separation`): the
        moved sections join ``corrected``, and ``penetration_after`` is the larger of the margin
        measure and the slice overlap left (mm)."""
        dt = res.verts.dtype  # in float64 whatever the dtype: the bins must not follow rounding
        verts, moved = separate(res.verts.double(), self.lip, self.origin, self.up, self.front,
                                edges=self.edges)
        verts, lifted = self._part_margins(verts)
        moved = moved | lifted
        verts = verts.to(dt)
        corrected = res.corrected
        if bool(moved.any()):
            dv = (verts - res.verts).abs().sum(-1) > 0  # (B, V)
            S = corrected.shape[1]
            per_section = dv.reshape(dv.shape[0], S, -1).any(-1)
            corrected = corrected | per_section
        return AnimationResult(verts, res.flagged, corrected, res.penetration_before,
                               self.penetration(verts).to(res.penetration_after.dtype))

    #: the margin step's passes and its falloff along a section (samples beside the margin)
    MARGIN_PASSES = 3
    MARGIN_FALLOFF = (0.5, 1.0, 0.5)

    def _part_margins(self, verts: torch.Tensor):
        """The last step of contact: where a lip margin still lies inside the other lip's margin
        line (the margin measure of :meth:`penetration`, what the section passes leave where the
        two lips' sections interpolate the pseudo inner contour differently), that margin moves
        out of it along the up axis, with its neighbouring samples of the section
        (``MARGIN_FALLOFF``), in ``MARGIN_PASSES`` passes.  Upper margins only rise and lower
        ones only sink, so the slice separation's guarantee stays.  verts: (B, V, 3) float64 →
        (verts, moved (B,) bool)."""
        B = verts.shape[0]
        M, mv = self.config.samples, self.config.visible_samples
        S = self.config.layout.n_sections
        up = self.up.to(verts.dtype)
        su, sl = self.strip_upper[1:-1], self.strip_lower[1:-1]  # the corners are shared: kept
        fall = torch.zeros(M, dtype=verts.dtype, device=verts.device)
        k = len(self.MARGIN_FALLOFF) // 2
        for i, w in enumerate(self.MARGIN_FALLOFF):
            j = mv - 1 + i - k
            if 0 <= j < M:
                fall[j] = w
        moved = torch.zeros(B, dtype=torch.bool, device=verts.device)
        for _ in range(self.MARGIN_PASSES):
            pen_u, pen_l = self._margin_overlaps(verts)
            lift_u, sink_l = pen_u[:, 1:-1].clamp_min(0), pen_l[:, 1:-1].clamp_min(0)
            if not bool((lift_u > 1e-6).any() or (sink_l > 1e-6).any()):
                break
            dz = torch.zeros(B, S, dtype=verts.dtype, device=verts.device)
            dz[:, su] = lift_u
            dz[:, sl] = -sink_l
            verts = verts + (dz[:, :, None] * fall).reshape(B, S * M, 1) * up
            moved = moved | (dz != 0).any(1)
        return verts, moved

    def _margin_overlaps(self, verts: torch.Tensor):
        """(B, V, 3) → how far each upper-strip margin lies below the lower lip's margin line and
        each lower-strip margin above the upper lip's, (B, Nu+2), (B, Nl+2) mm (0 where the other
        line does not reach, and at the two corners, which both lines share).  A margin line is
        linear between its margins in section order, θ made non-decreasing by a running maximum
        (a margin that runs back past its neighbour, as next to a corner by a few hundredths of a
        mm, is held at the neighbour's θ): the convention of the correction's per-section test on
        both backends (:meth:`_overlap`), so ``penetration_before`` and ``_after`` measure alike."""
        dt = verts.dtype
        M, mv = self.config.samples, self.config.visible_samples
        ext = verts.reshape(verts.shape[0], -1, M, 3)[:, :, mv - 1]
        frame = CylinderFrame(*(t.to(dt) for t in (self.origin, self.up, self.front)))
        q = q_coords(frame.to_cyl(ext), torch.ones(verts.shape[0], dtype=dt, device=verts.device))
        qu, ql = q[:, self.strip_upper], q[:, self.strip_lower]

        def inside(a, b):  # b's margin line at a's margins minus a's heights, where b reaches
            ta, tb = torch.cummax(a[..., 0], 1).values, torch.cummax(b[..., 0], 1).values
            at = interp_monotone(ta, tb, b[..., 1:]).squeeze(-1)
            reach = (ta >= tb[:, :1]) & (ta <= tb[:, -1:])
            reach[:, 0] = reach[:, -1] = False  # the corners: on both lines
            return torch.where(reach, at - a[..., 1], torch.zeros_like(at))

        return inside(qu, ql), -inside(ql, qu)

    def penetration(self, verts: torch.Tensor) -> torch.Tensor:
        """verts: (B, V, 3) lips → (B,) mm ≥ 0, liptorch's own penetration measure: how far a lip
        margin lies inside the other lip's margin line at the same θ (each lip's margins in
        section order, linear between them: :meth:`_margin_overlaps`).  The other measure, the
        slice overlap (the upper lip's lowest point below the lower lip's highest in a vertical
        slice up to 1 mm wide, vertices and points along the mesh edges,
        :func:`.separation.slice_overlap`), is 0 after
        :func:`.separation.separate` by construction (proved in its docstring;
        ``tests/test_animate.py`` checks it, and the surface overlap along the triangles, with
        independent oracles), so it is not measured again per frame."""
        pen_u, pen_l = self._margin_overlaps(verts)
        return torch.maximum(pen_u.max(1).values, pen_l.max(1).values).clamp_min(0)

    def _correct(self, q: torch.Tensor, geo, seal: torch.Tensor | None = None):
        """Contact correction of flagged frames.  q: (F, S, 2) lip margins in (θ, z); seal: (F,)
        bool or None → (e_h (F, S, 3), height (F, S) of the rebuilt planes, corrected (F, S),
        penetration before (F,), after (F,)); the corrected sections use the margin-solved curve
        samples ``ab_meet``.

        A **seal** (a requested closure: a bilabial, a sealed rest) is the same mechanism asked
        for where the lips do not touch yet: in a sealed frame every section whose lips are apart
        by more than ``contact_tol_mm`` is fixed too (but for the outer 6 % of the width on each
        side, :meth:`_sealable`), so both lips are rebuilt to meet at the pseudo inner contour
        halfway between them, level across the middle third (:meth:`_level`).

        Each pass sets, in every section where the upper lip's margin is below the lower lip's,
        the pseudo inner contour z_m(θ) and rebuilds those sections toward it.  Both lips then lie
        on the same z_m, up to the difference between interpolating it on the upper and on the
        lower lip's sections; further passes (``contact_passes`` in all) move corrected sections
        that still overlap or gap by more than ``contact_tol_mm`` to the middle again, so the
        remainder shrinks geometrically and the lips meet.
        """
        su, sl = self.strip_upper, self.strip_lower
        dt = q.dtype
        mask = torch.zeros(q.shape[0], geo.p_o.shape[1], dtype=torch.bool, device=q.device)
        pen_u, pen_l, z_u, z_l = self._overlap(q)
        before = torch.maximum(pen_u.max(1).values, pen_l.max(1).values)
        ext = self.meet_extreme.to(dt)  # (S, 2), b* = 1: the margin is exactly at the target's z
        e_h, height = geo.e_h, geo.height
        tol = self.contact_tol_mm
        shut = None if seal is None else seal[:, None]
        if shut is not None:  # the level seal's heights, fixed from the uncorrected meeting line
            lvl_u, lvl_l, w_u, w_l = self._level(q, z_u, z_l, shut)
            in_u, in_l = self._sealable(q)
        for _ in range(self.contact_passes):
            # overlapping sections, and corrected ones that the last pass left not quite touching
            fix_u = (pen_u > tol) | (mask[:, su] & (pen_u.abs() > tol))
            fix_l = (pen_l > tol) | (mask[:, sl] & (pen_l.abs() > tol))
            if shut is not None:  # requested closures: gaps too, and a level seal in the middle
                z_u, z_l = torch.where(w_u, lvl_u, z_u), torch.where(w_l, lvl_l, z_l)
                off_u = w_u & ((q[:, su, 1] - z_u).abs() > tol)
                off_l = w_l & ((q[:, sl, 1] - z_l).abs() > tol)
                fix_u = fix_u | (shut & in_u & (pen_u < -tol)) | off_u
                fix_l = fix_l | (shut & in_l & (pen_l < -tol)) | off_l
            if not bool(fix_u.any() or fix_l.any()):
                break
            z_mid = q[..., 1].clone()
            z_mid[:, su] = torch.where(fix_u, z_u, z_mid[:, su])
            z_mid[:, sl] = torch.where(fix_l, z_l, z_mid[:, sl])
            fix = torch.zeros_like(mask)
            fix[:, su] |= fix_u
            fix[:, sl] |= fix_l
            # turn only the (frame, section) pairs being fixed: each pair is a one-section "frame"
            f, sec = fix.nonzero(as_tuple=True)
            pair = section_pairs(geo, f, sec)
            target = torch.stack([q[f, sec, 0], z_mid[f, sec]], -1).unsqueeze(1)  # (N, 1, 2)
            turned = turn_toward(pair, target, ext[sec].unsqueeze(1), self.config.turn_iters)
            e_h = e_h.index_put((f, sec), turned.e_h[:, 0])
            height = height.index_put((f, sec), turned.height[:, 0])
            mask = mask | fix
            # only the margins are needed between passes: P_o + a*·d·e_d + h·e_h
            margin = pair.p_o + (ext[sec, 0, None] * pair.depth).unsqueeze(-1) * pair.e_d \
                + (ext[sec, 1, None] * turned.height).unsqueeze(-1) * turned.e_h  # (N, 1, 3)
            q = q.index_put((f, sec), q_coords(pair.frame.to_cyl(margin), pair.r_ref)[:, 0])
            pen_u, pen_l, z_u, z_l = self._overlap(q)
        after = torch.maximum(pen_u.max(1).values, pen_l.max(1).values)
        return e_h, height, mask, before.clamp_min(0), after.clamp_min(0)


    def _margins(self, verts: torch.Tensor, geo) -> torch.Tensor:
        """(B, V, 3) → (B, S, 2) lip margins (extreme points) in (θ, z) mm."""
        M, mv = self.config.samples, self.config.visible_samples
        ext = verts.reshape(verts.shape[0], -1, M, 3)[:, :, mv - 1]
        return q_coords(geo.frame.to_cyl(ext), geo.r_ref)

    def _boxes(self, q: torch.Tensor) -> torch.Tensor:
        """Group bounding boxes → (B, G, G) upper group g overlaps lower group g' vertically.

        Heights are taken relative to the chord between the mouth corners (a vertical shear, which
        keeps "the upper margin below the lower one at the same θ" and piecewise-linear
        interpolation intact), so a smiling or tilted mouth does not flag its corner groups.
        """
        cb = self.config.layout.corner_b
        a, b = q[:, :1], q[:, cb:cb + 1]  # (B, 1, 2)
        slope = (b[..., 1] - a[..., 1]) / (b[..., 0] - a[..., 0]).clamp_min(1e-9)
        z = q[..., 1] - a[..., 1] - slope * (q[..., 0] - a[..., 0])
        # the corners, on the chord, at exactly 0: both lips' boxes hold them, and a rounding
        # residue of ±1 ulp at corner b flagged a pair of boxes that only share a corner (on one
        # backend, not the other: a group padded to both corners, in layouts of few sections)
        z = torch.cat([z[:, :cb], torch.zeros_like(z[:, :1]), z[:, cb + 1:]], 1)
        q = torch.stack([q[..., 0], z], -1)
        qu, ql = q[:, self.strip_upper], q[:, self.strip_lower]  # (B, Nu+2, 2)

        def boxes(qs, groups):
            lo = torch.stack([qs[:, groups[g]].min(1).values for g in range(N_GROUPS)], 1)  # (B, G, 2)
            hi = torch.stack([qs[:, groups[g]].max(1).values for g in range(N_GROUPS)], 1)
            return lo, hi

        ulo, uhi = boxes(qu, self.group_upper_index)
        llo, lhi = boxes(ql, self.group_lower_index)
        theta_meet = (ulo[:, :, None, 0] <= lhi[:, None, :, 0]) & (llo[:, None, :, 0] <= uhi[:, :, None, 0])
        return theta_meet & (ulo[:, :, None, 1] < lhi[:, None, :, 1])

    @property
    def group_upper_index(self) -> list[torch.Tensor]:
        return [torch.nonzero(self.group_upper[:, g]).squeeze(1) for g in range(N_GROUPS)]

    @property
    def group_lower_index(self) -> list[torch.Tensor]:
        return [torch.nonzero(self.group_lower[:, g]).squeeze(1) for g in range(N_GROUPS)]

    def _overlap(self, q: torch.Tensor):
        """Per-section test.  q: (B, S, 2) margins → penetration of each upper / lower strip
        section (B, Nu+2), (B, Nl+2) mm (> 0: the upper lip is below the lower one there) and the
        middle heights z_m at those sections."""
        qu, ql = q[:, self.strip_upper], q[:, self.strip_lower]
        tu = torch.cummax(qu[..., 0], 1).values
        tl = torch.cummax(ql[..., 0], 1).values
        zl_at_u = interp_monotone(tu, tl, ql[..., 1:]).squeeze(-1)
        zu_at_l = interp_monotone(tl, tu, qu[..., 1:]).squeeze(-1)
        pen_u = zl_at_u - qu[..., 1]
        pen_l = ql[..., 1] - zu_at_l
        return pen_u, pen_l, 0.5 * (qu[..., 1] + zl_at_u), 0.5 * (ql[..., 1] + zu_at_l)


def section_groups(x: torch.Tensor) -> torch.Tensor:
    """(N,) section x along a strip → (N, G) bool membership, each group padded by one section."""
    g = (x * N_GROUPS).floor().clamp(0, N_GROUPS - 1).long()
    mem = torch.nn.functional.one_hot(g, N_GROUPS).bool()
    pad = mem.clone()
    pad[1:] |= mem[:-1]
    pad[:-1] |= mem[1:]
    return pad


def section_pairs(geo, f: torch.Tensor, sec: torch.Tensor):
    """The sections (f, sec) of a geometry as N one-section frames (B = N, S = 1)."""
    from dataclasses import replace

    fr = geo.frame
    pick = (lambda t: t) if fr.origin.shape[0] == 1 else (lambda t: t[f])  # noqa: E731
    return replace(geo, p_o=geo.p_o[f, sec, None], e_d=geo.e_d[f, sec, None], e_h=geo.e_h[f, sec, None],
                   depth=geo.depth[f, sec, None], height=geo.height[f, sec, None], r_ref=geo.r_ref[f],
                   frame=CylinderFrame(pick(fr.origin), pick(fr.up), pick(fr.front)))


def select_frames(geo, frames: torch.Tensor):
    from dataclasses import replace

    f = geo.frame
    pick = (lambda t: t) if f.origin.shape[0] == 1 else (lambda t: t[frames])  # noqa: E731
    return replace(geo, p_o=geo.p_o[frames], e_d=geo.e_d[frames], e_h=geo.e_h[frames], depth=geo.depth[frames],
                   height=geo.height[frames], r_ref=geo.r_ref[frames],
                   frame=CylinderFrame(pick(f.origin), pick(f.up), pick(f.front)))



__all__ = ["N_GROUPS", "LipContact", "section_groups", "section_pairs", "select_frames"]
