"""Lip kinematics against a talker's articulography: aperture, closure timing, speeds.

:func:`compare` puts an animation's lip gap (a frames file's lips) beside a talker's lip
aperture (:class:`liptorch.sources.ema.EMAToken`) on the token's own alignment, and reports:

* **aperture r**: Pearson's correlation of liptorch's gap with the talker's aperture, the
  talker's linearly interpolated at the frame times (frames inside the sensor track only);
* **range ratio**: liptorch's 5–95 % range of the gap over the talker's of the aperture (the
  sensors sit on the lips' outer surface, so only ranges, not levels, compare);
* **peak opening / closing speed**, mm/s: the largest rise and fall of each trace between two
  frames (the talker's on the same frame times, so both use one step), and the fastest of the
  two (``fastest``, with the ratio liptorch / talker);
* **closures**: for every bilabial phone (its class by :func:`~.phonesets.visemes`), when
  liptorch's lips reach and leave the seal (:func:`seal_span`: the gap ≤
  :data:`SEAL_GAP_MM` = 0.5 mm) minus when the talker's aperture enters and leaves the lowest
  15 % of its local range (:func:`talker_span`); positive = liptorch later.  Threshold crossings
  are interpolated linearly between samples.  Beside them, each span against the phone's own
  boundaries (``talker_vs_phone_ms``, ``liptorch_vs_phone_ms``: entry − start, exit − end):
  where a talker's sensors leave the closure zone before the acoustic release (the lips
  decompress and the jaw lowers while they still touch), a seal released at the burst is late
  by that much.

**liptorch's gap** (:func:`contact_line_gap_mm`): along the contact line over the middle third
of the mouth, each lip's margin — per section, the upper lip's lowest vertex and the lower
lip's highest (heights along the speaker's axis) — interpolated linearly between its sections
(the chord the rendered margin follows), sampled at :data:`LINE_SAMPLES` lateral positions;
the gap is the largest upper − lower difference there, the sections' own lateral positions
inside the middle third included, so the maximum of the two piecewise-linear margins is found
exactly (≤ 0.5 mm: sealed along the whole middle third).

**The talker's local range** at a bilabial: the aperture's minimum and maximum over the phone
± :data:`LOCAL_WINDOW_S` (150 ms: the closing and opening movements, Löfqvist & Gracco 1997,
without the next syllable's); the closure is the run of samples at or below
``min + 0.15 · (max − min)`` that holds the aperture's minimum within the phone ± 50 ms.

Shapes: T frames, V lip vertices, S sections, Q contact-line samples, M talker samples.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import FrameInputError
from .measure import MIDDLE
from .phonesets import visemes
from .textgrid_writer import textgrid_text
from .transcripts import Transcript, parse_textgrid

#: sealed: the contact-line gap at or below this, mm
SEAL_GAP_MM = 0.5
#: the talker's closure: the lowest share of the aperture's local range
TALKER_SHARE = 0.15
#: the talker's local range: the bilabial phone ± this, s
LOCAL_WINDOW_S = 0.15
#: the seal and the talker's minimum are looked for within the phone ± this, s
SEARCH_S = 0.05
#: lateral samples of the contact line over the middle third
LINE_SAMPLES = 33


# --------------------------------------------------------------------------- liptorch's gap

def contact_line_gap_mm(lips, lip, section, axis, middle=MIDDLE,
                        samples: int = LINE_SAMPLES) -> np.ndarray:
    """(T,) the gap along the contact line over ``middle`` of the mouth (see the module
    docstring): ``lips (T, V, 3)`` mm, ``lip (V,)`` 0 upper / 1 lower, ``section (V,)`` each
    vertex's section (a section belongs to one lip), ``axis (3, 3)`` origin, up, front."""
    a = np.asarray(lips, dtype=np.float64)
    if a.ndim == 2:
        a = a[None]
    if a.ndim != 3 or a.shape[-1] != 3 or not np.isfinite(a).all():
        raise FrameInputError(f"lips: expected finite (T, V, 3) mm, found shape {a.shape}")
    lab, sec = np.asarray(lip).reshape(-1), np.asarray(section).reshape(-1)
    if lab.shape != (a.shape[1],) or sec.shape != (a.shape[1],):
        raise FrameInputError(f"lip, section: expected ({a.shape[1]},) like lips' vertices, "
                              f"found {lab.shape} and {sec.shape}")
    origin, up, front = np.asarray(axis, dtype=np.float64)
    up = up / np.linalg.norm(up)
    side = np.cross(up, front)
    side = side / np.linalg.norm(side)
    rel = a - origin
    lat, h = rel @ side, rel @ up                                    # (T, V)
    margins = []
    for which, pick in ((0, np.argmin), (1, np.argmax)):
        ids = np.unique(sec[lab == which])
        if ids.size < 2:
            raise FrameInputError(f"section: expected ≥ 2 sections of the {'lower' if which else 'upper'} lip, found {ids.size}")
        verts = [np.flatnonzero((sec == s) & (lab == which)) for s in ids]
        k = np.stack([v[pick(h[:, v], axis=1)] for v in verts], axis=1)  # (T, S)
        margins.append((np.take_along_axis(lat, k, 1), np.take_along_axis(h, k, 1)))
    lo, hi = lat.min(axis=1), lat.max(axis=1)
    q = np.linspace(middle[0], middle[1], samples)
    out = np.empty(a.shape[0])
    for t in range(a.shape[0]):
        a, b = lo[t] + (hi[t] - lo[t]) * middle[0], lo[t] + (hi[t] - lo[t]) * middle[1]
        (lu, hu), (ll, hl) = ((m[0][t], m[1][t]) for m in margins)
        knots = np.concatenate([lu, ll])  # both margins are linear between their sections
        xq = np.concatenate([lo[t] + (hi[t] - lo[t]) * q, knots[(knots >= a) & (knots <= b)]])
        ou, ol = np.argsort(lu), np.argsort(ll)
        out[t] = np.max(np.interp(xq, lu[ou], hu[ou]) - np.interp(xq, ll[ol], hl[ol]))
    return out


# --------------------------------------------------------------------------- events

def _crossing(t: np.ndarray, x: np.ndarray, i: int, j: int, level: float) -> float:
    """The time between samples i and j (adjacent) where x crosses ``level``, linearly."""
    if x[i] == x[j]:
        return float(0.5 * (t[i] + t[j]))
    w = (level - x[i]) / (x[j] - x[i])
    return float(t[i] + min(max(w, 0.0), 1.0) * (t[j] - t[i]))


def _run_edges(t: np.ndarray, x: np.ndarray, a: int, b: int, level: float) -> tuple[float, float]:
    """Entry and exit times of the run ``a..b`` (inclusive) of samples ≤ level."""
    on = float(t[a]) if a == 0 else _crossing(t, x, a - 1, a, level)
    off = float(t[b]) if b == len(x) - 1 else _crossing(t, x, b, b + 1, level)
    return on, off


def seal_span(time, gap, start_s: float, end_s: float, threshold: float = SEAL_GAP_MM,
              search_s: float = SEARCH_S) -> tuple[float, float] | None:
    """(reached, left) s of the seal (gap ≤ ``threshold``) of the phone ``start_s..end_s``:
    the sealed run overlapping the phone ± ``search_s`` most; None if there is none."""
    t, x = np.asarray(time, dtype=np.float64), np.asarray(gap, dtype=np.float64)
    low = x <= threshold
    best, best_overlap = None, 0.0
    k = 0
    while k < len(x):
        if not low[k]:
            k += 1
            continue
        j = k
        while j + 1 < len(x) and low[j + 1]:
            j += 1
        on, off = _run_edges(t, x, k, j, threshold)
        overlap = min(off, end_s + search_s) - max(on, start_s - search_s)
        if overlap > best_overlap:
            best, best_overlap = (on, off), overlap
        k = j + 1
    return best


def talker_span(time, aperture, start_s: float, end_s: float, share: float = TALKER_SHARE,
                window_s: float = LOCAL_WINDOW_S, search_s: float = SEARCH_S
                ) -> tuple[float, float] | None:
    """(entered, left) s of the talker's closure at the phone ``start_s..end_s``: the run of
    samples in the lowest ``share`` of the aperture's range over the phone ± ``window_s`` that
    holds its minimum within the phone ± ``search_s``; None when the window has no samples."""
    t, x = np.asarray(time, dtype=np.float64), np.asarray(aperture, dtype=np.float64)
    win = (t >= start_s - window_s) & (t <= end_s + window_s)
    near = np.flatnonzero((t >= start_s - search_s) & (t <= end_s + search_s))
    if not win.any() or near.size == 0:
        return None
    lo, hi = float(x[win].min()), float(x[win].max())
    level = lo + share * (hi - lo)
    m = int(near[np.argmin(x[near])])
    a = m
    while a > 0 and x[a - 1] <= level:
        a -= 1
    b = m
    while b + 1 < len(x) and x[b + 1] <= level:
        b += 1
    return _run_edges(t, x, a, b, level)


# --------------------------------------------------------------------------- the report

@dataclass(frozen=True)
class Closure:
    """One bilabial: its phone, liptorch's seal span and the talker's closure span (s; None
    when not found) and the errors, ms (liptorch − talker)."""

    label: str
    start_s: float
    end_s: float
    liptorch: tuple[float, float] | None
    talker: tuple[float, float] | None

    @property
    def onset_error_ms(self) -> float | None:
        if self.liptorch is None or self.talker is None:
            return None
        return 1000.0 * (self.liptorch[0] - self.talker[0])

    @property
    def release_error_ms(self) -> float | None:
        if self.liptorch is None or self.talker is None:
            return None
        return 1000.0 * (self.liptorch[1] - self.talker[1])


def _vs_phone(span, c: Closure) -> list[float] | None:
    """[entry − phone start, exit − phone end] ms: where a closure lies against the acoustic
    closure and release."""
    return None if span is None else [1000.0 * (span[0] - c.start_s), 1000.0 * (span[1] - c.end_s)]


def _speeds(x: np.ndarray, fps: float) -> dict[str, float]:
    v = np.diff(x) * fps
    return {"opening_mm_s": float(max(v.max(), 0.0)), "closing_mm_s": float(max(-v.min(), 0.0)),
            "fastest_mm_s": float(np.abs(v).max())}


def _range(x: np.ndarray) -> float:
    lo, hi = np.percentile(x, [5.0, 95.0])
    return float(hi - lo)


def token_transcript(token) -> Transcript:
    """The token's phone alignment as a :class:`~.transcripts.Transcript` (through the
    TextGrid it writes, so it reads as ``liptorch speak`` reads that file)."""
    tiers = token.tiers()
    if not tiers["phones"]:
        raise FrameInputError(f"{token.source}: expected a phone alignment, found none (a CSV "
                              f"needs its TextGrid)")
    return parse_textgrid(textgrid_text(tiers, token.duration_s), "phones", token.source)


def compare(frame_time, gap, talker_time, aperture, transcript: Transcript) -> dict:
    """The report (see the module docstring): ``frame_time, gap (T,)`` liptorch's gap,
    ``talker_time, aperture (M,)`` the talker's, ``transcript`` the alignment both follow."""
    ft, g = np.asarray(frame_time, dtype=np.float64), np.asarray(gap, dtype=np.float64)
    tt, ap = np.asarray(talker_time, dtype=np.float64), np.asarray(aperture, dtype=np.float64)
    if ft.shape != g.shape or ft.ndim != 1 or len(ft) < 3:
        raise FrameInputError(f"gap: expected (T,) like the frame times, T ≥ 3, found "
                              f"{g.shape} and {ft.shape}")
    if tt.shape != ap.shape or tt.ndim != 1 or len(tt) < 3 or not np.isfinite(ap).all():
        raise FrameInputError(f"aperture: expected finite (M,) like the talker's times, M ≥ 3, "
                              f"found {ap.shape} and {tt.shape}")
    inside = (ft >= tt[0]) & (ft <= tt[-1])
    if inside.sum() < 3:
        raise FrameInputError(f"frame times: expected ≥ 3 frames inside the talker's "
                              f"{tt[0]:.3f}–{tt[-1]:.3f} s, found {int(inside.sum())}")
    fl, tl = g[inside], np.interp(ft[inside], tt, ap)
    fps = 1.0 / float(np.median(np.diff(ft)))
    r = float(np.corrcoef(fl, tl)[0, 1]) if fl.std() > 0 and tl.std() > 0 else math.nan
    classes = visemes(transcript)
    closures = [Closure(p.label, p.start_s, p.end_s, seal_span(ft, g, p.start_s, p.end_s),
                        talker_span(tt, ap, p.start_s, p.end_s))
                for p, c in zip(transcript.phones, classes) if c == "bilabial"]
    errs = [abs(e) for c in closures for e in (c.onset_error_ms, c.release_error_ms)
            if e is not None]
    lip_speed, talk_speed = _speeds(fl, fps), _speeds(tl, fps)
    return {
        "frames": int(inside.sum()), "fps": fps,
        "aperture_r": r,
        "range_mm": {"liptorch": _range(fl), "talker": _range(tl)},
        "range_ratio": _range(fl) / _range(tl) if _range(tl) > 0 else math.nan,
        "speed_mm_s": {"liptorch": lip_speed, "talker": talk_speed},
        "fastest_ratio": lip_speed["fastest_mm_s"] / talk_speed["fastest_mm_s"]
        if talk_speed["fastest_mm_s"] > 0 else math.nan,
        "closures": [{**asdict(c), "onset_error_ms": c.onset_error_ms,
                      "release_error_ms": c.release_error_ms,
                      "talker_vs_phone_ms": _vs_phone(c.talker, c),
                      "liptorch_vs_phone_ms": _vs_phone(c.liptorch, c)} for c in closures],
        "mean_abs_error_ms": float(np.mean(errs)) if errs else None,
        "unsealed": [c.label for c in closures if c.liptorch is None],
    }


def compare_frames(frames, token, transcript: Transcript | None = None) -> dict:
    """:func:`compare` of a frames file (``FramesFile``) and an EMA token; ``transcript``
    None uses the token's own alignment."""
    gap = contact_line_gap_mm(frames.lips, frames.lip, frames.section, frames.axis)
    t = transcript if transcript is not None else token_transcript(token)
    report = compare(frames.time, gap, token.time, token.aperture_mm(), t)
    report["source"] = {"frames": getattr(frames, "source", None), "ema": token.source,
                        "transcript": t.source}
    return report


def summary_line(report: dict) -> str:
    """One line of the report's numbers."""
    def ms(v):
        return "–" if v is None else f"{v:+.0f}"
    on = ", ".join(ms(c["onset_error_ms"]) for c in report["closures"]) or "none"
    off = ", ".join(ms(c["release_error_ms"]) for c in report["closures"]) or "none"
    sp = report["speed_mm_s"]
    return (f"aperture r {report['aperture_r']:.2f}; closure onset {on} ms, release {off} ms; "
            f"range {report['range_ratio']:.2f}x; fastest {sp['liptorch']['fastest_mm_s']:.0f} "
            f"vs {sp['talker']['fastest_mm_s']:.0f} mm/s ({report['fastest_ratio']:.2f}x)")


__all__ = ["Closure", "LINE_SAMPLES", "LOCAL_WINDOW_S", "SEAL_GAP_MM", "TALKER_SHARE", "compare",
           "compare_frames", "contact_line_gap_mm", "seal_span", "summary_line", "talker_span",
           "token_transcript"]
