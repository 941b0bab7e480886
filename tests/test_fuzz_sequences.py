"""Malformed input to the sequence and media commands (postures, motion, animate, render,
stimuli): every case exits with status 2 and exactly one ``error: `` line on stderr, no
traceback, nothing new in the output folder (no temporaries either) and an existing output
untouched.  Table-driven over the classes of the fuzz of issue 9 (files that are not what they
claim, units and time-unit mistakes, absurd values, frame rates, outputs that cannot be
written, sizes that would exhaust memory); then the inputs that are valid although they used to
be refused (BOM / UTF-16 text, 29.97 fps), a bad stimulus row that fails alone, and signals.

Tiny inputs: an ICT speaker with default (unfitted) lip parameters, 12 postures, 4 components,
6 frames, videos of 32x24 pixels.
"""
from __future__ import annotations

import json

import io
import os
import signal
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from liptorch.cli import main
from liptorch.motion.sequences import ARKIT_NAMES

from conftest import ROOT, require_ict
from helpers.fuzz_rig import FPS, P, T, npz_arrays as _arrays, rewrite, rig, write_npz as _npz  # noqa: F401  (rig: the module fixture)

SENTINEL = b"an older output that must survive\n"


# ------------------------------------------------------------------------------------ inputs

def _header_only(shape, dtype="<f4") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False,
                                               "shape": shape})
    return buf.getvalue()


def broken_npz(good: Path, out: Path, how: str, key: str) -> Path:
    """``good`` broken ``how``: random, truncated, crc, object, claim (a header of 10^11
    elements for ``key``), empty."""
    data = good.read_bytes()
    if how == "random":
        out.write_bytes(np.random.default_rng(len(str(out))).bytes(5000))
    elif how == "empty":
        out.write_bytes(b"")
    elif how == "truncated":
        out.write_bytes(data[: len(data) * 2 // 3])
    elif how == "crc":
        info = zipfile.ZipFile(good).getinfo(f"{key}.npy")
        start = info.header_offset + 30 + len(info.filename) + len(info.extra)
        b = bytearray(data)
        b[start + info.file_size // 2] ^= 0x5A
        out.write_bytes(bytes(b))
    elif how == "object":
        a = _arrays(good)
        a[key] = np.array([{"x": 1}] * 3, dtype=object)
        np.savez(open(out, "wb"), **a)  # noqa: SIM115  (pickled on purpose)
    elif how == "claim":
        with zipfile.ZipFile(good) as src, zipfile.ZipFile(out, "w") as dst:
            for info in src.infolist():
                body = (_header_only((10 ** 11 // 12, 4, 3)) + b"\0" * 256
                        if info.filename == f"{key}.npy" else src.read(info))
                dst.writestr(info.filename, body)
    else:  # pragma: no cover
        raise ValueError(how)
    return out


def coeff_csv(path: Path, time, coeffs, encoding="utf-8", bom=False) -> Path:
    lines = ["time," + ",".join(f"c{i}" for i in range(coeffs.shape[1]))]
    lines += [f"{float(t)!r}," + ",".join(f"{v:.6g}" for v in row) for t, row in zip(time, coeffs)]
    text = "\n".join(lines) + "\n"
    raw = text.encode(encoding)
    if bom:
        raw = {"utf-8": b"\xef\xbb\xbf", "utf-16-le": b"\xff\xfe"}[encoding] + raw
    path.write_bytes(raw)
    return path


def arkit_csv(path: Path, weights: np.ndarray, bom=False) -> Path:
    rows = [f"00:00:01:{k:02d}.000,52," + ",".join(f"{v:.6g}" for v in w)
            for k, w in enumerate(weights)]
    text = "Timecode,BlendShapeCount," + ",".join(ARKIT_NAMES) + "\n" + "\n".join(rows) + "\n"
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return path


def wav_header(path: Path, channels: int, rate: int, n_bytes: int = 64) -> Path:
    """A PCM WAV whose header says ``channels`` and ``rate`` (0 channels: an impossible file)."""
    block = max(channels, 1) * 2
    fmt = struct.pack("<HHIIHH", 1, channels, rate, rate * block, block, 16)
    body = b"fmt " + struct.pack("<I", 16) + fmt + b"data" + struct.pack("<I", n_bytes) \
        + b"\0" * n_bytes
    path.write_bytes(b"RIFF" + struct.pack("<I", 4 + len(body)) + b"WAVE" + body)
    return path


# ------------------------------------------------------------------------------------ oracle

def _listing(folder: Path) -> dict[str, bytes | None]:
    out = {}
    for p in sorted(folder.rglob("*")):
        out[str(p.relative_to(folder))] = p.read_bytes() if p.is_file() else None
    return out


def expect_refused(argv, capsys, out_dir: Path, *words):
    """Exit 2, one ``error:`` line containing ``words``, no traceback, ``out_dir`` unchanged
    (no new file, no temporary, every existing file's bytes as before)."""
    before = _listing(out_dir)
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    cap = capsys.readouterr()
    err = cap.err.splitlines()
    assert rc == 2, (rc, cap.err, argv)
    assert len(err) == 1 and err[0].startswith("error: "), cap.err
    assert "Traceback" not in cap.err + cap.out
    for w in words:
        assert w in err[0], (w, err[0])
    assert _listing(out_dir) == before, argv
    return err[0]


@pytest.fixture
def out(tmp_path):
    """The output folder, holding an older output of every kind (which must survive)."""
    o = tmp_path / "out"
    o.mkdir()
    for name in ("p.npz", "m.npz", "f.npz", "v.mp4", "r.json"):
        (o / name).write_bytes(SENTINEL)
    (o / "adir").mkdir()
    (o / "afile").write_bytes(SENTINEL)
    return o


# ------------------------------------------------------------------------------------ postures

def test_postures_refused(rig, out, capsys, tmp_path):
    ict = require_ict()
    base = ["postures", "--ict-npz", ict, "--count", "3"]
    expect_refused(base + ["-o", out / "adir"], capsys, out, "existing folder")
    expect_refused(base + ["-o", out / "fr.dat"], capsys, out, ".npz", "fr.dat")
    expect_refused(base + ["-o", out / "afile" / "p.npz"], capsys, out, "to be a folder")
    expect_refused(base + ["-o", out / ("x" * 260 + ".npz")], capsys, out, "255 bytes")
    expect_refused(["postures", "--ict-npz", ict, "--count", "1000000", "-o", out / "p.npz"],
                   capsys, out, "--count", "at most", "1000000")
    expect_refused(["postures", "--ict-npz", ict, "--count", "zero", "-o", out / "p.npz"],
                   capsys, out, "--count")


# ------------------------------------------------------------------------------------ motion

@pytest.mark.parametrize("how", ["random", "empty", "truncated", "crc", "object", "claim",
                                 "metres", "scaled", "nan", "directory"])
def test_motion_refuses_bad_postures(rig, out, capsys, tmp_path, how):
    good = rig["dir"] / "postures.npz"
    bad = tmp_path / "bad.npz"
    if how == "metres":
        rewrite(good, bad, verts=lambda v: v / 1000)
    elif how == "scaled":
        rewrite(good, bad, verts=lambda v: v * np.float32(1e30))
    elif how == "nan":
        rewrite(good, bad, verts=lambda v: np.where(np.arange(v.size).reshape(v.shape) == 7,
                                                    np.nan, v).astype(np.float32))
    elif how == "directory":
        bad.mkdir()
    else:
        broken_npz(good, bad, how, "verts")
    words = {"metres": ("mouth", "mm"), "scaled": ("mouth",), "object": ("pickle",),
             "claim": ("limit",), "crc": ("CRC",), "nan": ("finite",)}.get(how, ())
    expect_refused(["motion", bad, "--components", "3", "-o", out / "m.npz"], capsys, out,
                   str(bad), *words)


def test_motion_refused_outputs_and_args(rig, out, capsys):
    good = rig["dir"] / "postures.npz"
    for o, words in ((out / "adir", ("existing folder",)), (out / "m.dat", (".npz",)),
                     (out / "afile" / "m.npz", ("to be a folder",))):
        expect_refused(["motion", good, "-o", o], capsys, out, *words)
    expect_refused(["motion", good, "--components", "0", "-o", out / "m.npz"], capsys, out,
                   "components")
    expect_refused(["motion", good, "--components", "1e3", "-o", out / "m.npz"], capsys, out,
                   "--components")


# ------------------------------------------------------------------------------------ animate

def _animate(rig, *args, speaker="speaker.pt", motion="motion.npz"):
    d = rig["dir"]
    return ["animate", d / speaker, d / motion, *args]


def coeff_cases(rig, tmp_path):
    c = rig["coeffs"]
    t = np.arange(T) / FPS
    big = c.copy()
    big[3, 2] = 1e30
    huge = c.copy()
    huge[1, 0] = 3e38
    near = c.copy()
    near[2, 1] = 101 * rig["sd"][1]  # probe of COEFF_MAX_SIGMA: just beyond 100 sigma
    many = tmp_path / "many.npz"
    with zipfile.ZipFile(many, "w") as z:
        z.writestr("coeffs.npy", _header_only((10_000_000, P)) + b"\0" * 64)
        z.writestr("fps.npy", _npy(np.array(25)))
    long_csv = tmp_path / "long.csv"
    n_long = 100_001
    long_csv.write_text("time," + ",".join(f"c{i}" for i in range(P)) + "\n" + "".join(
        f"{k / 25},0,0,0,0\n" for k in range(n_long)))
    return {
        "ms_time": (coeff_csv(tmp_path / "ms.csv", t * 1000, c), ("milliseconds",)),
        "frame_numbers": (coeff_csv(tmp_path / "fn.csv", np.arange(T, dtype=float), c),
                          ("frame numbers",)),
        "frame_numbers_from_1_dropped": (coeff_csv(tmp_path / "fd.csv", np.array(
            [1, 2, 3, 5, 6, 7], dtype=float), c), ("frame numbers",)),
        "npz_time_disagrees": (_npz(tmp_path / "td.npz", coeffs=c, fps=np.array(FPS),
                                    time=np.arange(T) / 30), ("disagree", "fps 25")),
        "npz_time_ms": (_npz(tmp_path / "tm.npz", coeffs=c, fps=np.array(FPS),
                             time=np.arange(T) * 40.0), ("disagree", "milliseconds")),
        "fps_1e-9": (_npz(tmp_path / "f9.npz", coeffs=c, fps=np.array(1e-9)), ("1e-09",)),
        "fps_nan": (_npz(tmp_path / "fn.npz", coeffs=c, fps=np.array(np.nan)), ("nan",)),
        "fps_text": (_npz(tmp_path / "ft.npz", coeffs=c, fps=np.array("fast")), ("fast",)),
        "fps_negative": (_npz(tmp_path / "fneg.npz", coeffs=c, fps=np.array(-25)), ("-25",)),
        "fps_0.001": (_npz(tmp_path / "f0.npz", coeffs=c, fps=np.array(0.001)), ("0.001",)),
        "coeff_1e30": (_npz(tmp_path / "b30.npz", coeffs=big, fps=np.array(FPS)),
                       ("frame 3", "c2", "standard deviations")),
        "coeff_3e38": (_npz(tmp_path / "b38.npz", coeffs=huge, fps=np.array(FPS)),
                       ("frame 1", "c0")),
        "coeff_101_sigma": (_npz(tmp_path / "b101.npz", coeffs=near, fps=np.array(FPS)),
                            ("frame 2", "c1")),
        "random_csv": (tmp_path / "r.csv", ()),
        "empty_csv": (tmp_path / "e.csv", ("empty",)),
        "binary_csv": (tmp_path / "nul.csv", ()),
        "random_npz": (broken_npz(rig["dir"] / "seq.npz", tmp_path / "rn.npz", "random",
                                  "coeffs"), ()),
        "object_npz": (broken_npz(rig["dir"] / "seq.npz", tmp_path / "on.npz", "object",
                                  "coeffs"), ("pickle",)),
        "10M_rows_npz": (many, ("10000000",)),  # a header that its member does not hold
        "100001_rows_npz": (_npz(tmp_path / "lr.npz", coeffs=np.zeros((100_001, P), np.float32),
                                 fps=np.array(FPS)), ("100001", "limit")),
        "100001_rows_csv": (long_csv, ("100000", "limit")),
    }


def _npy(a) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, a)
    return buf.getvalue()


def test_animate_refuses_bad_coefficients(rig, out, capsys, tmp_path):
    cases = coeff_cases(rig, tmp_path)
    rng = np.random.default_rng(9)
    (tmp_path / "r.csv").write_bytes(rng.bytes(3000))
    (tmp_path / "e.csv").write_bytes(b"")
    (tmp_path / "nul.csv").write_bytes(b"time,c0,c1,c2,c3\n0,0\x00,0,0,0\n")
    for name, (path, words) in cases.items():
        msg = expect_refused(_animate(rig, "--coeffs", path, "-o", out / "f.npz"), capsys, out,
                             *words)
        assert str(path) in msg, (name, msg)


def test_animate_refuses_bad_arkit(rig, out, capsys, tmp_path):
    w = np.zeros((T, 52))
    for name, (value, word) in {"1e6": (1e6, "1e+06"), "-50": (-50.0, "-50"),
                                "1.2": (1.2, "1.2")}.items():  # 1.2: probe of ARKIT_TOL
        bad = w.copy()
        bad[2, ARKIT_NAMES.index("JawOpen")] = value
        path = arkit_csv(tmp_path / f"ark{name}.csv", bad)
        expect_refused(_animate(rig, "--arkit", path, "-o", out / "f.npz"), capsys, out,
                       "JawOpen", "frame 2", word)
    good = arkit_csv(tmp_path / "ok.csv", w)
    for fps in ("0", "1e-9", "nan", "2000", "abc"):
        expect_refused(_animate(rig, "--arkit", good, "--arkit-fps", fps, "-o", out / "f.npz"),
                       capsys, out, "--arkit-fps")


def test_animate_refuses_mismatched_models_and_outputs(rig, out, capsys, tmp_path):
    seq = rig["dir"] / "seq.npz"
    msg = expect_refused(_animate(rig, "--coeffs", seq, "-o", out / "f.npz",
                                  speaker="synthetic.pt"), capsys, out, "topology")
    assert "99/85/41/35" in msg and "41/41/41/41" in msg  # both counts named (smooth outer contours)
    metres = rewrite(rig["dir"] / "motion.npz", tmp_path / "mm.npz", mean=lambda m: m / 1000)
    expect_refused(["animate", rig["dir"] / "speaker.pt", metres, "--coeffs", seq, "-o",
                    out / "f.npz"], capsys, out, "mouth", "mm")
    var = rewrite(rig["dir"] / "motion.npz", tmp_path / "mv.npz",
                  explained_variance=lambda v: v * 1e30)
    expect_refused(["animate", rig["dir"] / "speaker.pt", var, "--coeffs", seq, "-o",
                    out / "f.npz"], capsys, out, "explained_variance")
    for args, words in (
            (["-o", out / "adir"], ("existing folder",)),
            (["-o", out / "fr.dat"], (".npz", "fr.dat")),
            (["-o", out / "frames"], (".npz",)),
            (["-o", out / "f.npz", "--report", out / "adir"], ("--report", "existing folder")),
            (["-o", out / "f.npz", "--report", out / "f.npz"], ("--report",)),
            (["-o", out / "afile" / "f.npz"], ("to be a folder",)),
            (["-o", out / "f.npz", "--chunk", "0"], ("--chunk",)),
            (["-o", out / "f.npz", "--chunk", "10000000000"], ("--chunk",)),
    ):
        expect_refused(_animate(rig, "--coeffs", seq, *args), capsys, out, *words)
    expect_refused(_animate(rig, "--coeffs", rig["dir"] / "missing.npz", "-o", out / "f.npz"),
                   capsys, out, "not found")


def test_long_output_names_that_fit_are_written(rig, tmp_path, capsys):
    """A 251-byte output name fits the file system (255 bytes) although NAME.npz does not."""
    o = tmp_path / ("f" * 247 + ".npz")
    assert main([str(a) for a in _animate(rig, "--coeffs", rig["dir"] / "seq.npz", "-o", o)]) == 0
    assert o.is_file() and sorted(p.name for p in tmp_path.iterdir()) == [o.name]


def test_text_with_bom_or_utf16_is_accepted(rig, tmp_path, capsys):
    c = rig["coeffs"]
    t = np.arange(T) / FPS
    for enc in ("utf-8", "utf-16-le"):
        path = coeff_csv(tmp_path / f"{enc}.csv", t, c, enc, bom=True)
        assert main([str(a) for a in _animate(rig, "--coeffs", path, "-o",
                                              tmp_path / f"{enc}.npz")]) == 0, capsys.readouterr()
    path = arkit_csv(tmp_path / "bom.csv", np.zeros((T, 52)), bom=True)
    assert main([str(a) for a in _animate(rig, "--arkit", path, "-o",
                                          tmp_path / "ark.npz")]) == 0, capsys.readouterr()


# ------------------------------------------------------------------------------------ render

@pytest.mark.parametrize("how", ["random", "truncated", "crc", "object", "claim", "fps_0.001",
                                 "fps_2000", "time_disagrees", "time_ms"])
def test_render_refuses_bad_frames(rig, out, capsys, tmp_path, how):
    good = rig["dir"] / "frames.npz"
    bad = tmp_path / "bad.npz"
    if how == "fps_0.001":
        rewrite(good, bad, fps=np.array([1, 1000]), time=np.arange(T) * 1000.0)
    elif how == "fps_2000":
        rewrite(good, bad, fps=np.array([2000, 1]), time=np.arange(T) / 2000)
    elif how == "time_disagrees":
        rewrite(good, bad, time=np.arange(T) / 60)
    elif how == "time_ms":
        rewrite(good, bad, time=np.arange(T) * 40.0)
    else:
        broken_npz(good, bad, how, "lips")
    words = {"fps_0.001": ("fps", "1/1000"), "fps_2000": ("2000",),
             "time_disagrees": ("disagree",), "time_ms": ("milliseconds",),
             "claim": ("limit",)}.get(how, ())
    expect_refused(["render", bad, "-o", out / "v.mp4", "--size", "32x24", "--audio",
                    rig["dir"] / "a.wav"], capsys, out, str(bad), *words)


@pytest.mark.slow
def test_render_refuses_bad_arguments(rig, out, capsys, tmp_path):
    f = rig["dir"] / "frames.npz"
    wavs = {
        "1hz": wav_header(tmp_path / "1hz.wav", 1, 1),
        "0ch": wav_header(tmp_path / "0ch.wav", 0, 16000),
        "random": tmp_path / "random.wav",
        "empty": tmp_path / "empty.wav",
    }
    wavs["random"].write_bytes(np.random.default_rng(1).bytes(4000))
    wavs["empty"].write_bytes(b"")
    base = ["render", f, "--size", "32x24"]
    for fps, shown in (("1e-9", "1e-9"), ("0", "0"), ("nan", "nan"), ("-30", "-30"),
                       ("1001", "1001"), ("abc", "abc"), ("30/0", "30/0"), ("inf", "inf")):
        expect_refused(base + ["-o", out / "v.mp4", "--fps", fps], capsys, out, "--fps", shown)
    for ms in ("1e308", "nan", "-inf", "3600001"):
        expect_refused(base + ["-o", out / "v.mp4", "--audio", rig["dir"] / "a.wav",
                               "--audio-offset-ms", ms], capsys, out, "--audio-offset-ms")
    expect_refused(base + ["-o", out / "v.mp4", "--audio", rig["dir"] / "a.wav",
                           "--audio-offset-ms", "240"], capsys, out, "after the end")
    for name, wav in wavs.items():
        expect_refused(base + ["-o", out / "v.mp4", "--audio", wav], capsys, out, "audio")
    expect_refused(base + ["-o", out / "v.mp4", "--audio", tmp_path / "none.wav"], capsys, out,
                   "--audio")
    for args, words in (
            (["-o", out / "adir"], ("existing folder",)),
            (["-o", out / "v.avi"], (".mp4",)),
            (["-o", out / "v.mp4", "--png-dir", out / "afile"], ("--png-dir", "file")),
            (["-o", out / "new.mp4", "--png-dir", out / "new.mp4"], ("--png-dir", "another")),
            (["-o", out / "afile" / "v.mp4"], ("to be a folder",)),
            (["-o", out / ("v" * 260 + ".mp4")], ("255 bytes",)),
            (["-o", out / "v.mp4", "--size", "33x24"], ("even",)),
            (["-o", out / "v.mp4", "--size", "0x0"], ("width",)),
            (["-o", out / "v.mp4", "--size", "big"], ("--size",)),
            ([], ("output",)),
    ):
        expect_refused(base + args, capsys, out, *words)


def test_render_truncated_wav_warns_and_pads(rig, tmp_path, capsys, caplog, gl):
    """A WAV cut off mid-data (its header declares 1 s, the file holds 0.1 s): rendered with
    one warning line naming the truncation, the missing samples padded with silence (the
    documented padding; the video itself is the same as with the complete file's first 0.1 s).
    Probe: without the check the run is silent (no warning line)."""
    import soundfile

    from liptorch.video.audio import wav_declared_frames

    full = tmp_path / "full.wav"
    soundfile.write(full, np.full(16000, 0.25, np.float32), 16000, subtype="PCM_16")
    cut = tmp_path / "cut.wav"
    cut.write_bytes(full.read_bytes()[:44 + 2 * 1600])
    assert wav_declared_frames(cut) == (16000, 1600) and wav_declared_frames(full) == (16000, 16000)
    o = tmp_path / "v.mp4"
    assert main(["render", str(rig["dir"] / "frames.npz"), "-o", str(o), "--size", "32x24",
                 "--audio", str(cut)]) == 0
    assert not capsys.readouterr().err.strip()  # no error; the warning is logged (one line)
    warned = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warned) == 1 and "is truncated" in warned[0] and "padded with silence" in warned[0]
    assert "\n" not in warned[0] and o.is_file()


def test_render_2997_fps_is_ntsc(rig, tmp_path, capsys, gl):
    from fractions import Fraction

    from liptorch.video.probing import probe

    from liptorch.render.backend import backend_info

    o = tmp_path / "x.mp4"
    assert main(["render", str(rig["dir"] / "frames.npz"), "--fps", "29.97", "-o", str(o),
                 "--size", "32x24", "--no-antialias", "--report", str(tmp_path / "r.json")]) == 0, \
        capsys.readouterr()
    info = probe(o)
    assert info["fps"] == Fraction(30000, 1001) and info["frames"] == round(T * 29.97 / FPS)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "x.mp4"]  # no temporaries left
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["fps"] == "30000/1001" and rep["frames"] == info["frames"]
    gl_info = backend_info()
    assert rep["gl"]["renderer"] == gl_info.renderer and rep["gl"]["backend"] == gl
    assert rep["gl"]["device"] == ("software" if gl_info.software else "gpu")
    assert gl_info.renderer in capsys.readouterr().out


# ------------------------------------------------------------------------------------ stimuli

def _manifest(path: Path, rows, encoding="utf-8") -> Path:
    lines = ["name,frames,speaker,motion,coeffs,audio,condition,camera"] + [",".join(r)
                                                                          for r in rows]
    path.write_bytes(("\n".join(lines) + "\n").encode(encoding))
    return path


def test_stimuli_refused_runs(rig, out, capsys, tmp_path):
    f = str(rig["dir"] / "frames.npz")
    m = _manifest(tmp_path / "m.csv", [["a", f, "", "", "", "", "video-only", ""]])
    expect_refused(["stimuli", m, "-o", out / "afile"], capsys, out, "file")
    expect_refused(["stimuli", m, "-o", out / "afile" / "sub"], capsys, out, "to be a folder")
    expect_refused(["stimuli", m, "-o", out, "--fps", "1e-9"], capsys, out, "--fps", "1e-9")
    (tmp_path / "rnd.csv").write_bytes(np.random.default_rng(3).bytes(2000))
    expect_refused(["stimuli", tmp_path / "rnd.csv", "-o", out], capsys, out, "manifest")
    (tmp_path / "empty.csv").write_bytes(b"")
    expect_refused(["stimuli", tmp_path / "empty.csv", "-o", out], capsys, out, "empty")
    idx = tmp_path / "withindex"
    (idx / "index.csv").mkdir(parents=True)
    expect_refused(["stimuli", m, "-o", idx], capsys, idx, "index.csv")


@pytest.mark.slow
def test_stimuli_bad_rows_fail_alone(rig, tmp_path, capsys, gl):
    """A 300-character name (too long for the file system) and a name whose .mp4 is a directory
    fail alone, with their reasons in index.csv; the rows after them are made, a 250-character
    name among them (its temporary must fit too).  UTF-16 manifests are read."""
    import csv

    f = str(rig["dir"] / "frames.npz")
    o = tmp_path / "o"
    (o / "clash.mp4").mkdir(parents=True)
    long, n250 = "n" * 300, "k" * 250
    m = _manifest(tmp_path / "m.csv", [[long, f, "", "", "", "", "video-only", ""],
                                       ["clash", f, "", "", "", "", "video-only", ""],
                                       [n250, f, "", "", "", "", "video-only", ""],
                                       ["good", f, "", "", "", "", "video-only", ""]],
                  encoding="utf-16")
    rc = main(["stimuli", str(m), "-o", str(o), "--size", "32x24"])
    cap = capsys.readouterr()
    err = cap.err.splitlines()
    assert rc == 2 and len(err) == 1 and " of 4 rows failed" in err[0], cap.err
    with open(o / "index.csv", newline="") as fh:
        idx = {r["name"]: r for r in csv.DictReader(fh)}
    assert list(idx) == [long, "clash", n250, "good"]
    assert idx[long]["status"] == "error" and "255 bytes" in idx[long]["error"]
    assert idx["clash"]["status"] == "error" and "existing folder" in idx["clash"]["error"]
    for name in (n250, "good"):  # 250 characters (254 bytes with .mp4) fit the file system
        assert idx[name]["status"] == "ok" and (o / f"{name}.mp4").is_file()
    assert not [p.name for p in o.iterdir() if ".tmp-" in p.name]


# ------------------------------------------------------------------------------------ signals

def _spawn(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-m", "liptorch.cli", *map(str, args)], cwd=cwd,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_temp(folder: Path, proc, timeout=60.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if any(".tmp-" in p.name for p in folder.iterdir()):
            return
        if proc.poll() is not None:
            pytest.fail(f"finished before the signal: {proc.communicate()}")
        time.sleep(0.02)
    proc.kill()
    pytest.fail("no temporary appeared")


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130),
                                       (signal.SIGKILL, -9)])
def test_render_signals_leave_no_finished_file(rig, tmp_path, gl, sig, code):
    o = tmp_path / "v"
    o.mkdir()
    # 6 frames shown at 1000 fps: 240 video frames, long enough to be interrupted
    proc = _spawn(["render", rig["dir"] / "frames.npz", "-o", o / "out.mp4", "--size", "32x24",
                   "--fps", "1000", "--png-dir", o / "png"], tmp_path)
    _wait_for_temp(o, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert not list(o.glob("*.mp4")) and not (o / "png").exists()
    if sig == signal.SIGKILL:  # its temporaries stay (hidden, no .mp4 suffix) until the next run
        assert all(".tmp-" in p.name and p.name.startswith(".") for p in o.iterdir())
        again = _spawn(["render", rig["dir"] / "frames.npz", "-o", o / "out.mp4", "--size",
                        "32x24", "--png-dir", o / "png", "--no-antialias"], tmp_path)
        assert again.wait(timeout=120) == 0, again.communicate()  # a new run sweeps them
        assert sorted(p.name for p in o.iterdir()) == ["out.mp4", "png"]
    else:
        lines = err.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err
        assert list(o.iterdir()) == []


@pytest.mark.slow
def test_animate_sigterm_leaves_no_output(rig, tmp_path):
    """SIGTERM while animating (the PyTorch path frame by frame, so it takes a while): 143, one
    line, no frames file and no temporary."""
    n = 4000
    c = np.repeat(rig["coeffs"][:1], n, axis=0)
    _npz(tmp_path / "long.npz", coeffs=c, fps=np.array(FPS))
    o = tmp_path / "o"
    o.mkdir()
    log = tmp_path / "err.txt"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with open(log, "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "liptorch.cli", "-v", "animate", str(rig["dir"] / "speaker.pt"),
             str(rig["dir"] / "motion.npz"), "--coeffs", str(tmp_path / "long.npz"), "-o",
             str(o / "f.npz"), "--report", str(o / "r.json"), "--backend", "torch", "--chunk", "1"],
            cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=err)
        t0 = time.monotonic()
        while "read " not in log.read_text() and time.monotonic() - t0 < 60:
            assert proc.poll() is None, log.read_text()
            time.sleep(0.02)  # a poll of the log, not a wait for time: SIGTERM once it was read
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    lines = [ln for ln in log.read_text().splitlines() if not ln.startswith("INFO ")]
    assert proc.returncode == 143, log.read_text()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in log.read_text()
    assert list(o.iterdir()) == []


def _spawn_logged(args, cwd, log_path: Path):
    """``liptorch -v ARGS`` with stderr into ``log_path`` (read while it runs)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with open(log_path, "w") as err:
        return subprocess.Popen([sys.executable, "-m", "liptorch.cli", "-v", *map(str, args)],
                                cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=err)


def _wait_for_line(log_path: Path, text: str, proc, timeout=240.0) -> None:
    """Until the product reports ``text`` (an INFO line of ``liptorch -v``): an event, polled,
    never a guess of how long something takes."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if text in log_path.read_text():
            return
        if proc.poll() is not None:
            pytest.fail(f"finished before {text!r}: {log_path.read_text()[-2000:]}")
        time.sleep(0.01)
    proc.kill()
    pytest.fail(f"{text!r} never reported: {log_path.read_text()[-2000:]}")


#: where SIGINT is sent: right after the product reports these points (the run docstring of
#: liptorch.stimuli.run lists them); the signal then lands anywhere shortly after
SIGINT_POINTS = ["started: ", "row a: rendering", "row a: made, index rewritten",
                 "row b: rendering", "row c: made, index rewritten"]


@pytest.mark.slow
def test_stimuli_sigint_keeps_the_index_consistent(rig, tmp_path, gl):
    """SIGINT at five reported points of a run (all five runs at once): exit 130, one line, and
    index.csv exists, lists every manifest row once (ok or not-run) and exactly the videos in
    the folder with their sha256; no temporary is left; a re-run makes the rest.  Probe: with
    the index written through atomic_path (which refuses to complete once a signal was noted)
    the runs signalled before the first row is indexed leave no index.csv."""
    import csv
    import hashlib

    f = str(rig["dir"] / "frames.npz")
    names = list("abcdefgh")
    m = _manifest(tmp_path / "m.csv", [[n, f, "", "", "", "", "video-only", ""]
                                       for n in names])  # enough rows to be caught mid-set
    runs = []
    for k, point in enumerate(SIGINT_POINTS):
        o = tmp_path / f"o{k}"
        log = tmp_path / f"err{k}.txt"
        runs.append((point, o, log, _spawn_logged(["stimuli", m, "-o", o, "--size", "32x24",
                                                   "--fps", "1000"], tmp_path, log)))
    for point, o, log, proc in runs:
        _wait_for_line(log, point, proc)
        proc.send_signal(signal.SIGINT)
    for point, o, log, proc in runs:
        proc.wait(timeout=120)
        text = log.read_text()
        lines = [ln for ln in text.splitlines() if not ln.startswith("INFO ")]
        # 130, or killed by the SIGINT itself after the one-line message (-2; a shell's $? is
        # 130 for both): about 1 run in 5 ends the second way at 'row a: rendering', the cause
        # is not found yet
        assert proc.returncode in (130, -signal.SIGINT), (point, text[-2000:])
        assert len(lines) == 1 and lines[0].startswith("error: interrupted"), (point, lines)
        with open(o / "index.csv", newline="") as fh:
            idx = list(csv.DictReader(fh))
        assert [r["name"] for r in idx] == names, point
        assert all(r["status"] in ("ok", "not-run") for r in idx), (point, idx)
        ok = [r for r in idx if r["status"] == "ok"]
        for r in ok:  # every row the index calls made is there, with the recorded bytes
            assert hashlib.sha256((o / r["file"]).read_bytes()).hexdigest() == r["sha256"]
        assert sorted(p.name for p in o.glob("*.mp4")) == sorted(r["file"] for r in ok), point
        assert not [p.name for p in o.iterdir() if ".tmp-" in p.name], point
        if point.endswith("made, index rewritten"):  # the row reported made stays made
            assert point.split()[1].rstrip(":") in {r["name"] for r in ok}, (point, idx)
    point, o, log, _ = runs[3]  # a re-run resumes: the made rows are skipped, the rest made
    again = _spawn(["stimuli", m, "-o", o, "--size", "32x24", "--fps", "1000"], tmp_path)
    out, err = again.communicate(timeout=600)
    assert again.returncode == 0, err
    with open(o / "index.csv", newline="") as fh:
        assert [r["status"] for r in csv.DictReader(fh)] == ["ok"] * len(names)


def test_stimuli_sigint_before_the_run_began_writes_the_index(rig, tmp_path, monkeypatch):
    """An interrupt that lands before the run has written its first index (here: in its
    constructor) still leaves index.csv: every row not-run, the old index's ok rows kept.
    Probe: without the CLI's fallback (write_start_index) there is no index.csv."""
    import csv

    import liptorch.stimuli.make as make
    from liptorch.io.outputs import note_signal

    f = str(rig["dir"] / "frames.npz")
    m = _manifest(tmp_path / "m.csv", [[n, f, "", "", "", "", "video-only", ""] for n in "ab"])
    o = tmp_path / "o"

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(make, "Run", interrupted)
    try:
        assert main(["stimuli", str(m), "-o", str(o), "--size", "32x24"]) == 130
    finally:  # main() notes the signal for its process; this process goes on with other tests
        note_signal(None)
    with open(o / "index.csv", newline="") as fh:
        idx = list(csv.DictReader(fh))
    assert [(r["name"], r["status"]) for r in idx] == [("a", "not-run"), ("b", "not-run")]
    assert sorted(p.name for p in o.iterdir()) == ["index.csv"]
