"""``liptorch stimuli --engine ray`` (liptorch.stimuli.ray) on a local Ray runtime with 2
CPUs: the same videos and index as the serial engine, resume across the engines, bad rows that
fail alone, a worker killed with SIGKILL mid-row (retried; or, with no retries left, its row
fails alone), Ctrl-C in the driver, the CUDA→EGL device mapping, and the error without Ray.

Encoding is not byte-deterministic here: the same row rendered in two processes by the
*serial* engine already gives different sha256 (and front-camera frames that differ by a mean
of about 1/255 at 64x48; the profile camera's are identical), so videos are compared by codec,
frame count, fps, size, audio timing and decoded pixels, not by hash.
"""
from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
import re
import shutil
import signal
import sys
import threading
import time

import numpy as np
import pytest

from liptorch.cli import main

from conftest import read_index, write_manifest

ray = pytest.importorskip("ray")

pytestmark = pytest.mark.xdist_group("ray")  # one Ray runtime per test run (make test: loadgroup)

FPS = 25
RATE = 16000
LONG = 240  # frames of the row a test kills: long enough to be mid-row when the kill lands
HUGE = 1200  # frames of the row a test cancels: it cannot finish while the driver cancels
SIZE = ("--size", "64x48")


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    """A local Ray runtime (2 CPUs) whose workers keep their temporary folders in ``scratch``."""
    d = tmp_path_factory.mktemp("ray-scratch")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             logging_level=logging.WARNING, runtime_env={"env_vars": {"TMPDIR": str(d)}})
    yield d
    ray.shutdown()


@pytest.fixture(scope="module")
def data(tmp_path_factory, gl):
    """frames.npz (6 frames), long.npz (LONG frames), speaker.pt, motion.npz, coeffs.npz and
    two WAVs (a burst at 20 ms and at 140 ms)."""
    import soundfile

    from liptorch.fitting.speaker import save_speaker
    from liptorch.speaking.framesfile import save_frames
    from liptorch.video.testsignal import synthetic_audio
    from liptorch.motion.pca import save_motion
    from helpers.ict_frames import build_ict_frames

    d = tmp_path_factory.mktemp("stim-ray")
    ict = build_ict_frames()
    ff = ict["ff"]
    save_frames(ff, d / "frames.npz")
    for name, n in (("long", LONG), ("huge", HUGE)):
        k = np.arange(n) % ff.n_frames
        save_frames(dataclasses.replace(ff, lips=ff.lips[k], coeffs=ff.coeffs[k],
                                        corrected=ff.corrected[k],
                                        time=np.arange(n, dtype=np.float64) / FPS),
                    d / f"{name}.npz")
    save_speaker(d / "speaker.pt", ict["speaker"])
    save_motion(ict["motion"], d / "motion.npz")
    np.savez(d / "coeffs.npz", coeffs=ict["coeffs"].numpy(), fps=np.array(FPS))
    dur = ff.n_frames / FPS
    soundfile.write(d / "a.wav", synthetic_audio([(0.02, 0.08)], dur, RATE, seed=1), RATE)
    soundfile.write(d / "b.wav", synthetic_audio([(0.14, 0.2)], dur, RATE, seed=2), RATE)
    (d / "junk.npz").write_bytes(b"junk")
    return d


def _sha(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _frames(path):
    import av

    with av.open(str(path)) as c:
        return [f.to_ndarray(format="rgb24").astype(int) for f in c.decode(c.streams.video[0])]


def _onset_s(path, thresh=0.1):
    from liptorch.video.audio import read_audio

    samples, rate, start = read_audio(path)
    return start + np.flatnonzero(np.abs(samples).max(axis=1) > thresh)[0] / rate


def _consistent(out):
    """index.csv lists exactly the videos in the folder, each with its sha256; no temporaries."""
    idx = read_index(out)
    ok = sorted(n for n, r in idx.items() if r["status"] == "ok")
    assert sorted(p.stem for p in out.glob("*.mp4")) == ok
    assert all(idx[n]["sha256"] == _sha(out / f"{n}.mp4") for n in ok)
    assert not [p.name for p in out.iterdir() if ".tmp-" in p.name]
    return idx


def _worker_dirs(scratch, name):
    """{pid: folder} of the workers' temporary folders of row ``name`` there now."""
    out = {}
    for p in scratch.glob(f"liptorch-ray-*-{name}-*"):
        m = re.match(rf"^liptorch-ray-(\d+)-{re.escape(name)}-", p.name)
        if m:
            out[int(m.group(1))] = p
    return out


class _Killer(threading.Thread):
    """Watch ``scratch`` for the worker folders of row ``name``; SIGKILL the first worker seen
    (mid-row: the folder exists while the task runs); note every pid seen."""

    def __init__(self, scratch, name):
        super().__init__(daemon=True)
        self.scratch, self.name = scratch, name
        self.seen: set[int] = set()
        self.old = set(_worker_dirs(scratch, name))  # left by a worker killed earlier
        self.killed: int | None = None
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            for pid in set(_worker_dirs(self.scratch, self.name)) - self.old:
                self.seen.add(pid)
                if self.killed is None:
                    try:
                        os.kill(pid, signal.SIGKILL)
                        self.killed = pid
                    except ProcessLookupError:  # finished in between (then the test fails)
                        pass
            time.sleep(0.005)


ROWS = [
    ("av", "frames.npz", "", "", "", "a.wav", "av", "front"),
    ("lead40", "frames.npz", "", "", "", "a.wav", "offset:-40", "three-quarter"),
    ("silent", "frames.npz", "", "", "", "", "video-only", ""),
    ("still", "frames.npz", "", "", "", "a.wav", "audio-only", "profile"),
    ("mcgurk", "frames.npz", "", "", "", "a.wav", "dub:b.wav", "profile"),
    ("fly", "", "speaker.pt", "motion.npz", "coeffs.npz", "a.wav", "offset:80", ""),
    ("noaudio", "frames.npz", "", "", "", "missing.wav", "av", ""),  # fails on the driver
    ("badframes", "junk.npz", "", "", "", "a.wav", "av", ""),        # fails on the worker
]
GOOD = ["av", "lead40", "silent", "still", "mcgurk", "fly"]


@pytest.mark.slow
def test_ray_equals_serial_and_resumes_across_engines(data, scratch, tmp_path, capsys):
    import socket

    from liptorch.video.probing import probe

    manifest = write_manifest(data / "manifest.csv", ROWS)
    out_s, out_r = tmp_path / "serial", tmp_path / "ray"
    assert main(["stimuli", str(manifest), "-o", str(out_s), *SIZE]) == 2
    capsys.readouterr()
    assert main(["stimuli", str(manifest), "-o", str(out_r), *SIZE, "--engine", "ray",
                 "--workers", "2"]) == 2
    cap = capsys.readouterr()
    err = cap.err.splitlines()
    assert len(err) == 1 and "2 of 8 rows failed (noaudio, badframes)" in err[0], err
    assert "failed badframes: manifest line 9: " in cap.out and "not a readable npz" in cap.out
    s_idx, r_idx = _consistent(out_s), _consistent(out_r)
    assert list(r_idx) == list(s_idx) == [r[0] for r in ROWS]  # manifest order, either engine
    same = ("file", "condition", "duration_s", "frames", "fps", "audio_offset_ms", "status",
            "error", "inputs_sha256", "gl_renderer")
    for name in s_idx:
        assert {c: r_idx[name][c] for c in same} == {c: s_idx[name][c] for c in same}, name
    for name in GOOD:
        assert r_idx[name]["status"] == "ok" and r_idx[name]["gl_renderer"]
        host, _, node = r_idx[name]["node"].partition("/")
        assert host == socket.gethostname() and re.fullmatch(r"[0-9a-f]{12}", node)
        a, b = probe(out_s / f"{name}.mp4"), probe(out_r / f"{name}.mp4")
        for key in ("video_codec", "frames", "fps", "width", "height", "has_audio",
                    "audio_codec", "audio_start_s", "duration_s"):
            assert a.get(key) == b.get(key), (name, key)
        if a["has_audio"]:
            assert abs(_onset_s(out_s / f"{name}.mp4") - _onset_s(out_r / f"{name}.mp4")) < 1e-3
        fs, fr = _frames(out_s / f"{name}.mp4"), _frames(out_r / f"{name}.mp4")
        # pixels as serial's (another camera differs by a mean of ~13: probed with front/profile)
        assert len(fs) == len(fr) and max(np.abs(x - y).mean() for x, y in zip(fs, fr)) < 2.0
    assert r_idx["noaudio"]["status"] == r_idx["badframes"]["status"] == "error"
    assert not list(scratch.glob("liptorch-ray-*"))  # the workers removed their folders

    # resume across the engines: serial skips what Ray made, Ray skips what serial made
    for engine, out in (("serial", out_r), ("ray", out_s)):
        stamps = {n: (out / f"{n}.mp4").stat().st_mtime_ns for n in GOOD}
        assert main(["stimuli", str(manifest), "-o", str(out), *SIZE, "--engine", engine]) == 2
        printed = capsys.readouterr().out
        assert printed.count("skipped ") == len(GOOD), (engine, printed)
        assert {n: (out / f"{n}.mp4").stat().st_mtime_ns for n in GOOD} == stamps


@pytest.mark.slow
def test_worker_reads_no_driver_path(data, tmp_path):
    """The task body renders from the bytes it is given: the driver's input files are deleted
    before it runs (no shared filesystem needed)."""
    from liptorch.stimuli import StimuliSettings, VideoSettings
    from liptorch.stimuli import ray_worker
    from liptorch.stimuli.run import Run

    copy = tmp_path / "inputs"
    copy.mkdir()
    for f in ("speaker.pt", "motion.npz", "coeffs.npz", "a.wav"):
        shutil.copy(data / f, copy / f)
    manifest = write_manifest(copy / "m.csv", [ROWS[5]])  # fly: speaker + motion + coeffs + audio
    run = Run(manifest, tmp_path / "out", StimuliSettings(video=VideoSettings(width=64,
                                                                               height=48)))
    spec, files = ray_worker.task_spec(run.prepare(run.rows[0]), run.s)
    assert sorted(p.name for p in files) == ["a.wav", "coeffs.npz", "motion.npz", "speaker.pt"]
    blobs = [p.read_bytes() for p in files]
    assert str(copy) not in repr(spec)
    shutil.rmtree(copy)
    out = ray_worker.render_task(spec, *blobs)
    assert out["status"] == "ok", out
    video = tmp_path / "fly.mp4"
    video.write_bytes(out["video"])
    assert len(_frames(video)) == out["result"].frames == 6


@pytest.mark.slow
def test_killed_worker_is_retried(data, scratch, tmp_path):
    from liptorch.stimuli import RaySettings, StimuliSettings, VideoSettings, make_stimuli

    manifest = write_manifest(tmp_path / "m.csv", [
        ("long", str(data / "long.npz"), "", "", "", "", "video-only", "profile"),
        ("av", str(data / "frames.npz"), "", "", "", str(data / "a.wav"), "av", "")])
    killer = _Killer(scratch, "long")
    killer.start()
    try:
        res = make_stimuli(manifest, tmp_path / "out",
                           StimuliSettings(video=VideoSettings(width=64, height=48)),
                           engine="ray", ray=RaySettings(workers=2, max_retries=2))
    finally:
        killer.stop.set()
        killer.join()
    assert killer.killed is not None and len(killer.seen) >= 2  # killed, then run again elsewhere
    assert sorted(res.made) == ["av", "long"] and not res.failed
    idx = _consistent(tmp_path / "out")
    assert idx["long"]["frames"] == str(LONG) and len(_frames(tmp_path / "out/long.mp4")) == LONG


@pytest.mark.slow
def test_retries_exhausted_fail_the_row_alone(data, scratch, tmp_path, capsys):
    manifest = write_manifest(tmp_path / "m.csv", [
        ("long", str(data / "long.npz"), "", "", "", "", "video-only", "profile"),
        ("av", str(data / "frames.npz"), "", "", "", str(data / "a.wav"), "av", "")])
    out = tmp_path / "out"
    (out).mkdir()
    (out / "long.mp4").write_bytes(b"an older video of the row")
    killer = _Killer(scratch, "long")
    killer.start()
    try:
        rc = main(["stimuli", str(manifest), "-o", str(out), *SIZE, "--engine", "ray",
                   "--max-retries", "0"])
    finally:
        killer.stop.set()
        killer.join()
    assert rc == 2 and killer.killed is not None
    printed = capsys.readouterr().out
    assert re.search(r"^failed long: manifest line 2: worker died \(1 attempt\): "
                     r"WorkerCrashedError", printed, re.M), printed
    idx = _consistent(out)
    assert idx["av"]["status"] == "ok" and idx["long"]["status"] == "error"
    assert idx["long"]["error"].startswith("manifest line 2: worker died (1 attempt)")


@pytest.mark.slow
@pytest.mark.parametrize("where", ["after a row", "inside the index write"])
def test_interrupt_cancels_and_keeps_the_index_consistent(data, scratch, tmp_path, monkeypatch,
                                                          where):
    """Ctrl-C in the driver (after a row is indexed, or after its .mp4 is in place but before
    the index lists it): the running tasks are cancelled (their workers killed), index.csv
    agrees with the folder, and a re-run makes the rest and sweeps the killed worker's folder.
    Probe: without ray.cancel in the engine the cancels are missing and huge's result is a video."""
    import liptorch.stimuli as stimuli
    import liptorch.stimuli.run as stimuli_run
    from liptorch.stimuli import RaySettings

    rows = [("short", str(data / "frames.npz"), "", "", "", "", "video-only", "profile"),
            ("huge", str(data / "huge.npz"), "", "", "", "", "video-only", "profile"),
            ("long", str(data / "long.npz"), "", "", "", "", "video-only", "profile")]
    manifest = write_manifest(tmp_path / "m.csv", rows)  # short and huge run, long waits
    out = tmp_path / "out"
    settings = stimuli.StimuliSettings(video=stimuli.VideoSettings(width=64, height=48))
    real_index = stimuli_run.write_index

    def on_row(entry, what):
        if where == "after a row":
            raise KeyboardInterrupt

    cut = []

    def write_index(path, rows):
        if where == "inside the index write" and not cut and any(r.status == "ok" for r in rows):
            cut.append(path)
            raise KeyboardInterrupt
        return real_index(path, rows)

    cancelled = []
    real_cancel = ray.cancel

    def cancel(ref, *a, **k):  # the engine's cancels, passed through
        cancelled.append(ref)
        return real_cancel(ref, *a, **k)

    monkeypatch.setattr(stimuli_run, "write_index", write_index)
    monkeypatch.setattr(ray, "cancel", cancel)
    with pytest.raises(KeyboardInterrupt):
        stimuli.make_stimuli(manifest, out, settings, on_row=on_row, engine="ray",
                             ray=RaySettings(workers=2))
    monkeypatch.setattr(stimuli_run, "write_index", real_index)
    monkeypatch.setattr(ray, "cancel", real_cancel)
    assert bool(cut) == (where == "inside the index write")
    # the running row (huge) was cancelled, its worker killed: its result is no video
    assert len(cancelled) == 1, cancelled
    with pytest.raises((ray.exceptions.TaskCancelledError, ray.exceptions.WorkerCrashedError)):
        ray.get(cancelled[0], timeout=30)
    idx = _consistent(out)  # the row whose index write was cut is finished: it is listed
    assert [n for n, r in idx.items() if r["status"] == "ok"] == ["short"], idx
    write_manifest(manifest, [rows[0], rows[2]])
    res = stimuli.make_stimuli(manifest, out, settings, engine="ray")
    assert res.skipped == ["short"] and res.made == ["long"] and not res.failed
    # the killed worker's folder went with the next task on the node.  (Why killed: a cancel
    # without force=True interrupts the worker wherever it is; once it landed inside an import
    # and that worker failed its next rows with AttributeError from networkx, on CI.)
    assert not list(scratch.glob("liptorch-ray-*"))


def test_egl_device_for_cuda():
    from liptorch.errors import RenderError
    from liptorch.stimuli.egl import egl_device_for_cuda

    # EGL's order is not CUDA's: Mesa's software device first, then the GPUs in another order
    devices = [None, 1, 0, 2]
    assert [egl_device_for_cuda(c, devices) for c in (0, 1, 2)] == [2, 1, 3]
    with pytest.raises(RenderError, match=r"exactly one EGL device for CUDA device 3, got 0"):
        egl_device_for_cuda(3, devices)
    with pytest.raises(RenderError, match=r"CUDA device 0, got 0 .*\[None\]"):
        egl_device_for_cuda(0, [None])          # llvmpipe only: no silent fall-back
    with pytest.raises(RenderError, match=r"got 2"):
        egl_device_for_cuda(0, [0, 0])


def test_without_ray_and_bad_options(tmp_path, monkeypatch, capsys):
    (tmp_path / "f.npz").write_bytes(b"x")
    manifest = write_manifest(tmp_path / "m.csv", [("a", "f.npz", "", "", "", "", "video-only", "")])
    cases = [
        (["--engine", "ray", "--ray-address", "nohost"],
         "error: --ray-address: expected HOST:PORT of a Ray head (or auto, or ray://HOST:PORT), "
         "got 'nohost'"),
        (["--engine", "ray", "--workers", "0"],
         "error: --workers: expected a whole number >= 1 (or None), got 0"),
        (["--workers", "2"], "error: --workers: expected it with --engine ray, got --workers 2 "
                             "with --engine serial"),
    ]
    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed: import ray fails
    cases.append((["--engine", "ray"], "error: engine: ray is not installed (install the extra: "
                                       "pip install liptorch[ray])"))
    for extra, msg in cases:
        assert main(["stimuli", str(manifest), "-o", str(tmp_path / "out"), *extra]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and err[0].startswith(msg), (extra, err)
    assert not (tmp_path / "out" / "a.mp4").exists()
