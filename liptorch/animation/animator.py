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

The class is split by job: contact (:mod:`.contact`), requested closures (:mod:`.seals`) and
backend dispatch (:mod:`.backends`) are its mixins; this module holds its buffers, the per-chunk
pipeline and :func:`run_animation`.

Backends: the PyTorch path is the reference implementation (batched tensor ops, differentiable, CPU or
CUDA).  On the CPU, a forward that needs no gradient runs in the fused C kernel of
:mod:`liptorch.animation.native` instead (``backend="auto"``), which follows these formulas one for one.
"""
from __future__ import annotations

import logging
import time

import torch
from torch import nn

from ..errors import ConfigError, FrameInputError
from ..geometry import curves
from ..geometry.contours import Contours
from ..geometry.cylinder import CylinderFrame
from ..geometry.model import LipConfig, plane_extreme, section_planes
from ..geometry.surface import build_faces, vertex_labels, vertices
from ..geometry.thickness import extreme_point
from .backends import LipBackends
from .contact import N_GROUPS, LipContact, section_groups, select_frames
from .result import AnimationResult
from .seals import LipSeals

log = logging.getLogger(__name__)


class LipAnimator(LipContact, LipSeals, LipBackends, nn.Module):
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
        self.register_buffer("group_upper", section_groups(config.layout.x()[up]))
        self.register_buffer("group_lower", section_groups(config.layout.x()[lo]))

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
            sub = select_frames(geo, frames)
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
            if seal is not None:
                verts = self._press(verts, q, seal)
        return self._separate(AnimationResult(verts, flagged, corrected, pen_before, pen_after))


    def forward(self, coeffs: torch.Tensor, seal: torch.Tensor | None = None) -> AnimationResult:
        """coeffs: (T, P) float (dtype/device of the result); seal: (T,) bool or None (see
        :meth:`stream`) → :class:`AnimationResult`."""
        parts = list(self.stream(coeffs, seal))
        if not parts:
            raise ConfigError("coeffs: expected at least one frame, got T = 0")
        return AnimationResult.concat(parts)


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
        seal = animator.check_seal(seal, coeffs)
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



__all__ = ["N_GROUPS", "AnimationResult", "LipAnimator", "run_animation"]
