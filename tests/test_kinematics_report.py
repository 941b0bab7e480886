"""liptorch.speech.kinematics: the report's measures on synthetic traces with known answers, the
contact-line gap on a synthetic lip mesh, and ``liptorch kinematics`` end to end."""
from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from liptorch.cli import main
from liptorch.sources.ema import read_ema
from liptorch.speech.kinematics import (compare, compare_frames, contact_line_gap_mm, seal_span,
                                        talker_span, token_transcript)

BOB = Path(__file__).resolve().parent / "data" / "ema" / "ema_bob.mat"
AXIS = np.array([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])  # up y, front z: side −x


def _mesh(upper_h, lower_h, xs_u, xs_l):
    """Lips (T, V, 3): per section a margin vertex and one 3 mm away from the mouth; heights
    upper_h (T, Su), lower_h (T, Sl) at lateral positions xs_u, xs_l (side = up × front = −x)."""
    T = upper_h.shape[0]
    verts, lip, sec = [], [], []
    for s, x in enumerate(xs_u):
        verts += [np.stack([np.full(T, -x), upper_h[:, s], np.zeros(T)], 1),
                  np.stack([np.full(T, -x), upper_h[:, s] + 3, np.zeros(T)], 1)]
        lip += [0, 0]
        sec += [s, s]
    for s, x in enumerate(xs_l):
        verts += [np.stack([np.full(T, -x), lower_h[:, s] - 3, np.zeros(T)], 1),
                  np.stack([np.full(T, -x), lower_h[:, s], np.zeros(T)], 1)]
        lip += [1, 1]
        sec += [len(xs_u) + s] * 2
    return np.stack(verts, 1), np.array(lip), np.array(sec)


def test_contact_line_gap_interpolates_each_margin_between_its_sections():
    xs_u = np.arange(11.0)                     # 0..10: the mouth's lateral extent
    xs_l = np.arange(0.5, 10.0, 1.0)           # sections between the upper ones
    up = np.abs(xs_u - 5)[None]                # a V: 1.667 mm at the middle third's ends
    low = -0.2 * np.abs(xs_l - 5)[None]
    lips, lip, sec = _mesh(up, low, xs_u, xs_l)
    g = contact_line_gap_mm(lips, lip, sec, AXIS)
    # at x = 10/3 and 20/3 both margins are linear between their samples: 1.2 · 5/3
    assert g[0] == pytest.approx(1.2 * 5.0 / 3.0, abs=1e-9)
    # a gap only between two section samples (a chord) still counts
    up2 = np.zeros((1, 11))
    low2 = np.zeros((1, 10))
    low2[0, 4] = -2.0                          # the lower lip dips at x = 4.5
    g2 = contact_line_gap_mm(*_mesh(up2, low2, xs_u, xs_l), AXIS)
    assert g2[0] == pytest.approx(2.0, abs=1e-9)


def _closure_trace(t, start, end, ramp=0.04, open_=10.0, low=0.0):
    k = np.where(t < start, np.clip((start - t) / ramp, 0, 1),
                 np.where(t > end, np.clip((t - end) / ramp, 0, 1), 0.0))
    return low + (open_ - low) * k


def test_seal_span_interpolates_the_threshold_crossings():
    t = np.arange(0, 1, 0.01)
    g = _closure_trace(t, 0.40, 0.55)          # 10 mm / 40 ms ramps: 0.5 mm at ±2 ms
    on, off = seal_span(t, g, 0.40, 0.55)
    assert on == pytest.approx(0.398, abs=1e-9) and off == pytest.approx(0.552, abs=1e-9)
    assert seal_span(t, g + 1.0, 0.40, 0.55) is None                       # never sealed
    g2 = np.minimum(g, _closure_trace(t, 0.80, 0.85))                      # another seal
    assert seal_span(t, g2, 0.80, 0.85) == pytest.approx((0.798, 0.852), abs=1e-9)


def test_talker_span_is_the_lowest_15_percent_of_the_local_range():
    t = np.arange(0, 1, 0.001)
    ap = 20.0 + _closure_trace(t, 0.40, 0.50, ramp=0.05, open_=10.0)      # 20..30 mm
    on, off = talker_span(t, ap, 0.40, 0.50)
    assert on == pytest.approx(0.40 - 0.0075, abs=2e-4) and off == pytest.approx(0.5075, abs=2e-4)
    far = ap + np.where(t > 0.8, 30.0, 0.0)    # a far excursion outside the local window
    assert talker_span(t, far, 0.40, 0.50) == pytest.approx((on, off), abs=1e-9)


def _bob_transcript():
    return token_transcript(read_ema(BOB))


def test_compare_known_answers():
    tr = _bob_transcript()
    tt = np.arange(0, 0.6, 0.01)
    ap = 12.0 + _closure_trace(tt, 0.20, 0.30, open_=8.0) + 0 * tt
    ap = np.minimum(ap, 12.0 + _closure_trace(tt, 0.45, 0.53, open_=8.0))
    ft = np.arange(0, 0.6, 0.01)
    shift = 0.02                                 # liptorch 20 ms late, twice the aperture
    gap = np.interp(ft - shift, tt, 2.0 * (ap - 12.0))
    r = compare(ft, gap, tt, ap, tr)
    assert 0.5 < r["aperture_r"] < 0.95
    same = compare(ft, 2.0 * (ap - 12.0), tt, ap, tr)
    assert same["aperture_r"] == pytest.approx(1.0)
    assert same["range_ratio"] == pytest.approx(2.0)
    assert same["fastest_ratio"] == pytest.approx(2.0)
    sp = same["speed_mm_s"]["talker"]
    assert sp["closing_mm_s"] == pytest.approx(sp["opening_mm_s"]) and sp["closing_mm_s"] > 0
    assert [c["label"] for c in r["closures"]] == ["B", "B"]
    for c in r["closures"]:
        assert c["onset_error_ms"] > 10 and c["release_error_ms"] > 10   # liptorch later
    # shifted back, the errors are those of the two measures' thresholds only
    early = compare(ft, np.interp(ft + shift, tt, 2.0 * (ap - 12.0)), tt, ap, tr)
    for late, c in zip(r["closures"], early["closures"]):
        assert late["onset_error_ms"] - c["onset_error_ms"] == pytest.approx(40.0, abs=1.0)


def _fake_frames(gap, time):
    xs = np.arange(11.0)
    up = np.repeat(0.5 * gap[:, None], 11, 1)
    low = np.repeat(-0.5 * gap[:, None], 11, 1)
    lips, lip, sec = _mesh(up, low, xs, xs)
    return SimpleNamespace(lips=lips, lip=lip, section=sec, axis=AXIS, time=time,
                           source="<fake>")


def test_compare_frames_and_plot(tmp_path):
    from liptorch.speech.kinematics_plot import plot_kinematics

    tok = read_ema(BOB)
    ft = np.arange(0, 0.6, 0.01)
    gap = np.clip(np.interp(ft, tok.time, tok.aperture_mm()) - 12.3, 0, None)
    f = _fake_frames(gap, ft)
    r = compare_frames(f, tok)
    assert r["aperture_r"] > 0.99 and len(r["closures"]) == 2 and not r["unsealed"]
    assert all(abs(c["onset_error_ms"]) < 15 for c in r["closures"])
    plot_kinematics(f, tok, token_transcript(tok), tmp_path / "k.png")
    assert (tmp_path / "k.png").stat().st_size > 10000


def test_cli_writes_the_alignment_and_audio(tmp_path, capsys):
    rc = main(["kinematics", "--ema", str(BOB), "--write-textgrid", str(tmp_path / "b.TextGrid"),
               "--write-wav", str(tmp_path / "b.wav")])
    assert rc == 0 and (tmp_path / "b.TextGrid").is_file() and (tmp_path / "b.wav").is_file()
    rc = main(["kinematics", "--ema", str(BOB)])
    assert rc == 2
    assert "expected a frames.npz" in capsys.readouterr().err
    rc = main(["kinematics", "--ema", str(tmp_path / "none.mat"), "--write-wav",
               str(tmp_path / "c.wav")])
    assert rc == 2 and not (tmp_path / "c.wav").exists()
