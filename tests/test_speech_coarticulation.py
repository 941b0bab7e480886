"""Tests of liptorch.speech.coarticulation (Cohen & Massaro blending, closure requests) and
liptorch.speech.grid (the frame grid)."""
from __future__ import annotations

import math
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import torch

from liptorch.speech import coarticulation as co
from liptorch.speech.coarticulation import CoarticulationSettings, Dominance, blend, requests
from liptorch.speech.errors import TranscriptError
from liptorch.speech.grid import FrameGrid, as_fps, frame_count
from liptorch.speech.transcripts import Phone, Transcript, read_transcript

DATA = Path(__file__).parent / "data" / "speech"


def utterance(spec) -> Transcript:
    """Phones from (label, duration_s) pairs, ARPAbet."""
    phones, t = [], 0.0
    for k, (label, dur) in enumerate(spec):
        phones.append(Phone(label, t, t + dur, k + 1))
        t += dur
    return Transcript(tuple(phones), 0.0, t, "u.TextGrid", "phones", "textgrid")


# --------------------------------------------------------------------------- grid

def test_frame_count_is_the_ceiling_of_xmax_fps_computed_exactly():
    assert frame_count(1.2, 25) == 30  # 1.2·25 is 30.000000000000004 in floats
    assert frame_count(2.0, 25) == 50
    assert frame_count(2.01, 25) == 51  # 50.25 frames: the last one partly past xmax
    assert frame_count(0.3, 10) == 3
    assert frame_count(1.001, Fraction(30000, 1001)) == 30
    assert frame_count(1.0, 29.97) == 30  # 29.97 frames
    assert frame_count(0.01, 25) == 1
    assert frame_count(1.00000002, 25) == 25  # 5e-7 frames past 25: a rounded time
    assert frame_count(1.0000002, 25) == 26  # 5e-6 frames past: one more frame


def test_frame_grid_times():
    g = FrameGrid.for_duration(1.001, Fraction(30000, 1001))
    assert g.count == 30 and g.fps == Fraction(30000, 1001)
    t = g.times()
    assert t.dtype == np.float64 and t.shape == (30,)
    assert np.allclose(t, np.arange(30) * 1001 / 30000, rtol=0, atol=1e-15)
    assert g.time(29) == pytest.approx(29 * 1001 / 30000, abs=1e-15)
    assert g.duration_s == pytest.approx(1.001, abs=1e-12)
    g25 = FrameGrid.for_duration(1.2, 25)
    assert g25.first_frame_at_or_after(0.12) == 3 and g25.first_frame_at_or_after(0.1201) == 4
    assert g25.nearest_frame(0.5) == 13 and g25.nearest_frame(0.49) == 12  # ties go later
    assert g25.nearest_frame(-1) == 0 and g25.nearest_frame(99) == 29


@pytest.mark.parametrize("fps, match", [
    (0, "fps: expected 0 < fps ≤ 1000, found 0"), (-25, "found -25"),
    (44100, "found 44100"), (True, "found bool"), ("25", "found str"),
    (float("nan"), "fps: expected a finite number"),
])
def test_bad_fps(fps, match):
    with pytest.raises(TranscriptError, match=match):
        as_fps(fps)


def test_bad_xmax():
    with pytest.raises(TranscriptError, match="xmax: expected > 0 s, found 0"):
        frame_count(0.0, 25)
    with pytest.raises(TranscriptError, match="xmax: expected a finite number"):
        frame_count(math.inf, 25)


# --------------------------------------------------------------------------- blend

def test_two_segments_match_the_formula():
    """F = (D1 T1 + D2 T2) / (D1 + D2) with D = α exp(−θ|τ|^c), θ by the side of the centre."""
    d_b = Dominance(1.0, 18.0, 24.0, 1.0)
    d_v = Dominance(0.6, 14.0, 18.0, 1.3)
    settings = CoarticulationSettings({"bilabial": d_b, "open": d_v})
    centres = [0.20, 0.35]
    targets = torch.tensor([[1.0, -2.0], [0.0, 4.0]], dtype=torch.float64)
    times = [0.05, 0.2, 0.27, 0.35, 0.6]
    F = blend(centres, ["bilabial", "open"], targets, times, settings)
    for k, t in enumerate(times):
        def dom(d, centre):
            tau = centre - t
            theta = d.theta_anticipatory if tau >= 0 else d.theta_carryover
            return d.alpha * math.exp(-theta * abs(tau) ** d.c)
        w1, w2 = dom(d_b, 0.20), dom(d_v, 0.35)
        want = (w1 * targets[0] + w2 * targets[1]) / (w1 + w2)
        assert torch.allclose(F[k], want, rtol=0, atol=1e-12), (t, F[k], want)
    # dominance() is the numerator's D
    D = co.dominance(centres, ["bilabial", "open"], times, settings)
    assert D.shape == (5, 2) and abs(float(D[1, 0]) - 1.0) < 1e-15


def test_anticipation_and_carry_over_of_a_bilabial():
    """Alveolars (target 0) around a bilabial (target 1): the bilabial's influence starts
    before its onset and lasts past its offset, more before than after (θ← < θ→), and has
    faded 300 ms away."""
    t = utterance([("T", 0.2), ("D", 0.1), ("B", 0.08), ("D", 0.1), ("T", 0.2)])
    centres, classes = co.segments(t)
    targets = torch.tensor([[1.0 if c == "bilabial" else 0.0] for c in classes],
                           dtype=torch.float64)
    onset, offset, centre = t.phones[2].start_s, t.phones[2].end_s, t.phones[2].centre_s
    times = torch.tensor([onset - 0.03, offset + 0.03, centre - 0.05, centre + 0.05,
                          onset - 0.3, offset + 0.3, centre, onset - 0.1])
    F = blend(centres, classes, targets, times)[:, 0]
    # (defaults: 0.42, 0.32 | 0.70, 0.63 | 0.0025, 0.0003 | 0.96 | 0.15)
    assert F[0] > 0.35 and F[1] > 0.25  # 30 ms outside the phone, on both sides
    assert F[7] > 0.1  # still visible 100 ms before the onset
    assert F[2] > F[3] + 0.04  # anticipation reaches further than carry-over
    assert F[4] < 0.01 and F[5] < 0.01
    assert F[6] > 0.9
    # swapping the bilabial's rates mirrors the asymmetry
    d = co.DEFAULT_DOMINANCE["bilabial"]
    mirrored = CoarticulationSettings({"bilabial": Dominance(d.alpha, d.theta_carryover,
                                                             d.theta_anticipatory, d.c)})
    G = blend(centres, classes, targets, times, mirrored)[:, 0]
    assert torch.allclose(G[2], F[3], atol=1e-12) and torch.allclose(G[3], F[2], atol=1e-12)


def test_blend_is_a_convex_combination_far_from_every_centre():
    targets = torch.tensor([[3.0], [-1.0]], dtype=torch.float64)
    F = blend([0.0, 0.1], ["velar", "velar"], targets, [-30.0, 0.05, 40.0])
    assert torch.isfinite(F).all()  # exp(-28·40) underflows; the softmax does not
    d = co.DEFAULT_DOMINANCE["velar"]
    assert d.theta_anticipatory == d.theta_carryover and d.c == 1
    w = 1 / (1 + math.exp(-d.theta_carryover * 0.1))  # both velar: a constant ratio far away
    assert float(F[0]) == pytest.approx(3 * w - (1 - w), abs=1e-12)
    assert float(F[2]) == pytest.approx(-w + 3 * (1 - w), abs=1e-12)
    assert float(F[1]) == pytest.approx(1.0, abs=1e-12)  # midway between equal dominances


def test_batched_equals_looped_with_padding():
    gen = torch.Generator().manual_seed(0)
    lengths = [5, 3, 7]
    B, N, P = len(lengths), max(lengths), 4
    names = list(co.CLASSES)
    centres = torch.zeros(B, N, dtype=torch.float64)
    targets = torch.randn(B, N, P, generator=gen, dtype=torch.float64)
    classes = [["bilabial"] * N for _ in range(B)]
    mask = torch.zeros(B, N, dtype=torch.bool)
    times = torch.linspace(0, 1.0, 23, dtype=torch.float64)
    for b, n in enumerate(lengths):
        centres[b, :n] = torch.sort(torch.rand(n, generator=gen, dtype=torch.float64)).values
        classes[b][:n] = [names[int(i)] for i in torch.randint(len(names), (n,), generator=gen)]
        mask[b, :n] = True
    out = blend(centres, classes, targets, times, mask=mask)
    assert out.shape == (B, 23, P)
    for b, n in enumerate(lengths):
        one = blend(centres[b, :n], classes[b][:n], targets[b, :n], times)
        assert torch.allclose(out[b], one, rtol=0, atol=1e-13)
    # per-utterance times, and chunking the times does not change anything
    times_b = torch.stack([times, times + 0.1, times * 0.5])
    small = CoarticulationSettings(chunk_frames=4)
    assert torch.allclose(blend(centres, classes, targets, times_b, mask=mask),
                          blend(centres, classes, targets, times_b, small, mask=mask),
                          rtol=0, atol=1e-14)


def test_gradcheck_on_targets_and_dtype_follows_the_targets():
    centres = torch.tensor([0.05, 0.12, 0.2, 0.31], dtype=torch.float64)
    classes = ["silence", "bilabial", "rounded", "alveolar"]
    times = torch.linspace(0, 0.4, 9, dtype=torch.float64)
    targets = torch.randn(4, 2, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: blend(centres, classes, x, times), (targets,))
    f32 = blend(centres, classes, targets.detach().float(), times)
    assert f32.dtype == torch.float32
    assert blend(centres.tolist(), classes, targets.detach().tolist(), times.tolist()).dtype \
        == torch.float64
    idx = torch.tensor([co.CLASSES.index(c) for c in classes])
    assert torch.equal(blend(centres, idx, targets.detach(), times),
                       blend(centres, classes, targets.detach(), times))


@pytest.mark.parametrize("kw, match", [
    (dict(targets=torch.zeros(3, 2)), r"targets: expected shape \(2, P\) like centres, found \(3, 2\)"),
    (dict(times=[0.0, math.nan]), "times: expected finite values"),
    (dict(classes=["bilabial", "lips"]), r"classes\[1\]: expected one of"),
    (dict(classes=["bilabial"]), r"classes: expected shape \(2,\) or \(1, 2\)"),
    (dict(classes=torch.tensor([0, 99])), r"classes: expected indices in \[0, 11\]"),
    (dict(centres=[]), r"centres: expected shape \(N,\) or \(B, N\) with N ≥ 1"),
    (dict(mask=torch.ones(1, 2)), "mask: expected a bool tensor"),
])
def test_blend_errors(kw, match):
    args = dict(centres=[0.1, 0.2], classes=["bilabial", "open"],
                targets=torch.zeros(2, 2), times=[0.0, 0.1])
    args.update(kw)
    with pytest.raises(TranscriptError, match=match):
        blend(**args)


def test_settings_errors():
    with pytest.raises(TranscriptError, match="Dominance.theta_carryover: expected a finite number > 0"):
        Dominance(1.0, 10.0, -1.0)
    with pytest.raises(TranscriptError, match="Dominance.alpha"):
        Dominance(math.nan, 10.0, 10.0)
    with pytest.raises(TranscriptError, match="expected classes among .* found 'lips'"):
        CoarticulationSettings({"lips": Dominance(1, 1, 1)})
    with pytest.raises(TranscriptError, match="chunk_frames: expected an int ≥ 1, found 0"):
        CoarticulationSettings(chunk_frames=0)
    assert set(co.DEFAULT_DOMINANCE) == set(co.CLASSES)


# --------------------------------------------------------------------------- requests

def test_requests_of_an_mfa_file():
    r = requests(read_transcript(DATA / "mfa_arpa_long.TextGrid"), 25)
    assert r.grid.count == 30
    # by hand, frames k at k/25 s: B 0.12–0.20 holds frames 3, 4 → its middle frame 4 (0.16 s);
    # B 0.36–0.45 holds 9, 10, 11 → all; M 0.45–0.55 holds 12, 13 → the one nearest 0.50 s
    # (a tie: the later, 13); the final silence 0.82–1.2 s (≥ 250 ms) from 0.92 s (100 ms
    # after the speech) to the end: frames 23..29; the leading 120 ms silence: none
    got = [(q.kind, q.label, q.first_frame, q.last_frame) for q in r.requests]
    assert got == [("bilabial", "B", 4, 4), ("bilabial", "B", 9, 11), ("bilabial", "M", 13, 13),
                   ("silence", "''", 23, 29)]
    assert r.count == 4
    assert np.flatnonzero(r.sealed).tolist() == [4, 9, 10, 11, 13] + list(range(23, 30))
    assert np.flatnonzero(r.rest).tolist() == list(range(23, 30))
    assert not r.labiodental.any()
    assert r.owner[10] == 1 and r.owner[13] == 2 and r.owner[0] == -1 and r.owner[29] == 3
    assert r.requests[1].frames == range(9, 12) and r.requests[1].line == 50


def test_silence_rules():
    # a 250 ms pause between words: sealed only in its middle 50 ms (frames 0.30–0.35 s at
    # 100 fps); a 240 ms one: nothing; sil + "" (1.09–1.39 s) merge into one 300 ms silence,
    # sealed 1.19–1.29 s
    t = utterance([("AA1", 0.2), ("sp", 0.25), ("AA1", 0.2), ("sp", 0.24), ("IY1", 0.2),
                   ("sil", 0.1), ("", 0.2), ("IY1", 0.2)])
    r = requests(t, 100)
    sil = [q for q in r.requests if q.kind == "silence"]
    assert [(q.first_frame, q.last_frame) for q in sil] == [(30, 34), (119, 128)]
    assert (sil[1].first_phone, sil[1].last_phone, sil[1].label) == (5, 6, "'sil' ''")
    # a silence with no frame in its middle part requests its middle frame
    coarse = requests(t, 10)
    sil = [q for q in coarse.requests if q.kind == "silence"]
    assert (sil[0].first_frame, sil[0].last_frame) == (3, 3)


def test_labiodental_and_short_bilabials(caplog):
    t = read_transcript(DATA / "gaps_short.TextGrid")  # P 0.1–0.2, F 0.45–0.6, silences < 250 ms
    r = requests(t, 25)
    assert [(q.kind, q.first_frame, q.last_frame) for q in r.requests] == [
        ("bilabial", 4, 4), ("labiodental", 12, 14)]
    assert np.flatnonzero(r.labiodental).tolist() == [12, 13, 14]
    assert r.count == 1  # labiodentals are not closures
    # a 20 ms B between frames still gets its nearest frame; a seal wins a shared frame
    u = utterance([("AA1", 0.19), ("F", 0.01), ("B", 0.02), ("AA1", 0.2)])  # frame 5 at 0.2 s
    r = requests(u, 25)
    (f, b) = r.requests
    assert (f.kind, b.kind) == ("labiodental", "bilabial") and f.first_frame == b.first_frame == 5
    assert r.sealed[5] and not r.labiodental[5] and r.owner[5] == 1


def test_requests_use_given_classes_and_mapping():
    t = utterance([("AA1", 0.2), ("X", 0.1), ("AA1", 0.2)])
    with pytest.raises(TranscriptError, match="unknown arpabet phone 'X'"):
        requests(t, 25)
    assert requests(t, 25, mapping={"X": "bilabial"}).count == 1
    assert requests(t, 25, classes=["open", "labiodental", "open"]).count == 0
    with pytest.raises(TranscriptError, match=r"classes: expected one per phone \(3\), found 2"):
        requests(t, 25, classes=["open", "open"])
