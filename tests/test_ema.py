"""liptorch.sources.ema: the MVIEW .mat and CSV readers on the fixtures of tests/data/ema
(made by tests/data/make_fixtures.py with the real files' layout and quirks)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.io
import soundfile

from liptorch.sources.ema import (ArticulographyError, EMASettings, read_ema, repair_dropouts)
from liptorch.speech.kinematics import token_transcript
from liptorch.speech.textgrid_writer import write_textgrid
from liptorch.speech.transcripts import read_textgrid

DATA = Path(__file__).resolve().parent / "data" / "ema"
BOB, LONG, CSV = DATA / "ema_bob.mat", DATA / "ema_long_dropout.mat", DATA / "ema_tracks.csv"


def _expected_aperture():
    import importlib.util
    spec = importlib.util.spec_from_file_location("make_fixtures", DATA / "make_fixtures.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.aperture(np.arange(60) / 100.0)


def test_mat_token_reads_channels_alignment_and_audio():
    t = read_ema(BOB)
    assert t.rate == 100 and t.n_samples == 60
    assert set(t.sensors) == {"TT", "UL", "LL", "JAW"}
    assert all(v.shape == (60, 3) for v in t.sensors.values())
    assert t.audio_rate == 44100 and t.audio.dtype == np.float32 and len(t.audio) == 26460
    assert t.sentence == "The bob."
    assert [p.label for p in t.phones] == ["", "DH", "AH0", "B", "AA1", "B", ""]   # sp -> ""
    assert [w.label for w in t.words] == ["", "THE", "BOB", ""]
    assert t.phones[3].start_s == pytest.approx(0.20) and t.phones[3].end_s == pytest.approx(0.30)
    assert t.duration_s == pytest.approx(0.60)


def test_short_dropout_is_interpolated_to_the_straight_line():
    t = read_ema(BOB)
    assert t.interpolated == {"LL": 3}
    ap = t.aperture_mm()
    assert np.isfinite(ap).all()
    want = _expected_aperture()
    ok = np.ones(60, bool)
    ok[40:43] = False
    np.testing.assert_allclose(ap[ok], want[ok], atol=1e-4)       # float32 in the file
    # LL (−aperture/2 in y) is a straight line across the dropout, UL is not touched
    line = np.interp(np.arange(40, 43), [39, 43], want[[39, 43]])
    np.testing.assert_allclose(ap[40:43], 0.5 * want[40:43] + 0.5 * line, atol=1e-4)


def test_long_dropout_is_refused_by_name_and_threshold():
    with pytest.raises(ArticulographyError) as e:
        read_ema(LONG)
    msg = str(e.value)
    assert "\n" not in msg and "UL" in msg and "12 samples" in msg and "0.200 s" in msg
    assert "max_dropout_s" in msg
    # a wider threshold interpolates it
    assert read_ema(LONG, EMASettings(max_dropout_s=0.15)).interpolated == {"UL": 12}


def test_long_dropout_in_an_unneeded_sensor_stays_nan():
    x = np.zeros((50, 3))
    x[10:30] = np.nan
    out, n = repair_dropouts(x, "TB", 100.0, 0.05, required=False, source="s")
    assert n == 0 and np.isnan(out[10:30]).all()
    x[35:37] = np.nan
    out, n = repair_dropouts(x, "TB", 100.0, 0.05, required=False, source="s")
    assert n == 2 and np.isfinite(out[35:37]).all()


def test_missing_lip_channel_is_a_one_line_error(tmp_path):
    doc = scipy.io.loadmat(str(BOB), squeeze_me=True, struct_as_record=False)
    ch = doc["bob_token"]
    fields = ch[0]._fieldnames
    arr = np.zeros(len(ch) - 1, dtype=[(f, "O") for f in fields])
    kept = [c for c in ch if c.NAME != "LL"]
    for i, c in enumerate(kept):
        arr[i] = tuple(getattr(c, f) for f in fields)
    p = tmp_path / "no_ll.mat"
    scipy.io.savemat(str(p), {"tok": arr})
    with pytest.raises(ArticulographyError, match=r"expected sensor channels LL, found TT, UL, JAW"):
        read_ema(p)
    arr2 = np.zeros(len(ch) - 1, dtype=[(f, "O") for f in fields])
    for i, c in enumerate([c for c in ch if c.NAME != "AUDIO"]):
        arr2[i] = tuple(getattr(c, f) for f in fields)
    scipy.io.savemat(str(tmp_path / "no_audio.mat"), {"tok": arr2})
    with pytest.raises(ArticulographyError, match="expected an AUDIO channel"):
        read_ema(tmp_path / "no_audio.mat")


def test_csv_reads_the_same_tracks():
    c, m = read_ema(CSV), read_ema(BOB)
    assert c.rate == pytest.approx(100.0) and c.interpolated == {"LL": 3}
    np.testing.assert_allclose(c.aperture_mm(), m.aperture_mm(), atol=1e-3)
    assert c.audio is None and c.phones == ()
    with pytest.raises(Exception, match="needs its TextGrid"):
        token_transcript(c)


@pytest.mark.parametrize("text, match", [
    ("t,UL_x,UL_y,UL_z\n0,1,2,3\n0.01,1,2,3\n", "first column time_s"),
    ("time_s,UL_x,UL_y\n0,1,2\n0.01,1,2\n", "expected columns UL_x, UL_y, UL_z"),
    ("time_s,UL_x,UL_y,UL_z,LL_x,LL_y,LL_z\n0,1,2,3,1,2,3\n0.01,1,2,3,1,2,3\n0.03,1,2,3,1,2,3\n",
     "uniform sampling"),
    ("time_s,UL_x,UL_y,UL_z\n0,1,2,3\n0.01,1,2,3\n", "expected sensor channels LL"),
    ("time_s,UL_x,UL_y,UL_z,LL_x,LL_y,LL_z\n0,1,2,x,1,2,3\n0.01,1,2,3,1,2,3\n", "expected a number"),
])
def test_csv_refusals(tmp_path, text, match):
    p = tmp_path / "t.csv"
    p.write_text(text)
    with pytest.raises(ArticulographyError, match=match):
        read_ema(p)


def test_other_suffix_and_missing_file(tmp_path):
    with pytest.raises(ArticulographyError, match="expected an existing"):
        read_ema(tmp_path / "none.mat")
    (tmp_path / "x.txt").write_text("1")
    with pytest.raises(ArticulographyError, match="suffix"):
        read_ema(tmp_path / "x.txt")


def test_alignment_as_textgrid_and_audio_as_wav(tmp_path):
    t = read_ema(BOB)
    write_textgrid(tmp_path / "bob.TextGrid", t.tiers(), t.duration_s)
    tg = read_textgrid(tmp_path / "bob.TextGrid", "phones")
    assert [p.label for p in tg.phones] == ["", "DH", "AH0", "B", "AA1", "B", ""]
    assert tg.xmax == pytest.approx(0.6)
    assert [p.label for p in read_textgrid(tmp_path / "bob.TextGrid", "words").phones] == [
        "", "THE", "BOB", ""]
    assert [p.label for p in token_transcript(t).phones] == [p.label for p in tg.phones]
    t.write_wav(tmp_path / "bob.wav")
    x, rate = soundfile.read(str(tmp_path / "bob.wav"), dtype="float32")
    assert rate == 44100 and len(x) == 26460
    np.testing.assert_allclose(x, t.audio, atol=1.0 / 32768)
