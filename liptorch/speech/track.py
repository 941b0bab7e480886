"""The coefficient track of an utterance: viseme targets blended by Cohen & Massaro.

:func:`utterance_track` turns a :class:`~.transcripts.Transcript` into motion-model
coefficients on the frame grid of the transcript (T = ⌈xmax · fps⌉ frames, frame k at k / fps:
:mod:`.grid`, so the animation lasts the TextGrid's ``xmax``):

1. every phone gets its class (:func:`~.phonesets.visemes`, the phone set detected per file;
   a user table's ``phones`` map extra or overriding symbols) and its target key
   (:meth:`~.visemes.VisemeTable.key_of`: the class, ``rest`` for silence, or the phone's own
   weights);
2. the targets are projected once onto the motion model
   (:func:`~.visemes.motion_viseme_coefficients`: ICT expression weights through the model's own
   neutral and expression modes, or, with ``params``, the synthetic speaker's articulations);
3. the per-phone target coefficients are blended over the frame times with each phone's class
   dominance (:func:`~.coarticulation.blend`; silence keeps the silence dominance and the rest
   target);
4. :func:`~.coarticulation.requests` gives the closure requests (sealed frames at bilabials
   and long silences, labiodental frames), which the animation turns into constraints.

:func:`utterance_tracks` does several utterances in one blend (padded segments masked), and
returns a padded ``(B, T_max, P)`` batch besides the per-utterance tracks.

Shapes: B utterances, N phones, T frames, P motion components.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from fractions import Fraction
from typing import Sequence

import numpy as np
import torch

from .coarticulation import (ClosureRequests, CoarticulationSettings, blend, requests,
                             stress_strength)
from .errors import TranscriptError
from .gestures import apply as apply_gestures, bridges, closures
from .grid import FrameGrid
from .phonesets import PHONESETS, SILENCE, detect_phoneset, visemes
from .transcripts import Transcript
from .visemes import VisemeCoefficients, as_table, motion_viseme_coefficients

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Track:
    """One utterance's animation track.

    ``coeffs (T, P)``: motion coefficients (the motion model's dtype and device); ``time (T,)``
    float64 s (k / fps); ``grid``: the frame grid; ``classes``: the class of every phone;
    ``keys``: every phone's target key; ``requests``: the closure requests on ``grid``;
    ``report``: ``phoneset``, ``phones`` (count), ``visemes`` (``[label, class]`` per phone),
    ``closures_requested``, ``labiodentals_requested``, ``frames``, ``fps``, ``duration_s``,
    ``xmax_s``, ``viseme_projection_mm``.
    """

    coeffs: torch.Tensor
    time: np.ndarray
    grid: FrameGrid
    classes: list[str]
    keys: list[str]
    requests: ClosureRequests
    report: dict


@dataclass(frozen=True)
class TrackBatch:
    """``coeffs (B, T_max, P)``: each utterance's coefficients, frames past its own end
    holding its last frame; ``lengths (B,)`` int64 frames; ``tracks``: the B :class:`Track`;
    ``visemes``: the projected targets (shared by all)."""

    coeffs: torch.Tensor
    lengths: np.ndarray
    tracks: list[Track]
    visemes: VisemeCoefficients

    @property
    def mask(self) -> np.ndarray:
        """``(B, T_max)`` bool, True for each utterance's own frames."""
        return np.arange(self.coeffs.shape[1])[None] < self.lengths[:, None]


def utterance_tracks(transcripts: Sequence[Transcript], motion, fps, table=None, params=None,
                     coarticulation: CoarticulationSettings | None = None,
                     phoneset: str | None = None,
                     targets: VisemeCoefficients | None = None) -> TrackBatch:
    """The tracks of several utterances on one motion model, blended together.

    ``motion``: a :class:`~liptorch.motion.pca.MotionModel` (with ICT expression modes, or the
    synthetic speaker's with ``params`` its :class:`~liptorch.sources.synth.SpeakerParams`); ``fps``:
    a number or a Fraction; ``table``: a :class:`~.visemes.VisemeTable`, a JSON path, a mapping
    of overrides or None (the default); ``phoneset`` None detects it per transcript;
    ``targets``: already projected targets (else projected here).
    """
    items = list(transcripts)
    if not items:
        raise TranscriptError("transcripts: expected at least one Transcript, found none")
    for i, t in enumerate(items):
        if not isinstance(t, Transcript):
            raise TranscriptError(f"transcripts[{i}]: expected a Transcript, found "
                                  f"{type(t).__name__}")
        if not t.phones:
            raise TranscriptError(f"transcripts[{i}]: {t.source}: expected phones, found none")
    if phoneset is not None and phoneset not in PHONESETS:
        raise TranscriptError(f"phoneset: expected one of {', '.join(PHONESETS)} or None, found "
                              f"{phoneset!r}")
    table = as_table(table)
    if targets is None:
        targets = motion_viseme_coefficients(motion, table, params)
    grids = [FrameGrid.for_duration(t.xmax, fps) for t in items]
    mapping = table.mapping()
    sets, classes, keys = [], [], []
    for t in items:
        ps = phoneset or detect_phoneset(t)
        cls = visemes(t, ps, mapping)
        sets.append(ps)
        classes.append(cls)
        keys.append([table.key_of(p.label, c) for p, c in zip(t.phones, cls)])
    missing = sorted({k for ks in keys for k in ks} - set(targets.keys))
    if missing:
        raise TranscriptError(f"targets: expected a target for every phone, missing "
                              f"{', '.join(missing)}")
    B = len(items)
    N = max(len(t.phones) for t in items)
    dtype, device = motion.mean.dtype, motion.mean.device
    centres = torch.zeros(B, N, dtype=torch.float64)
    mask = torch.zeros(B, N, dtype=torch.bool)
    cls_rows, rows, strength = _segment_rows(items, sets, classes, keys, targets, centres, mask)
    tg = targets.coeffs.to(device="cpu", dtype=torch.float64)[rows]       # (B, N, P)
    # every row samples the same times k / fps (a shorter utterance's extra frames are replaced)
    times = torch.from_numpy(max(grids, key=lambda g: g.count).times())
    out = blend(centres, cls_rows, tg, times, coarticulation, mask, strength)  # (B, T, P) f64
    lengths = np.array([g.count for g in grids], dtype=np.int64)
    kin = (coarticulation or CoarticulationSettings()).closure
    for b, n in enumerate(lengths):
        out[b, :n] = _gestured(items[b], classes[b], keys[b], out[b, :n], times[:n], targets,
                               kin)
        out[b, n:] = out[b, n - 1]
    out = out.to(device=device, dtype=dtype)
    report_targets = targets.report()
    tracks = []
    for b, t in enumerate(items):
        g = grids[b]
        r = requests(t, fps, classes[b])
        report = {
            "source": t.source, "phoneset": sets[b], "phones": len(t.phones),
            "visemes": [[p.label, c] for p, c in zip(t.phones, classes[b])],
            "closures_requested": r.count,
            "labiodentals_requested": sum(1 for q in r.requests if q.kind == "labiodental"),
            "frames": g.count, "fps": float(g.fps), "duration_s": g.duration_s,
            "xmax_s": float(t.xmax),
            "viseme_projection_mm": {k: report_targets[k] for k in dict.fromkeys(keys[b])},
        }
        tracks.append(Track(out[b, :g.count], g.times(), g, classes[b], keys[b], r, report))
        log.info("%s: %d phones (%s), %d frames at %s fps, %d closures requested", t.source,
                 len(t.phones), sets[b], g.count, _fps_text(g.fps), r.count)
    return TrackBatch(out, lengths, tracks, targets)


def utterance_track(transcript: Transcript, motion, fps, table=None, params=None,
                    coarticulation: CoarticulationSettings | None = None,
                    phoneset: str | None = None) -> Track:
    """The :class:`Track` of one utterance (:func:`utterance_tracks` of one)."""
    return utterance_tracks([transcript], motion, fps, table, params, coarticulation,
                            phoneset).tracks[0]


def _segment_rows(items, sets, classes, keys, targets, centres, mask):
    """Fill ``centres``, ``mask`` (B, N) in place; return the padded class rows, the target
    rows (B, N) and the stress strengths (B, N) of the blend."""
    B, N = centres.shape
    cls_rows = []
    rows = torch.zeros(B, N, dtype=torch.long)
    strength = torch.ones(B, N, dtype=torch.float64)
    for b, t in enumerate(items):
        n = len(t.phones)
        centres[b, :n] = torch.tensor([p.centre_s for p in t.phones], dtype=torch.float64)
        centres[b, n:] = t.phones[-1].centre_s
        mask[b, :n] = True
        cls_rows.append(classes[b] + [SILENCE] * (N - n))
        rows[b, :n] = torch.tensor([targets.row(k) for k in keys[b]])
        if sets[b] == "arpabet":
            strength[b, :n] = torch.tensor(stress_strength(t.labels, classes[b]))
    return cls_rows, rows, strength


def _gestured(transcript: Transcript, classes, keys, coeffs: torch.Tensor, times, targets,
              kin) -> torch.Tensor:
    """The closure gestures (:mod:`.gestures`) over one utterance's blended ``coeffs (T, P)``."""
    gs = closures(transcript, classes, keys)
    if not gs or not kin.enabled:
        return coeffs
    tg = targets.coeffs.to(device="cpu", dtype=coeffs.dtype)[
        torch.tensor([targets.row(g.key) for g in gs])]
    new, _ = apply_gestures(coeffs, times.numpy(), gs, tg, kin,
                            bridges(transcript, classes, gs, kin))
    return new


def _fps_text(fps: Fraction) -> str:
    return str(fps.numerator) if fps.denominator == 1 else f"{fps.numerator}/{fps.denominator}"


__all__ = ["Track", "TrackBatch", "utterance_track", "utterance_tracks"]
