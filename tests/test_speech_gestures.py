"""liptorch.speech.gestures: closure gestures tied to the acoustic landmarks (a bilabial's seal
reached at its phone's start and held to its end, minimum-jerk movements meeting contact at peak
speed, the short-gap bridge that never crosses a vowel), and their place in the track."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import ict_animation_rig
from liptorch.speech.coarticulation import CoarticulationSettings
from liptorch.speech.errors import TranscriptError
from liptorch.speech.gestures import (BRIDGE_LEVEL, ClosureKinematics, bridges, closures,
                                      minimum_jerk, weights)
from liptorch.speech.phonesets import visemes
from liptorch.speech.track import utterance_track
from liptorch.speech.transcripts import Phone, Transcript
from liptorch.speech.visemes import motion_viseme_coefficients

KIN = ClosureKinematics()


def transcript(*items) -> Transcript:
    """Phones from (label, duration s) pairs, from 0."""
    at, phones = 0.0, []
    for i, (label, d) in enumerate(items):
        phones.append(Phone(label, at, at + d, i + 1))
        at += d
    return Transcript(tuple(phones), 0.0, at, "<test>")


def gestures_of(t: Transcript):
    cls = visemes(t, "arpabet")
    g = closures(t, cls, cls)
    return cls, g, bridges(t, cls, g, KIN)


def test_minimum_jerk_shape():
    u = np.linspace(0, 1, 101)
    s = minimum_jerk(u)
    assert s[0] == 0 and s[-1] == 1 and s[50] == pytest.approx(0.5)
    assert np.all(np.diff(s) >= 0)
    v = np.gradient(s, u)
    assert np.argmax(v) == 50 and v[50] == pytest.approx(1.875, rel=1e-3)


def test_seal_weight_is_one_from_the_closure_to_the_release():
    t = transcript(("", 0.3), ("AA1", 0.15), ("B", 0.08), ("AA1", 0.15), ("", 0.3))
    _, g, br = gestures_of(t)
    assert len(g) == 1 and not br
    start, end = t.phones[2].start_s, t.phones[2].end_s
    times = np.arange(0, t.xmax, 0.001)
    w = weights(times, g, KIN)[0]
    inside = (times >= start) & (times <= end)
    assert np.all(w[inside] == 1.0)
    assert np.all(w[times < start - 1e-9] < 1.0) and np.all(w[times > end + 1e-9] < 1.0)
    assert np.all(w[times <= start - KIN.closing_s] == 0.0)
    assert np.all(w[times >= end + KIN.opening_s] == 0.0)
    # contact at the movement's peak speed: the slope just before the closure is the largest
    v = np.diff(w) / 0.001
    k = int(np.searchsorted(times, start)) - 2
    assert v[k] == pytest.approx(v[:k + 1].max(), rel=1e-6)
    assert v[k] == pytest.approx(1.875 / KIN.closing_s, rel=0.02)


def test_short_gap_of_consonants_or_pause_is_bridged():
    # "...p sp b...": 40 ms pause; "...m s p...": a 70 ms /s/ between two bilabials
    for mid in ((("", 0.04),), (("S", 0.07),), (("T", 0.03), ("", 0.05))):
        t = transcript(("AA1", 0.15), ("P", 0.08), *mid, ("B", 0.08), ("AA1", 0.15))
        cls, g, br = gestures_of(t)
        assert br == [(0, 1)], mid
        times = np.arange(0, t.xmax, 0.001)
        w = weights(times, g, KIN, br).max(axis=0)
        between = (times > g[0].end_s) & (times < g[1].start_s)
        assert w[between].min() >= BRIDGE_LEVEL
        # the unbridged weights would open in between (probe for the test itself)
        assert weights(times, g, KIN).max(axis=0)[between].min() < BRIDGE_LEVEL


def test_no_bridge_across_a_vowel_or_a_long_gap():
    short_vowel = transcript(("AA1", 0.15), ("P", 0.08), ("AH0", 0.04), ("B", 0.08), ("AA1", 0.15))
    assert gestures_of(short_vowel)[2] == []
    long_gap = transcript(("AA1", 0.15), ("P", 0.08), ("", 0.13), ("B", 0.08), ("AA1", 0.15))
    assert gestures_of(long_gap)[2] == []
    glide = transcript(("AA1", 0.15), ("M", 0.08), ("W", 0.05), ("B", 0.08), ("AA1", 0.15))
    assert gestures_of(glide)[2] == [(0, 1)]        # /w/ is rounded but not a vowel


def test_settings_refusals():
    for kw in ({"closing_s": 0}, {"opening_s": -1}, {"bridge_level": 1.5}, {"enabled": 1}):
        with pytest.raises(TranscriptError, match="ClosureKinematics"):
            ClosureKinematics(**kw)
    with pytest.raises(TranscriptError, match="closure"):
        CoarticulationSettings(closure="fast")


@pytest.fixture(scope="module")
def rig():
    return ict_animation_rig(3)


def test_track_holds_the_bilabial_target_through_each_closure(rig):
    motion = rig["motion"]
    t = transcript(("", 0.3), ("AA1", 0.12), ("B", 0.08), ("AA1", 0.16), ("M", 0.07),
                   ("S", 0.06), ("P", 0.09), ("IY1", 0.12), ("", 0.3))
    tr = utterance_track(t, motion, 100)
    vc = motion_viseme_coefficients(motion)
    target = vc.coeffs[vc.row("bilabial")].to(tr.coeffs.dtype)
    for i in (2, 4, 6):
        p = t.phones[i]
        frames = [k for k in range(len(tr.time)) if p.start_s <= tr.time[k] < p.end_s]
        assert frames and all(bool(tr.requests.sealed[k]) for k in frames)
        for k in frames:
            torch.testing.assert_close(tr.coeffs[k], target, atol=1e-5, rtol=0)
        # the frame before the closure is on its way, not there yet
        assert float((tr.coeffs[frames[0] - 1] - target).norm()) > 1e-4
    # M s P: bridged, the lips stay near the bilabial target across the /s/
    s = t.phones[5]
    ks = [k for k in range(len(tr.time)) if s.start_s <= tr.time[k] < s.end_s]
    plain = utterance_track(t, motion, 100, coarticulation=CoarticulationSettings(
        closure=ClosureKinematics(enabled=False)))
    for k in ks:
        near = float((tr.coeffs[k] - target).norm())
        assert near < 0.5 * float((plain.coeffs[k] - target).norm())


def test_stress_strength_scales_only_vowels():
    from liptorch.speech.coarticulation import STRESS_STRENGTH, stress_strength

    labels = ["B", "EH1", "D", "AH0", "IY2", "UW", "sp"]
    classes = ["bilabial", "mid", "alveolar", "mid", "spread", "rounded", "silence"]
    assert stress_strength(labels, classes) == [1.0, STRESS_STRENGTH["1"], 1.0,
                                                STRESS_STRENGTH["0"], STRESS_STRENGTH["2"],
                                                1.0, 1.0]
    assert STRESS_STRENGTH["1"] > STRESS_STRENGTH["2"] > STRESS_STRENGTH["0"]


def test_blend_strength_is_the_same_as_a_scaled_alpha():
    from liptorch.speech.coarticulation import Dominance, blend

    centres = torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)
    classes = ["alveolar", "mid", "alveolar"]
    targets = torch.tensor([[0.0], [1.0], [0.0]], dtype=torch.float64)
    times = torch.linspace(0, 0.4, 41, dtype=torch.float64)
    a = blend(centres, classes, targets, times, strength=torch.tensor([1.0, 0.5, 1.0]))
    mid = Dominance(0.4 * 0.5, 18.0, 20.0)
    b = blend(centres, classes, targets, times, CoarticulationSettings(dominance={"mid": mid}))
    torch.testing.assert_close(a, b)
    with pytest.raises(TranscriptError, match="strength"):
        blend(centres, classes, targets, times, strength=torch.tensor([1.0, 0.0, 1.0]))


def test_stressed_vowel_opens_wider_than_unstressed(rig):
    from liptorch.speech.measure import lip_metrics

    motion = rig["motion"]
    gaps = {}
    for stress in ("1", "0"):
        t = transcript(("", 0.3), ("B", 0.07), (f"EH{stress}", 0.07), ("D", 0.06), ("", 0.3))
        tr = utterance_track(t, motion, 100)
        g = lip_metrics(motion.contours_from_coeffs(tr.coeffs), motion.axis[1])["gap_mm"]
        gaps[stress] = float(g[tr.grid.nearest_frame(t.phones[2].centre_s)])
    assert gaps["1"] > gaps["0"] + 0.3


def test_rounding_starts_before_the_rounded_vowel(rig):
    """Lip rounding (narrowing) anticipates /u/ across the consonants before it (Benguerel &
    Cowan 1974; Perkell & Matthies 1992): at the acoustic onset of UW the mouth has narrowed
    part of the way, and 100 ms before it already more than before IY."""
    from liptorch.speech.measure import lip_metrics

    motion = rig["motion"]
    widths = {}
    for v in ("UW1", "IY1"):
        t = transcript(("", 0.3), ("AA1", 0.15), ("S", 0.08), ("T", 0.06), (v, 0.15),
                       ("", 0.3))
        tr = utterance_track(t, motion, 100)
        w = lip_metrics(motion.contours_from_coeffs(tr.coeffs), motion.axis[1])["width_mm"]
        onset = t.phones[4].start_s
        widths[v] = {k: float(w[tr.grid.nearest_frame(onset - d)]) for k, d in
                     (("before", 0.10), ("onset", 0.0), ("middle", -0.075))}
    u, i = widths["UW1"], widths["IY1"]
    assert u["middle"] < i["middle"] - 3.0                       # the rounded vowel is narrow
    # narrowing 100 ms early, and more than half of the way at the onset (ICT identity 3:
    # 2.3 mm and 0.65; probe: a rounded θ← of 40 s⁻¹ instead of 12 gives 0.6 mm and 0.38, fails)
    assert u["before"] < i["before"] - 1.5
    share = (i["onset"] - u["onset"]) / (i["middle"] - u["middle"])
    assert share > 0.5
