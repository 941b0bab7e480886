"""Batched animation (seed 2.2 (2) and 3): lips regenerated per frame, with lip contact.

A speaker is fitted once; per frame the PCA coefficients give the four lip contours, and the
lips are rebuilt from them with the speaker's section-local control parameters.  Per frame:

1. contours from the motion PCA (only the contour vertices are computed);
2. arc-length resampling, sections, thickness-correction planes (as :func:`liptorch.geometry.model.generate`
   with stage ``adapted``); the curve samples are fixed per section (the parameters are), so a
   frame costs a few broadcast multiply-adds per vertex;
3. contact detection: each lip is split across the mouth into four groups; per frame and group
   pair a bounding box (θ range × z range of the lip margins, padded by one neighbouring section)
   tests for vertical overlap of the upper lip below the lower lip, batched over all frames.  Only
   frames with a flagged group pair get the per-section test;
4. contact correction: where the upper lip's margin lies below the lower lip's at the same θ, a
   pseudo inner contour is set at the middle height of the overlap,
   z_m(θ) = (Z_upper(θ) + Z_lower(θ)) / 2, and both lips get the thickness correction toward it
   (planes turned to it; the margin raised so the curve's margin point has exactly its height), so they
   meet there.  Lips that were apart are untouched.

The lip margin of a section is its margin point (vertex ``visible_samples − 1``, at τ); Z_upper,
Z_lower are the piecewise-linear interpolants of the margins' z over their θ.  The
bounding-box test never misses an overlap that the per-section test finds: an upper margin at
θ_s below Z_lower(θ_s) lies in a group whose box reaches down to it, and Z_lower(θ_s) is at most
the higher of the two lower margins bracketing θ_s, which the padded lower group's box contains.

Backends: this module is the reference implementation (batched tensor ops, differentiable, CPU or
CUDA).  On the CPU, a forward that needs no gradient runs in the fused C kernel of
:mod:`liptorch.animation.native` instead (``backend="auto"``), which follows these formulas one for one.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import torch
from torch import nn

from . import native
from .separation import separate
from ..geometry import curves
from ..geometry.contours import Contours, interp_monotone
from ..geometry.cylinder import CylinderFrame
from ..errors import ConfigError, FrameInputError
from ..geometry.model import LipConfig, plane_extreme, section_planes
from ..geometry.sections import q_coords
from ..geometry.surface import build_faces, vertex_labels, vertices
from ..geometry.thickness import extreme_point, turn_toward

log = logging.getLogger(__name__)
N_GROUPS = 4


@dataclass
class AnimationResult:
    """verts: (T, V, 3) mm; flagged: (T, G, G) bool group pairs (upper g, lower g') whose boxes
    overlap; corrected: (T, S) bool sections rebuilt; penetration_before/after: (T,) mm, the most
    the upper lip's margin lies below the lower lip's at any θ (0 where the lips do not overlap)."""

    verts: torch.Tensor
    flagged: torch.Tensor
    corrected: torch.Tensor
    penetration_before: torch.Tensor
    penetration_after: torch.Tensor


class LipAnimator(nn.Module):
    """Per-frame lips of one speaker driven by motion-PCA coefficients.

    Buffers only (batched inference is parameter-free): the contour rows of the motion model,
    the speaker's curve samples, the cylinder frame, triangles and labels.
    ``forward(coeffs: (T, P))`` → :class:`AnimationResult`; T is processed in chunks of ``chunk``.

    params: (S, 15) (or the seed's (S, 6)) the speaker's section-local control parameters; config: its
    :class:`~liptorch.geometry.model.LipConfig`; frame: its scanner cylinder frame; motion: a
    :class:`~liptorch.motion.pca.MotionModel` (only its contour rows are kept); contact: detect and
    correct lip contact; contact_passes, contact_tol_mm: see :meth:`_correct`; backend: where
    the no-grad forward runs — ``"auto"`` (the native C kernel of :mod:`liptorch.animation.native` for
    float32/float64 CPU input that needs no gradient, else PyTorch), ``"native"`` (that kernel or
    an error) or ``"torch"`` (always the PyTorch reference).
    """

    BACKENDS = ("auto", "native", "torch")

    def __init__(self, params: torch.Tensor, config: LipConfig, frame: CylinderFrame, motion,
                 chunk: int = 2048, contact: bool = True, contact_passes: int = 4,
                 contact_tol_mm: float = 0.005, backend: str = "auto"):
        super().__init__()
        from ..settings import check_bool, check_float, check_int

        if not isinstance(config, LipConfig):
            raise ConfigError(f"config: expected a LipConfig, got {type(config).__name__}")
        chunk = check_int("chunk", chunk, 1, 1 << 20)
        contact = check_bool("contact", contact)
        contact_passes = check_int("contact_passes", contact_passes, 1, 100)
        contact_tol_mm = check_float("contact_tol_mm", contact_tol_mm, 0.0, 5.0, lo_open=True)
        if backend not in self.BACKENDS:
            raise ConfigError(f"backend: expected one of {', '.join(self.BACKENDS)}, got {backend!r}")
        self.config, self.chunk, self.contact, self.backend = config, chunk, contact, backend
        self._native_rig = None
        self.contact_passes, self.contact_tol_mm = contact_passes, contact_tol_mm
        S, M, mv = config.layout.n_sections, config.samples, config.visible_samples
        if params.dim() != 2 or params.shape[0] != S or params.shape[1] not in (curves.N_PARAMS, curves.LEGACY_N_PARAMS):
            raise ConfigError(f"params: expected ({S}, {curves.N_PARAMS}), got {tuple(params.shape)}")
        p = curves.upgrade(params.detach().double())  # the seed's (S, 6): the same curves
        meet = curves.solve_middle_height(p)
        for name, q in (("ab_fit", p), ("ab_meet", meet)):
            t = curves.sample_t(curves.extreme_t(q), M, mv)
            self.register_buffer(name, curves.curve_points(q, t))  # (S, M, 2)
        self.register_buffer("params", p)
        self.register_buffer("meet_extreme", extreme_point(meet))  # (S, 2), b* = 1
        self.register_buffer("plane_ext", plane_extreme(config).double())  # (S, 2), defines the planes
        self.register_buffer("origin", frame.origin.double())
        self.register_buffer("up", frame.up.double())
        self.register_buffer("front", frame.front.double())
        keys = ("outer_upper", "outer_lower", "inner_upper", "inner_lower")
        self.sizes = [int(motion.paths[k].numel()) for k in keys]
        idx = torch.cat([motion.paths[k].long() for k in keys])
        self.register_buffer("contour_mean", motion.mean[idx].double().reshape(-1))
        self.register_buffer("contour_components", motion.components[:, idx].double().reshape(motion.n_components, -1))
        self.register_buffer("faces", build_faces(config.layout, M))
        fe = self.faces.long()  # the mesh's unique edges: the separation samples them
        fe = torch.cat([fe[:, [0, 1]], fe[:, [1, 2]], fe[:, [2, 0]]]).sort(1).values
        self.register_buffer("edges", torch.unique(fe, dim=0), persistent=False)
        for k, v in vertex_labels(config.layout, M, mv).items():
            self.register_buffer(k, v)
        up, lo = config.layout.strips()
        self.register_buffer("strip_upper", torch.tensor(up))
        self.register_buffer("strip_lower", torch.tensor(lo))
        self.register_buffer("group_upper", _groups(config.layout.x()[up]))
        self.register_buffer("group_lower", _groups(config.layout.x()[lo]))

    @classmethod
    def from_speaker(cls, speaker, motion, **kw) -> "LipAnimator":
        """The animator of ``speaker`` driven by ``motion``: the two must describe one face
        topology (the speaker's contour polylines have as many points as the motion model's
        contour vertex paths), else a one-line FrameInputError naming both counts."""
        keys = ("outer_upper", "outer_lower", "inner_upper", "inner_lower")
        have = [int(getattr(speaker.contours, k).shape[-2]) for k in keys]
        want = [int(motion.paths[k].numel()) for k in keys]
        if have != want:
            raise FrameInputError(
                f"motion: the motion model's contour paths have {'/'.join(map(str, want))} "
                f"vertices (of a {motion.n_vertices}-vertex face) but the speaker's contours "
                f"{'/'.join(map(str, have))} points ({'/'.join(keys)}): the motion model is of "
                f"another face topology than the speaker")
        return cls(speaker.params, speaker.config, speaker.contours.frame, motion, **kw)

    @property
    def n_components(self) -> int:
        return int(self.contour_components.shape[0])

    # ------------------------------------------------------------------ pipeline
    def contours(self, coeffs: torch.Tensor) -> Contours:
        """coeffs: (B, P) → batched :class:`Contours` (B, N_k, 3)."""
        pts = torch.addmm(self.contour_mean.to(coeffs.dtype), coeffs, self.contour_components.to(coeffs.dtype))
        parts = pts.reshape(coeffs.shape[0], -1, 3).split(self.sizes, 1)
        frame = CylinderFrame(*(t.to(coeffs.dtype) for t in (self.origin, self.up, self.front)))
        return Contours(*parts, frame=frame)

    def _chunk(self, coeffs: torch.Tensor, seal: torch.Tensor | None = None) -> AnimationResult:
        """One chunk on the PyTorch path.  coeffs: (B, P); seal: (B,) bool or None, frames whose
        lips must meet across the mouth (a requested closure, see :meth:`_correct`)."""
        dt = coeffs.dtype
        _, geo, _, _ = section_planes(self.contours(coeffs), self.config, self.params.to(dt), "adapted")
        B = coeffs.shape[0]
        verts = vertices(geo.p_o, geo.e_d, geo.e_h, geo.depth, geo.height, self.ab_fit.to(dt))
        G = N_GROUPS
        none = torch.zeros(B, dtype=torch.bool, device=coeffs.device)
        if not self.contact:
            z = torch.zeros(B, dtype=dt, device=coeffs.device)
            return AnimationResult(verts, none[:, None, None].expand(B, G, G), none[:, None].expand(B, geo.p_o.shape[1]), z, z)
        q = self._margins(verts, geo)
        flagged = self._boxes(q)  # (B, G, G)
        pen_before = torch.zeros(B, dtype=dt, device=coeffs.device)
        pen_after = torch.zeros(B, dtype=dt, device=coeffs.device)
        corrected = torch.zeros(B, geo.p_o.shape[1], dtype=torch.bool, device=coeffs.device)
        want = flagged.flatten(1).any(1)
        if seal is not None:
            want = want | seal
        frames = want.nonzero().squeeze(1)
        if len(frames):
            sub = _select(geo, frames)
            e_h, height, mask, pen_b, pen_a = self._correct(
                q[frames], sub, None if seal is None else seal[frames])
            pen_before[frames], pen_after[frames] = pen_b, pen_a
            corrected = corrected.index_copy(0, frames, mask)
            f, sec = mask.nonzero(as_tuple=True)  # rebuild only the corrected sections
            if len(f):
                a_axis = (sub.e_d[f, sec] * sub.depth[f, sec, None]).unsqueeze(1)  # (N, 1, 3)
                b_axis = (e_h[f, sec] * height[f, sec, None]).unsqueeze(1)
                ab = self.ab_meet.to(dt)[sec]  # (N, M, 2)
                pts = sub.p_o[f, sec].unsqueeze(1) + ab[..., :1] * a_axis + ab[..., 1:] * b_axis
                M = self.config.samples
                verts = verts.reshape(B, -1, M, 3).index_put((frames[f], sec), pts).reshape(B, -1, 3)
        return self._separate(AnimationResult(verts, flagged, corrected, pen_before, pen_after))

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
            pair = _pairs(geo, f, sec)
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

    #: a requested closure closes the gaps of the sections between this share of the mouth's
    #: width from each corner and the other corner's (the corners keep their own shape)
    SEAL_CORNER_MARGIN = 0.06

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

        Over the middle third of the mouth (θ between 1/3 and 2/3 of the way from corner to
        corner) the lips of a requested closure meet at one height, the mean meeting height
        there; from 1/6 to 1/3 (and 2/3 to 5/6) a raised-cosine blend joins it to the meeting
        heights toward the corners.  A sealed mouth then reads as sealed by any measure of the
        middle (the upper lip's lowest point minus the lower lip's highest ≈ 0), not only
        section by section (the free contact line sags by up to 0.5 mm across the middle on
        ICT speakers, the tubercle of the upper lip).
        """
        su, sl = self.strip_upper, self.strip_lower
        a, b = q[:, :1, 0], q[:, self.config.layout.corner_b:self.config.layout.corner_b + 1, 0]
        span = (b - a).abs().clamp_min(1e-9)

        def weight(th):
            s = ((th - a) / span * torch.sign(b - a)).clamp(0, 1)
            d = torch.minimum(s, 1 - s)  # distance from the nearer corner, 0..0.5
            t = ((d - 1 / 6) * 6).clamp(0, 1)  # 0 at 1/6 (and 5/6), 1 at 1/3 (and 2/3)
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

    # ------------------------------------------------------------------ public
    def native_reason(self, coeffs: torch.Tensor) -> str | None:
        """Why ``coeffs`` cannot go to the native kernel (None: it can)."""
        if coeffs.device.type != "cpu":
            return f"input on {coeffs.device}, the kernel runs on the CPU"
        if coeffs.dtype not in (torch.float32, torch.float64):
            return f"dtype {coeffs.dtype}, the kernel takes float32 or float64"
        if torch.is_grad_enabled() and coeffs.requires_grad:
            return "coeffs require grad (autograd runs on the PyTorch path)"
        if native.load() is None:
            return native.unavailable_reason()
        return None

    def resolved_backend(self, coeffs: torch.Tensor) -> str:
        """``"native"`` or ``"torch"``: where :meth:`stream` runs ``coeffs`` (an error if
        ``backend="native"`` and the kernel does not apply)."""
        if self.backend == "torch":
            return "torch"
        why = self.native_reason(coeffs)
        if why is not None and self.backend == "native":
            raise ConfigError(f"backend: expected the native kernel to apply, got: {why}")
        return "torch" if why else "native"

    def _native_key(self) -> tuple:
        """Everything the native rig is built from: every config field, the contact settings, and
        each buffer's identity, in-place version, dtype, device and shape (so a changed
        ``config.smooth_passes``, a ``load_state_dict`` or ``.to()`` rebuilds it)."""
        from dataclasses import fields

        cfg = tuple((f.name, getattr(self.config, f.name)) for f in fields(self.config))
        bufs = tuple((n, b.data_ptr(), b._version, b.dtype, b.device, tuple(b.shape)) for n, b in self.named_buffers())
        return (id(self.config), cfg, self.contact_passes, self.contact_tol_mm, tuple(self.sizes), bufs)

    def _chunk_native(self, coeffs: torch.Tensor) -> AnimationResult:
        key = self._native_key()
        if self._native_rig is None or self._native_rig[0] != key:
            self._native_rig = (key, native.NativeRig(self))
        if not self.contact:
            return AnimationResult(*self._native_rig[1].run(native.load(), coeffs, False,
                                                            torch.get_num_threads()))
        # the kernel computes in float64 whatever the input; the separation runs on its float64
        # output too, so a float32 result is the float64 one rounded (as on the PyTorch path)
        out = self._separate(AnimationResult(*self._native_rig[1].run(
            native.load(), coeffs.double(), True, torch.get_num_threads())))
        dt = coeffs.dtype
        return AnimationResult(out.verts.to(dt), out.flagged, out.corrected,
                               out.penetration_before.to(dt), out.penetration_after.to(dt))

    def stream(self, coeffs: torch.Tensor, seal: torch.Tensor | None = None):
        """Yield :class:`AnimationResult` chunk by chunk (memory flat in T).

        seal: (T,) bool or None — frames whose lips must meet (requested closures; they need
        ``contact=True``).  The sealed frames run on the PyTorch path (the native kernel has no
        requested closures), the others where ``backend`` says (:meth:`_chunk_mixed`);
        ``backend="native"`` refuses seals."""
        if coeffs.dim() != 2 or coeffs.shape[1] != self.n_components:
            raise ConfigError(f"coeffs: expected (T, {self.n_components}), got {tuple(coeffs.shape)}")
        if not coeffs.is_floating_point():
            raise ConfigError(f"coeffs: expected a float tensor, got {coeffs.dtype}")
        if not bool(torch.isfinite(coeffs).all()):
            bad = int((~torch.isfinite(coeffs)).any(1).nonzero()[0])
            raise ConfigError(f"coeffs: expected finite values, got NaN/inf in frame {bad}")
        if coeffs.device != self.contour_mean.device:  # the device follows the input
            log.info("moving the animator to %s", coeffs.device)
            self.to(coeffs.device)
        seal = self._check_seal(seal, coeffs)
        if seal is None:
            step = self._chunk_native if self.resolved_backend(coeffs) == "native" else self._chunk
            for start in range(0, coeffs.shape[0], self.chunk):
                yield step(coeffs[start:start + self.chunk])
            return
        mixed = self.resolved_backend(coeffs) == "native"
        for start in range(0, coeffs.shape[0], self.chunk):
            c, sl = coeffs[start:start + self.chunk], seal[start:start + self.chunk]
            yield self._chunk_mixed(c, sl) if mixed else self._chunk(c, sl)

    def _chunk_mixed(self, coeffs: torch.Tensor, seal: torch.Tensor) -> AnimationResult:
        """A chunk with requested closures on the CPU: the sealed frames on the PyTorch path,
        the others in the native kernel (the two agree to float64 rounding), in frame order."""
        shut = seal.nonzero().squeeze(1)
        free = (~seal).nonzero().squeeze(1)
        if len(free) == 0:
            return self._chunk(coeffs, seal)
        a = self._chunk_native(coeffs[free])
        if len(shut) == 0:
            return a
        b = self._chunk(coeffs[shut], seal[shut])
        out = []
        for name in ("verts", "flagged", "corrected", "penetration_before", "penetration_after"):
            x, y = getattr(a, name), getattr(b, name).to(getattr(a, name).dtype)
            z = x.new_empty((coeffs.shape[0], *x.shape[1:]))
            z[free], z[shut] = x, y
            out.append(z)
        return AnimationResult(*out)

    def sealed_backend(self, coeffs: torch.Tensor) -> str:
        """Where a sequence with requested closures runs: ``"native+torch"`` (sealed frames on
        the PyTorch path, the others in the native kernel) or ``"torch"``."""
        return "native+torch" if self.resolved_backend(coeffs) == "native" else "torch"

    def _check_seal(self, seal, coeffs: torch.Tensor) -> torch.Tensor | None:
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

    def forward(self, coeffs: torch.Tensor, seal: torch.Tensor | None = None) -> AnimationResult:
        """coeffs: (T, P) float (dtype/device of the result); seal: (T,) bool or None (see
        :meth:`stream`) → :class:`AnimationResult`."""
        parts = list(self.stream(coeffs, seal))
        if not parts:
            raise ConfigError("coeffs: expected at least one frame, got T = 0")
        return AnimationResult(*(torch.cat([getattr(p, f) for p in parts]) for f in
                                 ("verts", "flagged", "corrected", "penetration_before", "penetration_after")))


def _groups(x: torch.Tensor) -> torch.Tensor:
    """(N,) section x along a strip → (N, G) bool membership, each group padded by one section."""
    g = (x * N_GROUPS).floor().clamp(0, N_GROUPS - 1).long()
    mem = torch.nn.functional.one_hot(g, N_GROUPS).bool()
    pad = mem.clone()
    pad[1:] |= mem[:-1]
    pad[:-1] |= mem[1:]
    return pad


def _pairs(geo, f: torch.Tensor, sec: torch.Tensor):
    """The sections (f, sec) of a geometry as N one-section frames (B = N, S = 1)."""
    from dataclasses import replace

    fr = geo.frame
    pick = (lambda t: t) if fr.origin.shape[0] == 1 else (lambda t: t[f])  # noqa: E731
    return replace(geo, p_o=geo.p_o[f, sec, None], e_d=geo.e_d[f, sec, None], e_h=geo.e_h[f, sec, None],
                   depth=geo.depth[f, sec, None], height=geo.height[f, sec, None], r_ref=geo.r_ref[f],
                   frame=CylinderFrame(pick(fr.origin), pick(fr.up), pick(fr.front)))


def _select(geo, frames: torch.Tensor):
    from dataclasses import replace

    f = geo.frame
    pick = (lambda t: t) if f.origin.shape[0] == 1 else (lambda t: t[frames])  # noqa: E731
    return replace(geo, p_o=geo.p_o[frames], e_d=geo.e_d[frames], e_h=geo.e_h[frames], depth=geo.depth[frames],
                   height=geo.height[frames], r_ref=geo.r_ref[frames],
                   frame=CylinderFrame(pick(f.origin), pick(f.up), pick(f.front)))


def run_animation(animator: LipAnimator, coeffs: torch.Tensor, progress=None, seal=None,
                  per_frame: bool = False) -> tuple:
    """Animate a whole sequence chunk by chunk.

    coeffs: (T, P) float → (lips (T, V, 3) float32 numpy, corrected (T,) bool numpy, report dict
    with the ``contact.json`` keys: frames, contact_frames, flagged (box-flagged frames per upper
    and lower group), max_penetration_before_mm, max_penetration_after_mm, frames_per_s — the
    module's own throughput, without file I/O —, backend, native or torch, and sealed_frames, the
    frames of ``seal`` (T,) bool whose closure was requested; see :meth:`LipAnimator.stream`).
    With ``per_frame`` the report also has ``penetration_after_mm``: (T,) float64 numpy, each
    frame's penetration after correction (not JSON: for callers that split a run).
    """
    import numpy as np

    T = int(coeffs.shape[0])
    lips = np.empty((T, animator.region.numel(), 3), np.float32)
    corrected = np.zeros(T, bool)
    pen_frames = np.zeros(T, np.float64)
    flag_u = torch.zeros(N_GROUPS, dtype=torch.long)
    flag_l = torch.zeros(N_GROUPS, dtype=torch.long)
    contact = flagged_frames = 0
    pen_b = pen_a = 0.0
    busy = 0.0
    start = 0
    with torch.no_grad():
        seal = animator._check_seal(seal, coeffs)
        backend = animator.sealed_backend(coeffs) if seal is not None else animator.resolved_backend(coeffs)
        chunks = animator.stream(coeffs, seal)
        while True:
            t0 = time.perf_counter()
            res = next(chunks, None)
            busy += time.perf_counter() - t0
            if res is None:
                break
            n = res.verts.shape[0]
            lips[start:start + n] = res.verts.to(torch.float32).cpu().numpy()
            corrected[start:start + n] = res.corrected.any(1).cpu().numpy()
            pen_frames[start:start + n] = res.penetration_after.to(torch.float64).cpu().numpy()
            fl = res.flagged.cpu()
            flag_u += fl.any(2).sum(0)
            flag_l += fl.any(1).sum(0)
            flagged_frames += int(fl.flatten(1).any(1).sum())
            contact += int((res.penetration_before > 0).sum())
            pen_b = max(pen_b, float(res.penetration_before.max()))
            pen_a = max(pen_a, float(res.penetration_after.max()))
            start += n
            if progress is not None:
                progress(n)
    report = {
        "frames": T,
        "contact_frames": contact,
        "flagged": {"upper_groups": flag_u.tolist(), "lower_groups": flag_l.tolist(), "frames": flagged_frames},
        "max_penetration_before_mm": pen_b,
        "max_penetration_after_mm": pen_a,
        "frames_per_s": T / busy if busy > 0 else None,
        "corrected_frames": int(corrected.sum()),
        "groups": N_GROUPS,
        "backend": backend,
        "sealed_frames": 0 if seal is None else int(seal.sum()),
    }
    if per_frame:
        report["penetration_after_mm"] = pen_frames
    return lips, corrected, report
