"""``liptorch align`` against reference alignments: phones found, boundary errors, speed.

    PYTHONPATH=. .venv/bin/python experiments/align_accuracy.py AUDIO REFERENCE.TextGrid
        [AUDIO REFERENCE.TextGrid ...] [--speed SECONDS]

For each recording and its reference TextGrid (a ``words`` and a ``phones`` tier, as the
Montreal Forced Aligner writes them) the words of the reference's ``words`` tier are aligned with
:func:`liptorch.speech.align.align` and its phones compared with the reference's: the phone
sequences (stress digits removed, silences dropped) are matched in order (difflib's longest
matching blocks); "found" is the share of the reference's phones matched; for the matched
phones every boundary (start and end) is compared, and the table gives the share within 10, 20
and 50 ms and the median error (ms).

``--speed S``: also align a recording of at least S seconds made by concatenating the given
recordings (each with its words, in turn until S seconds are reached, 0.3 s of silence
between), timed three times (the median reported) with the machine's load average beside it.
"""
from __future__ import annotations

import argparse
import difflib
import os
import statistics
import sys
import time

import numpy as np


def _tier(path, name):
    from liptorch.speech.transcripts import read_textgrid

    return read_textgrid(path, name)


def compare(hyp, ref) -> dict:
    """hyp, ref: [(phone, start_s, end_s)] → found share, boundary errors (s)."""
    sm = difflib.SequenceMatcher(a=[p for p, _, _ in ref], b=[p for p, _, _ in hyp],
                                 autojunk=False)
    errors, matched = [], 0
    for block in sm.get_matching_blocks():
        for k in range(block.size):
            r, h = ref[block.a + k], hyp[block.b + k]
            matched += 1
            errors += [abs(h[1] - r[1]), abs(h[2] - r[2])]
    e = np.asarray(errors) if errors else np.full(1, np.inf)
    return {"ref_phones": len(ref), "found": matched / max(len(ref), 1),
            "within_10": float(np.mean(e <= 0.010 + 1e-9)),
            "within_20": float(np.mean(e <= 0.020 + 1e-9)),
            "within_50": float(np.mean(e <= 0.050 + 1e-9)),
            "median_ms": 1000 * float(np.median(e))}


def _reference(path):
    words = [p.label for p in _tier(path, "words").phones if p.label]
    ref = [(p.label, p.start_s, p.end_s) for p in _tier(path, "phones").phones]
    return " ".join(words), [(lab, a, b) for lab, a, b in ref if lab]


def _phone_tuples(ref):
    from liptorch.speech.align_text import strip_stress

    return [(strip_stress(lab.upper()), a, b) for lab, a, b in ref
            if lab.lower() not in ("sil", "sp", "spn")]


def run_one(audio, reference) -> dict:
    from liptorch.speech.align import align

    text, ref = _reference(reference)
    t0 = time.perf_counter()
    al = align(audio, text)
    seconds = time.perf_counter() - t0
    hyp = [(p.label.rstrip("012"), p.start, p.end) for p in al.phones]
    row = compare(hyp, _phone_tuples(ref))
    return {"name": os.path.basename(str(audio)), **row, "seconds": seconds,
            "duration_s": al.xmax, "score_per_frame": al.report["score_per_frame"]}


def _long_recording(pairs, seconds):
    from liptorch.speech.align_audio import MODEL_RATE, Recording, read_recording

    pieces, words, total = [], [], 0.0
    gap = np.zeros(int(0.3 * MODEL_RATE))
    while total < seconds:
        for audio, reference in pairs:
            rec = read_recording(audio)
            pieces += [rec.samples, gap]
            words.append(_reference(reference)[0])
            total += rec.duration_s + 0.3
            if total >= seconds:
                break
    x = np.concatenate(pieces)
    return Recording(x, len(x) / MODEL_RATE, MODEL_RATE, 1, "<concatenation>"), " ".join(words)


def speed(pairs, seconds) -> dict:
    from liptorch.speech.align import align

    rec, text = _long_recording(pairs, seconds)
    times = []
    for _ in range(3):
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        align(rec, text)
        times.append((time.perf_counter() - t0, load))
    med = statistics.median(t for t, _ in times)
    return {"duration_s": rec.duration_s, "median_s": med, "real_time": med / rec.duration_s,
            "runs": times, "cpus": os.cpu_count()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("pairs", nargs="+", help="AUDIO REFERENCE.TextGrid, repeated")
    p.add_argument("--speed", type=float, default=None, help="time a recording this long (s)")
    a = p.parse_args(argv)
    if len(a.pairs) % 2:
        p.error("expected AUDIO REFERENCE pairs")
    pairs = list(zip(a.pairs[::2], a.pairs[1::2]))
    print(f"{'recording':32s} {'ref':>4s} {'found':>6s} {'≤10ms':>6s} {'≤20ms':>6s} "
          f"{'≤50ms':>6s} {'median':>7s} {'score/fr':>8s} {'time':>6s}")
    for audio, reference in pairs:
        r = run_one(audio, reference)
        print(f"{r['name'][:32]:32s} {r['ref_phones']:4d} {100 * r['found']:5.1f}% "
              f"{100 * r['within_10']:5.1f}% {100 * r['within_20']:5.1f}% "
              f"{100 * r['within_50']:5.1f}% {r['median_ms']:5.1f}ms "
              f"{r['score_per_frame']:8.1f} {r['seconds']:5.2f}s")
    if a.speed:
        s = speed(pairs, a.speed)
        loads = ", ".join(f"{t:.2f} s (load {ld:.1f})" for t, ld in s["runs"])
        print(f"speed: {s['duration_s']:.1f} s of speech aligned in {s['median_s']:.2f} s "
              f"(median of 3: {loads}) = {s['real_time']:.3f}x real time on {s['cpus']} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
