"""Frames files from transcripts: the Python API under ``liptorch speak`` (and the stimuli's
transcript rows).

:func:`speak` takes a speaker, its motion model and one or more
:class:`~liptorch.speech.transcripts.Transcript` (read with
:func:`~liptorch.speech.transcripts.read_transcript`: a Praat TextGrid or an MBROLA ``.pho``)
and returns one :class:`Utterance` per transcript:

1. the coefficient tracks of all utterances in one blend
   (:func:`liptorch.speech.track.utterance_tracks`: viseme targets projected on the motion
   model, Cohen & Massaro coarticulation, closure requests);
2. the lips of every frame of every utterance in one animation run (the frames of all
   utterances back to back, so batching is over the whole set), with the requested closures
   sealed by the contact mechanism (every bilabial at its middle, through the whole phone when
   it lasts ≥ 3 frames; silences of 250 ms or more with ``rest="sealed"``), and every
   labiodental's frames tucked under the upper incisors' edge for a speaker with teeth
   (:mod:`liptorch.animation.labiodental`: the coefficients are corrected, so the frames file's
   face follows);
3. a ``liptorch-frames/1`` :class:`~.framesfile.FramesFile` per utterance that lasts the
   transcript's ``xmax`` (frame k at k / fps), and its report (the ``speak.json`` document).

Shapes: T frames, P motion components, V lip vertices.
"""
from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch

from ..errors import ConfigError
from ..io.rates import parse_fps
from .framesfile import FramesFile, pack_frames

log = logging.getLogger(__name__)

REST_MODES = ("sealed", "open")


@dataclass
class SpeakSettings:
    """How transcripts become lips.

    ``fps``: frame rate (number, ``"num/den"`` or Fraction; default 60); ``rest``: long silences
    ``"sealed"`` (lips closed at rest) or ``"open"`` (the rest target, unsealed); ``visemes``:
    a viseme table (JSON path, a mapping of overrides, a
    :class:`~liptorch.speech.visemes.VisemeTable`) or None for the default; ``synth_seed``: the
    built-in synthetic speaker's seed, needed when the motion model has no ICT expression modes
    (the targets then come from that speaker's articulation parameters); ``phoneset``: None
    detects it per transcript; ``coarticulation``: a
    :class:`~liptorch.speech.coarticulation.CoarticulationSettings` or None (the defaults);
    ``labiodental``: True (tuck labiodentals under the incisor edge with the default
    :class:`~liptorch.animation.labiodental.LabiodentalSettings`), such settings, or False (the
    viseme target alone); ``seal_ramp_ms``: how long the lips take to close into a requested
    closure and to open out of it (ms, 0 to 200; default 50): over the ⌈ramp · fps⌉ frames before
    and after every sealed run the lips are ``σ·sealed + (1 − σ)·unsealed`` with σ a raised
    cosine from 1 beside the run to 0, so a closure is a gesture rather than a one-frame snap
    (without it the aperture jumps 8–12 mm in one frame at 60 fps beside a closure).
    """

    fps: Any = 60
    rest: str = "sealed"
    visemes: Any = None
    synth_seed: int | None = None
    phoneset: str | None = None
    coarticulation: Any = None
    labiodental: Any = True
    seal_ramp_ms: float = 50.0

    def __post_init__(self):
        from ..settings import check_float, check_int

        self.seal_ramp_ms = check_float("seal_ramp_ms", self.seal_ramp_ms, 0.0, 200.0)

        self.fps = parse_fps(self.fps, "fps")
        if self.rest not in REST_MODES:
            raise ConfigError(f"rest: expected one of {', '.join(REST_MODES)}, got {self.rest!r}")
        if isinstance(self.visemes, (str, os.PathLike)) and not Path(self.visemes).is_file():
            raise ConfigError(f"visemes: expected an existing JSON file, got {str(self.visemes)!r}")
        if self.synth_seed is not None:
            self.synth_seed = check_int("synth_seed", self.synth_seed, 0, 2**63 - 1)
        from ..animation.labiodental import LabiodentalSettings

        if not isinstance(self.labiodental, (bool, LabiodentalSettings)):
            raise ConfigError(f"labiodental: expected True, False or LabiodentalSettings, got "
                              f"{type(self.labiodental).__name__}")


@dataclass(frozen=True)
class Utterance:
    """One spoken transcript: ``frames`` (the ``liptorch-frames/1`` file), ``report`` (the
    ``speak.json`` document), ``track`` (:class:`liptorch.speech.track.Track`), ``seal (T,)``
    bool (the frames sealed on request), ``lips (T, V, 3)`` float32 mm; ``strength (T,)`` float64
    in [0, 1]: each frame's closure strength (1 on the sealed frames, the seal ramp's raised
    cosine beside them; a continuum step's σ, :func:`speak_continuum`)."""

    frames: FramesFile
    report: dict
    track: Any
    seal: np.ndarray
    lips: np.ndarray
    strength: np.ndarray | None = None


def _viseme_params(motion, settings: SpeakSettings):
    if motion.has_expression_modes:
        return None
    if settings.synth_seed is None:
        raise ConfigError("synth_seed: expected the synthetic speaker's seed, got none (the motion "
                          "model has no ICT expression modes, so the viseme targets come from the "
                          "synthetic speaker's articulation parameters)")
    from ..sources.synth import SpeakerParams

    return SpeakerParams.from_seed(settings.synth_seed)


def speak(speaker, motion, transcripts: Sequence, settings: SpeakSettings | None = None,
          progress: Callable[[int], None] | None = None, animator=None) -> list[Utterance]:
    """Animate ``speaker`` (a :class:`liptorch.fitting.speaker.Speaker`) with ``motion`` (a
    :class:`liptorch.motion.pca.MotionModel`) for each of ``transcripts`` → one
    :class:`Utterance` each, in order.

    ``progress(n)`` is called after each animated chunk of n frames (all utterances together);
    ``animator``: a :class:`liptorch.animation.animator.LipAnimator` of this speaker and motion
    model to reuse (else one is made: it checks that they share one face topology).
    """
    from ..animation.animator import LipAnimator
    from ..speech.track import utterance_tracks

    settings = SpeakSettings() if settings is None else settings
    if not isinstance(settings, SpeakSettings):
        raise ConfigError(f"settings: expected SpeakSettings, got {type(settings).__name__}")
    items = list(transcripts)
    t0 = time.perf_counter()
    if animator is None:
        animator = LipAnimator.from_speaker(speaker, motion)  # one face topology, else one line
    params = _viseme_params(motion, settings)
    batch = utterance_tracks(items, motion, settings.fps, table=settings.visemes, params=params,
                             coarticulation=settings.coarticulation, phoneset=settings.phoneset)
    tuck = _labiodental(animator, motion, settings)
    seals, coeffs = [], []
    for tr in batch.tracks:
        req = tr.requests
        seals.append(np.asarray(req.sealed & ~req.rest if settings.rest == "open" else req.sealed,
                                bool))
        c = tr.coeffs.detach().to(torch.float32).cpu()
        coeffs.append(c if tuck is None else tuck.tuck(c, torch.as_tensor(req.labiodental),
                                                       fps=settings.fps))
    ramp = ramp_frames(settings.seal_ramp_ms, settings.fps)
    strengths = [ramp_strength(sl.astype(np.float64), ramp) for sl in seals]
    mixed, anim = _animate_with_strength(animator, coeffs, strengths, progress)
    per_frame_s = (time.perf_counter() - t0) / max(anim["frames"], 1)
    out = []
    for tr, seal, c, st, (lp, corr, pn, partial) in zip(batch.tracks, seals, coeffs, strengths,
                                                         mixed):
        closures = _closure_rows(tr.requests.closures, settings, lp, animator, st)
        report = {**tr.report, "closures": closures, **_labiodental_report(tuck, tr, lp),
                  "sealed_frames": int(seal.sum()), "ramp_frames": int(partial.sum()),
                  "seal_ramp_ms": settings.seal_ramp_ms,
                  "max_penetration_mm": abs(max(float(pn.max()), 0.0)),  # mm ≥ 0, never −0.0
                  "animation_frames_per_s": anim["frames_per_s"],
                  "frames_per_s": 1.0 / per_frame_s if per_frame_s > 0 else None,
                  "rest": settings.rest, "backend": anim["backend"]}
        ff = pack_frames(speaker, motion, lp, c, settings.fps, tr.time, corr,
                         texture=speaker.texture)
        out.append(Utterance(ff, report, tr, seal, lp, st))
    return out


def _animate_with_strength(animator, coeffs: list, strengths: list, progress=None):
    """Animate several utterances in one run: each one's frames (those of strength > 0 sealed)
    and, after them, its frames of strength strictly between 0 and 1 once more unsealed; then
    each utterance's lips mixed (:func:`mix_ramp`).  coeffs: list of (T_i, P) float32;
    strengths: list of (T_i,) float64 → ([(lips (T_i, V, 3), corrected (T_i,), penetration
    (T_i,), partial (T_i,) bool)], the run's report)."""
    from ..animation.animator import run_animation

    run_c, run_s, parts = [], [], []
    for c, st in zip(coeffs, strengths):
        partial = (st > 0) & (st < 1)
        run_c += [c, c[torch.from_numpy(partial)]]
        run_s += [st > 0, np.zeros(int(partial.sum()), bool)]
        parts.append(partial)
    seal = torch.as_tensor(np.concatenate(run_s))
    lips, corrected, anim = run_animation(animator, torch.cat(run_c), progress=progress,
                                          seal=seal if bool(seal.any()) else None, per_frame=True)
    pen = anim["penetration_after_mm"]
    out, start = [], 0
    for c, st, partial in zip(coeffs, strengths, parts):
        n = len(c)
        out.append((*mix_ramp(lips, corrected, pen, start, n, st, partial, animator), partial))
        start += n + int(partial.sum())
    return out, anim


def ramp_frames(ramp_ms: float, fps) -> int:
    """The frames a closure's ramp lasts on each side: ⌈ramp_ms · fps / 1000⌉ (0 for 0 ms)."""
    return int(np.ceil(float(ramp_ms) * float(fps) / 1000.0 - 1e-9)) if ramp_ms > 0 else 0


def ramp_strength(strength: np.ndarray, n: int) -> np.ndarray:
    """strength: (T,) float64 in [0, 1] → (T,): each frame at least every frame's strength
    within n frames times a raised cosine of the distance d, ½(1 + cos(π d / (n + 1))), so a
    sealed run closes over the n frames before it and opens over the n after it."""
    out = np.asarray(strength, np.float64).copy()
    T = len(out)
    for d in range(1, n + 1):
        w = 0.5 * (1.0 + np.cos(np.pi * d / (n + 1)))
        out[d:] = np.maximum(out[d:], w * strength[:T - d])
        out[:T - d] = np.maximum(out[:T - d], w * strength[d:])
    return out


def mix_ramp(lips, corrected, pen, start: int, n: int, strength: np.ndarray, partial: np.ndarray,
             animator=None):
    """One utterance's lips out of a run that holds its n frames (those with strength > 0
    sealed) from ``start`` and, right after them, its ``partial`` frames unsealed → (lips
    (n, V, 3), corrected (n,), penetration (n,)), with ``σ·sealed + (1 − σ)·unsealed`` at the
    partial frames; their penetration is the animator's own measure of the mixed lips
    (:meth:`~liptorch.animation.animator.LipAnimator.penetration`), or without ``animator`` the
    larger of the two lips' (a bound)."""
    lp = lips[start:start + n].copy()
    corr = corrected[start:start + n].copy()
    pn = pen[start:start + n].copy()
    m = int(partial.sum())
    if m:
        s = strength[partial].astype(np.float32)[:, None, None]
        lp[partial] = s * lp[partial] + (1 - s) * lips[start + n:start + n + m]
        corr[partial] |= corrected[start + n:start + n + m]
        if animator is None:
            pn[partial] = np.maximum(pn[partial], pen[start + n:start + n + m])
        else:
            with torch.no_grad():
                mixed = torch.from_numpy(lp[partial]).to(torch.float64)
                pn[partial] = animator.penetration(mixed).numpy()
    return lp, corr, pn


def _labiodental(animator, motion, settings: SpeakSettings):
    """The labiodental correction, or None (switched off)."""
    if settings.labiodental is False:
        return None
    from ..animation.labiodental import LabiodentalTuck

    extra = None if settings.labiodental is True else settings.labiodental
    return LabiodentalTuck(animator, motion, extra)


def _labiodental_report(tuck, track, lips) -> dict:
    """speak.json's ``incisor_edge`` (height and front, mm in the speaker's frame; None without
    teeth or with the correction off) and ``labiodentals``: each requested labiodental with the
    lower lip's top at its middle frame, ``under_mm`` / ``behind_mm`` the incisor edge
    (positive: below / behind it) and ``edge_distance_mm``."""
    edge = None if tuck is None or tuck.edge is None else {
        "height_mm": tuck.edge.height, "front_mm": tuck.edge.front, "vertex": tuck.edge.vertex}
    out = []
    for r in track.requests.requests:
        if r.kind != "labiodental":
            continue
        mid = (r.first_frame + r.last_frame) // 2
        entry = {"label": r.label, "start_s": r.start_s, "end_s": r.end_s,
                 "frames": [r.first_frame, r.last_frame], "middle_frame": mid}
        if edge is not None:
            under, behind, dist = tuck.edge_offset(lips[mid:mid + 1])[0]
            entry.update(under_mm=float(under), behind_mm=float(behind),
                         edge_distance_mm=float(dist))
        out.append(entry)
    return {"incisor_edge": edge, "labiodentals": out}


def speak_files(speaker, motion, paths: Sequence[str | os.PathLike], tier: str | None = None,
                settings: SpeakSettings | None = None, progress=None) -> list[Utterance]:
    """:func:`speak` on transcript files (TextGrid or ``.pho``, :func:`read_transcript`);
    ``tier`` picks the TextGrid tier of every file (None: phones/phone/segments, else the only
    interval tier)."""
    from ..speech.transcripts import read_transcript

    return speak(speaker, motion, [read_transcript(p, tier) for p in paths], settings, progress)


def _check_steps(steps: Sequence[tuple]) -> list[tuple]:
    """``steps`` of :func:`speak_continuum` as (A, B, w) with w checked; one line naming a bad one."""
    from ..speech.continuum import check_weight
    from ..speech.transcripts import Transcript

    items = []
    for i, step in enumerate(steps):
        if not (isinstance(step, tuple) and len(step) == 3 and isinstance(step[0], Transcript)
                and isinstance(step[1], Transcript)):
            raise ConfigError(f"steps[{i}]: expected a tuple (Transcript, Transcript, weight), "
                              f"got {type(step).__name__}")
        items.append((step[0], step[1], check_weight(step[2], f"steps[{i}] weight")))
    if not items:
        raise ConfigError("steps: expected at least one (A, B, weight), got none")
    return items


def speak_continuum(speaker, motion, steps: Sequence[tuple], settings: SpeakSettings | None = None,
                    progress: Callable[[int], None] | None = None,
                    animator=None) -> list[Utterance]:
    """Visual continuum steps: for each ``(A, B, w)`` of ``steps`` (two
    :class:`~liptorch.speech.transcripts.Transcript` and a weight w in [0, 1]) one
    :class:`Utterance` that lasts A, whose coefficients are ``(1 − w)·A + w·B`` with B put on
    A's time (phone by phone when both have as many non-silence phones, else linearly) and whose
    closures have the strength σ = (1 − w)·[requested in A] + w·[requested in B]: the lips of a
    frame are ``σ·sealed + (1 − σ)·unsealed`` (:mod:`liptorch.speech.continuum`).

    All steps are blended in one :func:`~liptorch.speech.track.utterance_tracks` call (a
    transcript in several steps is blended once) and animated in one run (each step's frames
    with σ > 0 sealed, and its frames with 0 < σ < 1 once more unsealed).  The report is A's
    ``speak.json`` document plus ``continuum`` (partner, weight, alignment, knots) and, per
    closure of A and of B (``partner_closures``, at their warped frames), the strength σ and the
    gap at its middle frame; ``max_penetration_mm`` is, at a mixed frame, the animator's own
    measure of the mixed lips (:func:`mix_ramp`).
    ``progress``, ``animator``: as for :func:`speak`.  The seal ramp (``seal_ramp_ms``) applies
    to σ as in :func:`speak`; A's labiodentals are tucked under the incisor edge with strength
    1 − w (B's are not yet).
    """
    from ..animation.animator import LipAnimator
    from ..speech.continuum import blend_tracks
    from ..speech.track import Track, utterance_tracks

    settings = SpeakSettings() if settings is None else settings
    if not isinstance(settings, SpeakSettings):
        raise ConfigError(f"settings: expected SpeakSettings, got {type(settings).__name__}")
    items = _check_steps(steps)
    t0 = time.perf_counter()
    if animator is None:
        animator = LipAnimator.from_speaker(speaker, motion)
    unique = list({id(t): t for a, b, _ in items for t in (a, b)}.values())
    batch = utterance_tracks(unique, motion, settings.fps, table=settings.visemes,
                             params=_viseme_params(motion, settings),
                             coarticulation=settings.coarticulation, phoneset=settings.phoneset)
    track_of = {id(t): tr for t, tr in zip(unique, batch.tracks)}
    tuck = _labiodental(animator, motion, settings)
    conts, coeffs = [], []
    for a, b, w in items:
        c = blend_tracks(track_of[id(a)], a, track_of[id(b)], b, w, settings.rest)
        c = replace(c, strength=ramp_strength(c.strength, ramp_frames(settings.seal_ramp_ms,
                                                                      settings.fps)))
        cf = c.coeffs.detach().to(torch.float32).cpu()
        labio = track_of[id(a)].requests.labiodental
        if tuck is not None and w < 1 and labio.any():  # A's /f v/ tucked with strength 1 − w
            cf = cf + (1 - w) * (tuck.tuck(cf, torch.as_tensor(labio), fps=settings.fps) - cf)
            c = replace(c, coeffs=cf)
        conts.append(c)
        coeffs.append(cf)
    mixed, anim = _animate_with_strength(animator, coeffs, [c.strength for c in conts], progress)
    per_frame_s = (time.perf_counter() - t0) / max(anim["frames"], 1)
    out = []
    for (a, b, w), c, (lp, corr, pn, partial) in zip(items, conts, mixed):
        ta, tb = track_of[id(a)], track_of[id(b)]
        report = {**ta.report, "continuum": c.report,
                  "closures": _closure_rows(ta.requests.closures, settings, lp, animator,
                                            c.strength),
                  "partner_closures": _closure_rows(tb.requests.closures, settings, lp, animator,
                                                    c.strength, c.warp, float(tb.grid.fps),
                                                    ta.grid),
                  "sealed_frames": int((c.strength >= 1).sum()),
                  "partial_frames": int(partial.sum()),
                  "max_penetration_mm": abs(max(float(pn.max()), 0.0)),  # mm ≥ 0, never −0.0
                  "animation_frames_per_s": anim["frames_per_s"],
                  "frames_per_s": 1.0 / per_frame_s if per_frame_s > 0 else None,
                  "rest": settings.rest, "backend": anim["backend"]}
        track = Track(c.coeffs, c.time, ta.grid, ta.classes, ta.keys, ta.requests, report)
        ff = pack_frames(speaker, motion, lp, c.coeffs.detach().to(torch.float32).cpu(),
                         settings.fps, c.time, corr, texture=speaker.texture)
        out.append(Utterance(ff, report, track, c.strength > 0, lp, c.strength))
    return out


def _closure_rows(closures, settings: SpeakSettings, lips, animator, strength, warp=None,
                  fps_b: float | None = None, grid_a=None) -> list[dict]:
    """Report rows of closure requests: their frames and middle frame on A's grid (``warp``
    maps a partner's frames there; ``start_s``/``end_s`` stay the phone's own times), the
    strength σ and the lip gap at the middle frame."""
    from ..speech.measure import surface_gap_mm

    def on_a(k: int) -> int:
        if warp is None:
            return k
        return grid_a.nearest_frame(float(warp.to_a([k / fps_b])[0]))

    rows = []
    for r in closures:
        if settings.rest == "open" and r.kind == "silence":
            continue
        mid = on_a((r.first_frame + r.last_frame) // 2)
        gap = surface_gap_mm(lips, animator.lip, (animator.origin, animator.up, animator.front),
                             region=animator.region, frames=[mid])[0]
        rows.append({"kind": r.kind, "label": r.label, "start_s": r.start_s, "end_s": r.end_s,
                     "frames": [on_a(r.first_frame), on_a(r.last_frame)], "middle_frame": mid,
                     "strength": float(strength[mid]), "gap_mm": gap})
    return rows


__all__ = ["REST_MODES", "SpeakSettings", "Utterance", "mix_ramp", "ramp_frames", "ramp_strength",
           "speak", "speak_continuum", "speak_files"]
