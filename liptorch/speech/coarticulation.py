"""Cohen & Massaro (1993) dominance-function coarticulation, and per-frame lip-closure requests.

**Blending** (:func:`blend`).  Cohen & Massaro, "Modeling coarticulation in synthetic visual
speech" (in Thalmann & Thalmann, eds., *Models and Techniques in Computer Animation*, 1993):
every segment i has a target T_i (here any vector of P numbers: PCA coefficients, expression
weights) and a dominance over time

    D_i(t) = α_i · exp(−θ_i · |τ|^c_i),   τ = centre_i − t,

with θ_i = θ←_i (the anticipatory rate) before the segment's centre (τ > 0) and θ→_i (the
carry-over rate) after it.  The trajectory is the dominance-weighted mean of the targets,
F(t) = Σ_i D_i(t)·T_i / Σ_i D_i(t).  It is computed as a softmax over the segments of
log D_i(t), which is the same quotient without underflow far from every centre (float32's
exp underflows after ~100 units of θ·|τ|^c).

The paper gives the functional form and the qualitative relations; its figures use c = 1, and
it leaves the per-segment values to be tuned per speaker.  The defaults below
(:data:`DEFAULT_DOMINANCE`, θ in s^−c) are therefore **chosen here**, following the paper's
relations: lip-articulated consonants are highly dominant (bilabials and labiodentals: α ≈ 1,
their targets must be reached; the paper's example of a dominant /b/ and /f/), tongue
consonants whose lips the neighbours decide have low dominance (alveolars, velars: the
paper's /t/ and /k/ take the lip shape of the adjacent vowel), vowels are in between, and
rounding anticipates further than other postures (a smaller θ←; lip protrusion for /u/ starts
several consonants early; Benguerel & Cowan 1974).  With c = 1, θ = 20
s^−1 means a dominance that falls to 1/e 50 ms from the segment's centre.  The consonant rates
were set so that a bilabial between alveolars (80 ms, neighbours of 100 ms) draws the lips
about 40 % of the way 30 ms before its acoustic onset, 15 % 100 ms before and under 1 % 300 ms
before (the test ``test_anticipation_and_carry_over_of_a_bilabial`` pins these), in line with
lip-closing movements that start some 100-150 ms before the closure.

======== ===== ===== ===== ===  ======== ===== ===== ===== ===
class      α    θ←    θ→    c   class      α    θ←    θ→    c
======== ===== ===== ===== ===  ======== ===== ===== ===== ===
bilabial  1.0   30    36   1    dental    0.6   30    34   1
labiodent 0.9   30    36   1    alveolar  0.3   30    30   1
rounded   0.8   12    18   1    postalv.  0.7   24    28   1
open      0.6   16    20   1    velar     0.2   30    30   1
mid       0.4   18    20   1    rest      0.3   25    25   1
spread    0.6   16    20   1    silence   0.5   16    16   1
======== ===== ===== ===== ===  ======== ===== ===== ===== ===

Shapes: B utterances, N segments, T times, P target dimensions.  ``blend(centres (N,),
classes (N,), targets (N, P), times (T,)) -> (T, P)``, or with a leading B on all four (and an
optional ``mask`` (B, N) for padded segments) ``-> (B, T, P)``.  Float64 unless ``targets`` is
another floating dtype; the device is ``targets``'.  Memory is O(B · chunk · N) with the times
processed ``chunk_frames`` at a time (the result does not depend on the chunking).

**Closure requests** (:func:`requests`) say, per frame of a :class:`~.grid.FrameGrid`, where
the lips must be sealed or on the teeth whatever the blend gives: the lead's animation turns
them into constraints and its report counts them ("closures requested: N") and checks the lip
gap at each.  The frames *of* a phone are those sampled inside it, ``start ≤ k/fps < end``.

- each **bilabial** phone: sealed at its middle frame (the frame nearest its centre, also when
  no frame falls inside a very short phone), or at all its frames when it spans ≥ 3;
- each **silence** of ≥ 250 ms (consecutive silence phones merged, e.g. MFA's ``sil`` + ``""``):
  "rest, sealed" at the frames of its middle part, which leaves 100 ms on each side that
  touches speech for the lips to leave and reach the neighbouring phones (none at the
  utterance's start and end); the middle frame when no frame falls in it;
- each **labiodental** phone: its frames by the bilabial rule, flagged ``labiodental``
  (lower lip to the upper teeth, not sealed); a frame that is also sealed stays sealed only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import torch

from .errors import TranscriptError
from .gestures import ClosureKinematics
from .grid import FrameGrid
from .phonesets import CLASSES, SILENCE, class_indices, visemes
from .transcripts import Transcript


@dataclass(frozen=True)
class Dominance:
    """One class's dominance: magnitude α, anticipatory rate θ←, carry-over rate θ→ (s^−c),
    exponent c."""

    alpha: float
    theta_anticipatory: float
    theta_carryover: float
    c: float = 1.0

    def __post_init__(self):
        for name in ("alpha", "theta_anticipatory", "theta_carryover", "c"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v <= 0:
                raise TranscriptError(f"Dominance.{name}: expected a finite number > 0, found "
                                      f"{v!r}")


DEFAULT_DOMINANCE: dict[str, Dominance] = {
    "bilabial": Dominance(1.0, 30.0, 36.0),
    "labiodental": Dominance(0.9, 30.0, 36.0),
    "rounded": Dominance(0.8, 12.0, 18.0),
    "open": Dominance(0.6, 16.0, 20.0),
    "mid": Dominance(0.4, 18.0, 20.0),
    "spread": Dominance(0.6, 16.0, 20.0),
    "dental": Dominance(0.6, 30.0, 34.0),
    "alveolar": Dominance(0.3, 30.0, 30.0),
    "postalveolar": Dominance(0.7, 24.0, 28.0),
    "velar": Dominance(0.2, 30.0, 30.0),
    "rest": Dominance(0.3, 25.0, 25.0),
    SILENCE: Dominance(0.5, 16.0, 16.0),
}


@dataclass(frozen=True)
class CoarticulationSettings:
    """``dominance`` overrides :data:`DEFAULT_DOMINANCE` per class (others keep the default);
    ``chunk_frames`` bounds the memory of :func:`blend`; ``closure``: the closure gestures
    laid over the blend by :func:`~.track.utterance_tracks` (:mod:`.gestures`)."""

    dominance: Mapping[str, Dominance] = field(default_factory=dict)
    chunk_frames: int = 4096
    closure: ClosureKinematics = field(default_factory=ClosureKinematics)

    def __post_init__(self):
        for k, v in self.dominance.items():
            if k not in CLASSES:
                raise TranscriptError(f"CoarticulationSettings.dominance: expected classes among "
                                      f"{', '.join(CLASSES)}, found {k!r}")
            if not isinstance(v, Dominance):
                raise TranscriptError(f"CoarticulationSettings.dominance[{k!r}]: expected a "
                                      f"Dominance, found {type(v).__name__}")
        if isinstance(self.chunk_frames, bool) or not isinstance(self.chunk_frames, int) \
                or self.chunk_frames < 1:
            raise TranscriptError(f"CoarticulationSettings.chunk_frames: expected an int ≥ 1, "
                                  f"found {self.chunk_frames!r}")
        if not isinstance(self.closure, ClosureKinematics):
            raise TranscriptError(f"CoarticulationSettings.closure: expected ClosureKinematics, "
                                  f"found {type(self.closure).__name__}")

    def table(self) -> list[Dominance]:
        """The dominance of every class, in :data:`~.phonesets.CLASSES` order."""
        merged = {**DEFAULT_DOMINANCE, **self.dominance}
        return [merged[c] for c in CLASSES]


# --------------------------------------------------------------------------- blending

def _as_float(x, name: str, dtype, device) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x, dtype=np.float64))
    if not (t.is_floating_point() or t.dtype in (torch.int32, torch.int64)):
        raise TranscriptError(f"{name}: expected real numbers, found dtype {t.dtype}")
    t = t.to(device=device, dtype=dtype)
    if not torch.isfinite(t).all():
        raise TranscriptError(f"{name}: expected finite values, found NaN or inf")
    return t


def _class_tensor(classes, shape: tuple[int, int], device) -> torch.Tensor:
    B, N = shape
    if isinstance(classes, (torch.Tensor, np.ndarray)):
        idx = torch.as_tensor(classes, device=device)
        if idx.dtype not in (torch.int32, torch.int64, torch.int16, torch.uint8):
            raise TranscriptError(f"classes: expected class names or integer indices into "
                                  f"CLASSES, found dtype {idx.dtype}")
        idx = idx.long()
        if idx.numel() and (idx.min() < 0 or idx.max() >= len(CLASSES)):
            raise TranscriptError(f"classes: expected indices in [0, {len(CLASSES) - 1}], found "
                                  f"[{int(idx.min())}, {int(idx.max())}]")
    else:
        rows = list(classes)
        if rows and not isinstance(rows[0], str):
            idx = torch.tensor([class_indices(list(r)) for r in rows], dtype=torch.long,
                               device=device) if all(len(r) == len(rows[0]) for r in rows) \
                else None
            if idx is None:
                raise TranscriptError(f"classes: expected {B} rows of {N} class names, found "
                                      f"rows of lengths {[len(r) for r in rows]}")
        else:
            idx = torch.tensor(class_indices(rows), dtype=torch.long, device=device)
    if idx.dim() == 1:
        idx = idx.expand(B, -1)
    if tuple(idx.shape) != (B, N):
        raise TranscriptError(f"classes: expected shape ({N},) or ({B}, {N}) like centres, found "
                              f"{tuple(idx.shape)}")
    return idx


def _prepare(centres, classes, times, targets, settings, mask, strength=None):
    settings = settings or CoarticulationSettings()
    if targets is not None:
        tg = targets if isinstance(targets, torch.Tensor) else torch.as_tensor(
            np.asarray(targets, dtype=np.float64))
        dtype = tg.dtype if tg.is_floating_point() else torch.float64
        device = tg.device
    else:
        ref = centres if isinstance(centres, torch.Tensor) else None
        dtype = ref.dtype if ref is not None and ref.is_floating_point() else torch.float64
        device = ref.device if ref is not None else torch.device("cpu")
        tg = None
    c = _as_float(centres, "centres", dtype, device)
    tm = _as_float(times, "times", dtype, device)
    batched = c.dim() == 2
    if c.dim() not in (1, 2) or c.shape[-1] < 1:
        raise TranscriptError(f"centres: expected shape (N,) or (B, N) with N ≥ 1, found "
                              f"{tuple(c.shape)}")
    if not batched:
        c = c[None]
    B, N = c.shape
    if tm.dim() == 1:
        tm = tm[None].expand(B, -1)
    if tm.dim() != 2 or tm.shape[0] != B:
        raise TranscriptError(f"times: expected shape (T,) or ({B}, T), found "
                              f"{tuple(tm.shape)}")
    if tg is not None:
        tg = _as_float(tg, "targets", dtype, device)
        want = 3 if batched else 2
        if tg.dim() != want or tg.shape[-2] != N or (batched and tg.shape[0] != B):
            exp = f"({B}, {N}, P)" if batched else f"({N}, P)"
            raise TranscriptError(f"targets: expected shape {exp} like centres, found "
                                  f"{tuple(tg.shape)}")
        if not batched:
            tg = tg[None]
    idx = _class_tensor(classes, (B, N), device)
    if mask is None:
        m = torch.ones(B, N, dtype=torch.bool, device=device)
    else:
        m = torch.as_tensor(mask, device=device)
        if m.dtype != torch.bool or tuple(m.shape) != (B, N):
            raise TranscriptError(f"mask: expected a bool tensor of shape ({B}, {N}), found "
                                  f"{m.dtype} {tuple(m.shape)}")
        if not m.any(dim=1).all():
            raise TranscriptError("mask: expected at least one valid segment per utterance, "
                                  "found a row with none")
    table = settings.table()
    params = torch.tensor([[math.log(d.alpha), d.theta_anticipatory, d.theta_carryover, d.c]
                           for d in table], dtype=dtype, device=device)[idx]  # (B, N, 4)
    if strength is not None:
        st = _as_float(strength, "strength", dtype, device)
        st = st[None].expand(B, -1) if st.dim() == 1 else st
        if tuple(st.shape) != (B, N) or not bool((st > 0).all()):
            raise TranscriptError(f"strength: expected ({N},) or ({B}, {N}) numbers > 0 like "
                                  f"centres, found {tuple(st.shape)}")
        params = params.clone()
        params[..., 0] = params[..., 0] + st.log()
    return settings, batched, c, tm, tg, m, params


def _log_dominance(c, tt, m, params) -> torch.Tensor:
    """log D (B, t, N) at times tt (B, t)."""
    tau = c[:, None, :] - tt[:, :, None]
    log_alpha, th_a, th_c, expo = (params[..., k][:, None, :] for k in range(4))
    theta = torch.where(tau >= 0, th_a, th_c)
    logd = log_alpha - theta * tau.abs().pow(expo)
    return logd.masked_fill(~m[:, None, :], -math.inf)


def dominance(centres, classes, times, settings: CoarticulationSettings | None = None,
              mask=None) -> torch.Tensor:
    """The dominances D_i(t): centres (N,) or (B, N), times (T,) or (B, T) -> (T, N) or
    (B, T, N) (0 for masked segments)."""
    settings, batched, c, tm, _, m, params = _prepare(centres, classes, times, None, settings,
                                                      mask)
    out = torch.cat([_log_dominance(c, tm[:, k:k + settings.chunk_frames], m, params).exp()
                     for k in range(0, tm.shape[1], settings.chunk_frames)] or
                    [c.new_zeros(c.shape[0], 0, c.shape[1])], dim=1)
    return out if batched else out[0]


def blend(centres, classes, targets, times, settings: CoarticulationSettings | None = None,
          mask=None, strength=None) -> torch.Tensor:
    """F(t) = Σ D_i(t) T_i / Σ D_i(t).

    centres (N,) or (B, N) seconds; classes N class names (or B lists of N, or an int tensor
    of indices into :data:`~.phonesets.CLASSES`); targets (N, P) or (B, N, P); times (T,) or
    (B, T) seconds; mask (B, N) bool, True for real segments; strength (N,) or (B, N) > 0
    multiplies each segment's α (e.g. :func:`stress_strength`).  Returns (T, P) or (B, T, P).
    """
    settings, batched, c, tm, tg, m, params = _prepare(centres, classes, times, targets,
                                                       settings, mask, strength)
    chunks = []
    for k in range(0, tm.shape[1], settings.chunk_frames):
        w = torch.softmax(_log_dominance(c, tm[:, k:k + settings.chunk_frames], m, params),
                          dim=-1)
        chunks.append(w @ tg)
    out = torch.cat(chunks, dim=1) if chunks else tg.new_zeros(tg.shape[0], 0, tg.shape[-1])
    return out if batched else out[0]


#: α multiplier of a vowel by its ARPAbet stress digit (1 primary, 2 secondary, 0 unstressed)
STRESS_STRENGTH = {"1": 1.0, "2": 0.7, "0": 0.4}
VOWEL_CLASSES = ("open", "mid", "spread", "rounded")


def stress_strength(labels: Sequence[str], classes: Sequence[str]) -> list[float]:
    """Per phone, the α multiplier of its stress: a vowel whose label ends in an ARPAbet stress
    digit (as MFA's English ARPAbet models write them) gets :data:`STRESS_STRENGTH` of it, so an
    unstressed vowel yields more to its neighbours and undershoots its target (vowel
    undershoot, Lindblom 1963, "Spectrographic study of vowel reduction", JASA 35: reduced
    vowels fall short of their targets; the multipliers are chosen here); every other phone 1."""
    return [STRESS_STRENGTH.get(lab.strip()[-1:], 1.0) if c in VOWEL_CLASSES else 1.0
            for lab, c in zip(labels, classes)]


def segments(transcript: Transcript, classes: Sequence[str] | None = None, **visemes_kw):
    """``(centres (N,) float64 tensor, classes list of N names)`` of a transcript's phones;
    ``classes`` None classifies them with :func:`~.phonesets.visemes` (``phoneset=``,
    ``mapping=`` pass through)."""
    if classes is None:
        classes = visemes(transcript, **visemes_kw)
    if len(classes) != len(transcript.phones):
        raise TranscriptError(f"classes: expected one per phone ({len(transcript.phones)}), "
                              f"found {len(classes)}")
    centres = torch.tensor([p.centre_s for p in transcript.phones], dtype=torch.float64)
    return centres, list(classes)


# --------------------------------------------------------------------------- closure requests

SILENCE_SEAL_MIN_S = 0.25
SILENCE_MARGIN_S = 0.10
_EPS = 1e-9


@dataclass(frozen=True)
class Request:
    """One request: ``kind`` ``bilabial`` | ``silence`` | ``labiodental``; the phones
    ``first_phone``..``last_phone`` (inclusive; a silence may merge several), their label(s) and
    time span, the requested frames ``first_frame``..``last_frame`` (inclusive) and the source
    line of the first phone."""

    kind: str
    label: str
    first_phone: int
    last_phone: int
    start_s: float
    end_s: float
    first_frame: int
    last_frame: int
    line: int

    @property
    def frames(self) -> range:
        return range(self.first_frame, self.last_frame + 1)


@dataclass(frozen=True)
class ClosureRequests:
    """Per-frame requests on ``grid`` (T = ``grid.count``).

    ``sealed`` (T,) bool: lips closed (bilabial or long silence); ``rest`` (T,) bool: the
    sealed frames of long silences (lips also at rest); ``labiodental`` (T,) bool (never where
    ``sealed``); ``owner`` (T,) int64: the index into ``requests`` of the request that claimed
    each flagged frame first (−1 where none); ``requests``: every request, in time order.
    """

    grid: FrameGrid
    sealed: np.ndarray
    rest: np.ndarray
    labiodental: np.ndarray
    owner: np.ndarray
    requests: tuple[Request, ...]

    @property
    def closures(self) -> tuple[Request, ...]:
        """The sealing requests (bilabial phones and long silences)."""
        return tuple(r for r in self.requests if r.kind in ("bilabial", "silence"))

    @property
    def count(self) -> int:
        """"closures requested: N"."""
        return len(self.closures)


def _frames_between(grid: FrameGrid, lo: float, hi: float) -> tuple[int, int]:
    a = grid.first_frame_at_or_after(lo)
    b = min(grid.first_frame_at_or_after(hi), grid.count) - 1
    return a, b


def _phone_frames(grid: FrameGrid, start: float, end: float) -> tuple[int, int]:
    a, b = _frames_between(grid, start, end)
    if b - a + 1 >= 3:
        return a, b
    k = grid.nearest_frame(0.5 * (start + end))
    return k, k


def requests(transcript: Transcript, fps, classes: Sequence[str] | None = None,
             **visemes_kw) -> ClosureRequests:
    """The closure requests of ``transcript`` on its frame grid at ``fps`` (see the module
    docstring).  ``classes`` None classifies the phones (``phoneset=``, ``mapping=``)."""
    grid = FrameGrid.for_duration(transcript.xmax, fps)
    _, classes = segments(transcript, classes, **visemes_kw)
    phones = transcript.phones
    found: list[Request] = []
    i = 0
    while i < len(phones):
        cls, p = classes[i], phones[i]
        if cls == SILENCE:
            j = i
            while j + 1 < len(phones) and classes[j + 1] == SILENCE:
                j += 1
            start, end = p.start_s, phones[j].end_s
            if end - start >= SILENCE_SEAL_MIN_S - _EPS:
                lo = start + (SILENCE_MARGIN_S if i > 0 else 0.0)
                hi = end - (SILENCE_MARGIN_S if j < len(phones) - 1 else 0.0)
                a, b = _frames_between(grid, lo, hi)
                if b < a:
                    a = b = grid.nearest_frame(0.5 * (lo + hi))
                label = " ".join(repr(q.label) for q in phones[i:j + 1])
                found.append(Request("silence", label, i, j, start, end, a, b, p.line))
            i = j + 1
            continue
        if cls in ("bilabial", "labiodental"):
            a, b = _phone_frames(grid, p.start_s, p.end_s)
            found.append(Request(cls, p.label, i, i, p.start_s, p.end_s, a, b, p.line))
        i += 1
    T = grid.count
    sealed = np.zeros(T, dtype=bool)
    rest = np.zeros(T, dtype=bool)
    labio = np.zeros(T, dtype=bool)
    owner = np.full(T, -1, dtype=np.int64)
    for r_index, r in enumerate(found):  # seals first, so they win shared frames
        if r.kind == "labiodental":
            continue
        sl = slice(r.first_frame, r.last_frame + 1)
        sealed[sl] = True
        if r.kind == "silence":
            rest[sl] = True
        free = owner[sl] < 0
        owner[sl][free] = r_index
    for r_index, r in enumerate(found):
        if r.kind != "labiodental":
            continue
        sl = slice(r.first_frame, r.last_frame + 1)
        labio[sl] = ~sealed[sl]
        free = owner[sl] < 0
        owner[sl][free] = r_index
    return ClosureRequests(grid, sealed, rest, labio, owner, tuple(found))
