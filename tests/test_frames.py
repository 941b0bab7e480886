"""Tests of liptorch.motion.sequences: coefficient files, Live Link Face CSV, ARKit -> ICT -> PCA."""
from __future__ import annotations

import logging
from fractions import Fraction

import numpy as np
import pytest
import torch

from conftest import require_ict
from liptorch.errors import FrameInputError
from liptorch.motion.sequences import (
    ARKIT_EXTRA_COLUMNS, ARKIT_NAMES, FrameSequence, fps_from_rate, load_coeffs,
)
from liptorch.motion.arkit import (
    arkit_ict_names, arkit_sequence, arkit_to_coeffs, arkit_to_ict, load_arkit_csv,
)
from liptorch.sources.ict import ICT_EXPRESSION_NAMES
from liptorch.motion.pca import fit_motion
from helpers.postures import one_line_error, toy_postures

P = 4


def write_csv(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(str(v) for v in r) + "\n"
                                                       for r in rows))
    return path


def coeff_rows(t, p=P, seed=0):
    rng = np.random.default_rng(seed)
    return [[f"{ti:.6f}", *(f"{v:.5f}" for v in rng.normal(size=p))] for ti in t]


def expect_error(path, *words, n=P, **kw):
    with pytest.raises(FrameInputError) as e:
        load_coeffs(path, n, **kw)
    return one_line_error(e, *words)


# ------------------------------------------------------------------------------ fps

@pytest.mark.parametrize("rate, want", [
    (24.0, Fraction(24)), (25.00001, Fraction(25)), (29.97003, Fraction(30000, 1001)),
    (30.0, Fraction(30)), (59.94006, Fraction(60000, 1001)), (60.0, Fraction(60)),
    (12.5, Fraction(25, 2)), (47.123, Fraction(47123, 1000)),
])
def test_fps_from_rate(rate, want):
    assert fps_from_rate(rate) == want


# ------------------------------------------------------------------------------ coefficient files

def test_npz_coeffs(tmp_path):
    c = np.random.default_rng(0).normal(size=(50, P)).astype(np.float32)
    np.savez(tmp_path / "a.npz", coeffs=c, fps=25)
    seq = load_coeffs(tmp_path / "a.npz", P)
    assert isinstance(seq, FrameSequence) and seq.fps == 25 and seq.n_frames == 50
    assert seq.coeffs.dtype == np.float32 and seq.time.dtype == np.float64
    np.testing.assert_array_equal(seq.coeffs, c)
    np.testing.assert_allclose(seq.time, np.arange(50) / 25)
    for fps, want in (("30000/1001", Fraction(30000, 1001)), (np.array([60000, 1001]),
                      Fraction(60000, 1001)), (29.97003, Fraction(30000, 1001))):
        np.savez(tmp_path / "b.npz", coeffs=c, fps=fps, time=np.arange(50) / float(want) + 2)
        seq = load_coeffs(tmp_path / "b.npz", P)
        assert seq.fps == want and seq.time[0] == 2.0
    # a time that disagrees with fps (here 10 fps steps) is refused, naming both
    np.savez(tmp_path / "b.npz", coeffs=c, fps=25, time=np.arange(50) * 0.1)
    with pytest.raises(FrameInputError, match=r"time steps of 0.1 s \(10 fps\) disagree with fps 25"):
        load_coeffs(tmp_path / "b.npz", P)
    chunks = list(seq.chunks(16))
    assert [s for s, _ in chunks] == [0, 16, 32, 48] and chunks[-1][1].shape == (2, P)
    # fps argument when the file has none
    np.savez(tmp_path / "c.npz", coeffs=c)
    assert load_coeffs(tmp_path / "c.npz", P, fps=50).fps == 50


@pytest.mark.parametrize("fps, t", [
    (Fraction(25), np.arange(40) / 25),
    (Fraction(30000, 1001), np.arange(40) * 1001 / 30000),
    (Fraction(60), np.round(np.arange(200) / 60, 3)),                  # millisecond times
    (Fraction(30), np.delete(np.arange(41) / 30, [7, 20])),             # dropped frames
    (Fraction(25, 2), np.arange(10) / 12.5),
])
def test_csv_coeffs_fps_inference(tmp_path, fps, t):
    header = ["time"] + [f"c{i}" for i in range(P)]
    rows = coeff_rows(t)
    path = write_csv(tmp_path / "c.csv", header, rows)
    seq = load_coeffs(path, P)
    assert seq.fps == fps
    np.testing.assert_allclose(seq.time, np.array([r[0] for r in rows], float))
    np.testing.assert_allclose(seq.coeffs, np.array([r[1:] for r in rows], float), atol=1e-6)


def test_csv_any_column_order(tmp_path):
    rows = coeff_rows(np.arange(5) / 30)
    header = ["c2", "c0", "time", "c3", "c1"]
    perm = [3, 1, 0, 4, 2]
    path = write_csv(tmp_path / "c.csv", header, [[r[i] for i in perm] for r in rows])
    seq = load_coeffs(path, P)
    np.testing.assert_allclose(seq.coeffs, np.array([r[1:] for r in rows], float), atol=1e-6)


def _csv(tmp_path, header=None, rows=None, name="bad.csv"):
    header = header or ["time"] + [f"c{i}" for i in range(P)]
    rows = coeff_rows(np.arange(6) / 30) if rows is None else rows
    return write_csv(tmp_path / name, header, rows)


def test_csv_nan_and_inf(tmp_path):
    rows = coeff_rows(np.arange(6) / 30)
    rows[3][2] = "nan"
    msg = expect_error(_csv(tmp_path, rows=rows), "frame 3", "c1", "finite")
    assert "line 5" in msg
    rows = coeff_rows(np.arange(6) / 30)
    rows[4][0] = "inf"
    expect_error(_csv(tmp_path, rows=rows), "frame 4", "time", "finite")


def test_csv_wrong_count_and_columns(tmp_path):
    header = ["time"] + [f"c{i}" for i in range(P + 2)]
    path = _csv(tmp_path, header, coeff_rows(np.arange(6) / 30, P + 2))
    expect_error(path, f"expected {P} coefficients", f"got {P + 2}")
    header = ["time", "c0", "c1", "c2", "c3", "jaw", "extra"]
    path = _csv(tmp_path, header, [r + ["1", "2"] for r in coeff_rows(np.arange(6) / 30)])
    expect_error(path, "unknown columns", "'jaw'", "'extra'")
    header = ["time", "c0", "c1", "c2", "c7"]
    expect_error(_csv(tmp_path, header), "c0..c3", "c7")
    header = ["t"] + [f"c{i}" for i in range(P)]
    expect_error(_csv(tmp_path, header), "unknown columns", "'t'")
    header = [f"c{i}" for i in range(P)]
    expect_error(_csv(tmp_path, header, [r[1:] for r in coeff_rows(np.arange(6) / 30)]),
                 "time column")


def test_csv_time_and_empty(tmp_path):
    rows = coeff_rows([0.0, 0.04, 0.08, 0.08, 0.16])
    expect_error(_csv(tmp_path, rows=rows), "time must increase", "frame 3")
    rows = coeff_rows([0.0, 0.04, 0.03])
    expect_error(_csv(tmp_path, rows=rows), "time must increase", "frame 2")
    expect_error(_csv(tmp_path, rows=[]), "empty")
    expect_error(_csv(tmp_path, rows=coeff_rows([0.5])), "fps", "1 frame")
    assert load_coeffs(_csv(tmp_path, rows=coeff_rows([0.5])), P, fps=30).n_frames == 1
    rows = coeff_rows(np.arange(6) / 30)
    rows[2][3] = "abc"
    expect_error(_csv(tmp_path, rows=rows), "line 4", "c2", "'abc'")
    rows = coeff_rows(np.arange(6) / 30)
    rows[1] = rows[1][:-1]
    expect_error(_csv(tmp_path, rows=rows), "line 3", "fields")
    (tmp_path / "empty.csv").write_text("")
    expect_error(tmp_path / "empty.csv", "header")


def test_npz_errors(tmp_path):
    c = np.zeros((5, P), np.float32)

    def npz(**arrays):
        np.savez(tmp_path / "bad.npz", **arrays)
        return tmp_path / "bad.npz"

    bad = c.copy()
    bad[2, 1] = np.nan
    expect_error(npz(coeffs=bad, fps=30), "frame 2", "c1", "finite")
    expect_error(npz(coeffs=np.zeros((5, P + 1)), fps=30), f"expected {P} coefficients",
                 f"got {P + 1}")
    expect_error(npz(coeffs=np.zeros((0, P)), fps=30), "empty")
    expect_error(npz(coeffs=c), "missing key fps")
    expect_error(npz(coeffs=c, fps=30, jaw=c), "unknown keys", "'jaw'")
    expect_error(npz(fps=30), "missing key coeffs")
    expect_error(npz(coeffs=c, fps=30, time=np.array([0, 1, 2, 2, 3.0])),
                 "time must increase", "frame 3")
    expect_error(npz(coeffs=c, fps=30, time=np.arange(4.0)), "time", "5 numbers")
    expect_error(npz(coeffs=c, fps=-2), "fps", "1 to 1000 frames/s", "got -2")
    expect_error(npz(coeffs=c, fps="fast"), "fps", "'fast'")
    expect_error(npz(coeffs=np.zeros(5), fps=30), "coeffs", "shape")
    (tmp_path / "x.txt").write_text("1")
    expect_error(tmp_path / "x.txt", ".npz or .csv")
    expect_error(tmp_path / "missing.npz", "not found")


# ------------------------------------------------------------------------------ ARKit CSV

def arkit_file(path, timecodes, names=ARKIT_NAMES, extras=ARKIT_EXTRA_COLUMNS, seed=0):
    rng = np.random.default_rng(seed)
    w = rng.uniform(0, 1, size=(len(timecodes), len(names))).round(6)
    header = ["Timecode", "BlendShapeCount", *names, *extras]
    rows = [[tc, 61, *(f"{v:.6f}" for v in w[i]), *("0.1" for _ in extras)]
            for i, tc in enumerate(timecodes)]
    write_csv(path, header, rows)
    return w


def test_arkit_csv_with_subframes(tmp_path):
    tcs = ["10:20:30:58.250", "10:20:30:59.500", "10:20:31:00.750", "10:20:31:02.000",
           "10:20:31:02.500"]
    w = arkit_file(tmp_path / "take.csv", tcs)
    weights, names, fps, time = load_arkit_csv(tmp_path / "take.csv")
    assert weights.shape == (5, 52) and weights.dtype == np.float32
    assert names == list(ARKIT_NAMES) and fps == 60
    np.testing.assert_allclose(weights, w, atol=1e-6)
    frames = np.array([58.25, 59.5, 60.75, 62.0, 62.5]) - 58.25
    np.testing.assert_allclose(time, frames / 60, atol=1e-12)
    # a given rate, non-integer: the timecode counts at 30 per second, time at 30000/1001
    tcs30 = ["00:00:01:29", "00:00:02:00.5", "00:00:02:01"]
    arkit_file(tmp_path / "t30.csv", tcs30)
    _, _, fps, time = load_arkit_csv(tmp_path / "t30.csv", fps=Fraction(30000, 1001))
    np.testing.assert_allclose(time, np.array([0, 1.5, 2]) * 1001 / 30000)


def test_arkit_csv_fps_inference_and_order(tmp_path):
    tcs = [f"01:00:0{s}:{f:02d}" for s in range(2) for f in range(0, 25, 3)]  # frames 0..24
    names = list(ARKIT_NAMES[::-1])
    w = arkit_file(tmp_path / "take.csv", tcs, names=names, extras=())
    weights, got_names, fps, time = load_arkit_csv(tmp_path / "take.csv", fps=None)
    assert fps == 25 and got_names == names
    np.testing.assert_allclose(weights, w, atol=1e-6)
    np.testing.assert_allclose(time[-1], 1 + 24 / 25)
    arkit_file(tmp_path / "nowrap.csv", ["01:00:00:01", "01:00:00:02"])
    with pytest.raises(FrameInputError) as e:
        load_arkit_csv(tmp_path / "nowrap.csv", fps=None)
    one_line_error(e, "fps", "never wraps")


def test_arkit_csv_midnight(tmp_path):
    arkit_file(tmp_path / "m.csv", ["23:59:59:59", "00:00:00:00.5", "00:00:00:01"])
    _, _, _, time = load_arkit_csv(tmp_path / "m.csv")
    np.testing.assert_allclose(time, np.array([0, 1.5, 2]) / 60)


def test_arkit_csv_errors(tmp_path):
    def err(path, *words, **kw):
        with pytest.raises(FrameInputError) as e:
            load_arkit_csv(path, **kw)
        return one_line_error(e, str(path), *words)

    p = tmp_path / "a.csv"
    arkit_file(p, ["00:00:00:10", "00:00:00:61"])
    err(p, "line 3", "frame field", "< 60", "61")
    arkit_file(p, ["00:00:00:10", "00:00:00:09"])
    err(p, "time must increase", "frame 1")
    arkit_file(p, ["00:00:00:10", "0:0:0"])
    err(p, "line 3", "HH:MM:SS:FF", "'0:0:0'")
    arkit_file(p, ["00:00:00:10"], names=ARKIT_NAMES[:-1])
    err(p, "missing", "TongueOut")
    arkit_file(p, ["00:00:00:10"], extras=("HeadYaw", "Mood"))
    err(p, "unknown columns", "'Mood'")
    write_csv(p, ["Timecode", "BlendShapeCount", *ARKIT_NAMES], [])
    err(p, "empty")
    w = arkit_file(p, ["00:00:00:10", "00:00:00:11"])
    text = p.read_text().splitlines()
    cells = text[2].split(",")
    cells[2 + ARKIT_NAMES.index("JawOpen")] = "nan"
    text[2] = ",".join(cells)
    p.write_text("\n".join(text) + "\n")
    err(p, "frame 1", "JawOpen", "finite")
    write_csv(p, ["Time", *ARKIT_NAMES], [])
    err(p, "Timecode")
    assert w.shape == (2, 52)


# ------------------------------------------------------------------------------ ARKit -> ICT

def test_arkit_name_mapping():
    ict = ICT_EXPRESSION_NAMES
    assert arkit_ict_names("JawOpen", ict) == ["jawOpen"]
    assert arkit_ict_names("MouthSmileLeft", ict) == ["mouthSmile_L"]
    assert arkit_ict_names("MouthPressRight", ict) == ["mouthPress_R"]
    assert arkit_ict_names("EyeBlinkLeft", ict) == ["eyeBlink_L"]
    assert arkit_ict_names("MouthLeft", ict) == ["mouthLeft"]
    assert arkit_ict_names("JawRight", ict) == ["jawRight"]
    assert arkit_ict_names("BrowInnerUp", ict) == ["browInnerUp_L", "browInnerUp_R"]
    assert arkit_ict_names("CheekPuff", ict) == ["cheekPuff_L", "cheekPuff_R"]
    assert arkit_ict_names("TongueOut", ict) == []
    assert arkit_ict_names("mouthShrugUpper", ict) == ["mouthShrugUpper"]
    covered = {n for a in ARKIT_NAMES for n in arkit_ict_names(a, ict)}
    assert covered == set(ict)  # every ICT expression is driven by Live Link


def test_arkit_to_ict(caplog):
    names = ["MouthSmileLeft", "JawOpen", "TongueOut", "BrowInnerUp"]
    w = np.array([[0.5, 0.2, 0.9, 0.3], [0.1, 0.0, 0.0, 0.7]], np.float32)
    with caplog.at_level(logging.INFO, logger="liptorch.motion.arkit"):
        out = arkit_to_ict(w, names)
    assert len([r for r in caplog.records if "TongueOut" in r.getMessage()]) == 1
    ict = list(ICT_EXPRESSION_NAMES)
    assert out.shape == (2, len(ict)) and out.dtype == np.float32
    assert out[0, ict.index("mouthSmile_L")] == 0.5 and out[0, ict.index("mouthSmile_R")] == 0
    assert out[0, ict.index("jawOpen")] == pytest.approx(0.2)
    assert out[1, ict.index("browInnerUp_L")] == out[1, ict.index("browInnerUp_R")] == \
        pytest.approx(0.7)
    assert out.sum() == pytest.approx(w.sum() - 0.9 + 0.3 + 0.7)
    t = arkit_to_ict(torch.from_numpy(w).double(), names, ict)
    assert t.dtype == torch.float64
    np.testing.assert_allclose(t.numpy(), out)
    with pytest.raises(FrameInputError) as e:
        arkit_to_ict(w[:, :3], names)
    one_line_error(e, "weights", "(T, 4)")


@pytest.fixture(scope="module")
def ict_model():
    from liptorch.sources.ict import ICTModel

    return ICTModel.from_npz(require_ict())


def test_ict_left_is_speakers_left(ict_model):
    """Live Link "Left" = the subject's left = ICT _L = +x (the ICT convention)."""
    m = ict_model
    # (eyeBlink, checked here on the whole head, is not in the mouth-only test data;
    # mouthUpperUp is its fifth left/right pair)
    for base in ("mouthSmile", "mouthPress", "mouthStretch", "mouthLowerDown", "mouthUpperUp"):
        for side, sign in (("_L", 1), ("_R", -1)):
            d = np.linalg.norm(m.expression_modes[m.expression_names.index(base + side)], axis=1)
            moved = np.argsort(d)[-100:]
            assert sign * m.neutral[moved, 0].mean() > 0.5, (base, side)


@pytest.fixture(scope="module")
def ict_motion(ict_model):
    from liptorch.motion.postures import ict_postures

    return fit_motion(ict_postures(ict_model, 3, 24), components=12)


def test_arkit_to_coeffs_equals_projection(ict_motion):
    m = ict_motion
    rng = np.random.default_rng(4)
    e = torch.from_numpy(rng.uniform(0, 0.5, size=(6, len(m.expression_names)))).float()
    c = arkit_to_coeffs(m, e)
    assert c.shape == (6, 12) and c.dtype == torch.float32
    faces = m.neutral.double() + torch.einsum("te,evc->tvc", e.double(),
                                              m.expression_modes.double())
    torch.testing.assert_close(c.double(), m.project(faces), atol=1e-3, rtol=1e-4)
    # chunked over T gives the same
    torch.testing.assert_close(torch.cat([arkit_to_coeffs(m, e[i:i + 4]) for i in (0, 4)]), c)
    with pytest.raises(FrameInputError) as err:
        arkit_to_coeffs(m, e[:, :10])
    one_line_error(err, "weights_ict", f"(T, {len(m.expression_names)})")


def test_arkit_to_coeffs_needs_modes():
    m = fit_motion(toy_postures(n=6, extras=False), components=3)
    with pytest.raises(FrameInputError) as e:
        arkit_to_coeffs(m, np.zeros((2, 0)))
    one_line_error(e, "expression modes")


def test_arkit_sequence(tmp_path, ict_motion):
    tcs = [f"00:00:00:{f:02d}.500" for f in range(10)]
    arkit_file(tmp_path / "take.csv", tcs)
    seq = arkit_sequence(ict_motion, tmp_path / "take.csv")
    assert seq.coeffs.shape == (10, 12) and seq.coeffs.dtype == np.float32 and seq.fps == 60
    np.testing.assert_allclose(seq.time, np.arange(10) / 60)
