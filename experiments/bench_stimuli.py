"""``liptorch stimuli``: the serial engine vs the Ray engine (local runtime, 2 workers) on the same
manifest on this machine, and a scale-out on paper from what one run measures.

    .venv/bin/python experiments/bench_stimuli.py [--rows 6] [--frames 120] [--size 320x240]
                                                  [--repeats 3] [--workers 2]

The manifest: ``--rows`` rows of one ICT frames file (the ICT Face Model Light of
../shared/data/ict, or tests/data/ict_mouth.npz where it is missing; ``--frames`` frames at 60
fps, a jaw opening and closing twice a second) in the issue's conditions (av, offset ±100 ms,
audio-only, video-only, profile camera, then again).  Each run is the CLI in a fresh process
(``python -m liptorch.cli stimuli ... -o <empty folder>``), as a user runs it, timed from
start to exit: serial; serial with ``OMP_NUM_THREADS=1`` (what Ray gives its workers: on a
busy 2-core machine a multi-threaded serial run is much slower); ``--engine ray --workers N``
(a local Ray runtime started and stopped by the run, included in its time).  Medians over
``--repeats``.

Then a Ray run in this process (a local runtime, its workers warmed by a first run) measures the object-store traffic
(``RayStats``: the inputs put once per run, the videos coming back) and the driver's own time
per row (fetch, atomic write, sha256, index rewrite).  The scale-out table multiplies the
measured rows/s of one worker by the workers and puts the driver's bytes and time per row
beside it: the driver stops scaling where rows/s × driver time per row reaches 1 s/s, or where
rows/s × video bytes per row fills its network link.  Paper numbers, not a cluster run.
"""
from __future__ import annotations

import argparse
import csv
import logging
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ICT = ROOT / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz"
FIXTURE = ROOT / "tests" / "data" / "ict_mouth.npz"
CONDITIONS = [("av", "front"), ("offset:100", "front"), ("offset:-100", "front"),
              ("audio-only", "front"), ("video-only", "front"), ("av", "profile")]


def build_inputs(d: Path, frames: int) -> None:
    """frames.npz (an ICT speaker, identity 3, jaw 0..1..0 twice a second at 60 fps) and
    speech.wav (three bursts) in ``d``."""
    import soundfile
    import torch

    from liptorch.fitting.speaker import Speaker
    from liptorch.geometry.contours import contours_from_dict
    from liptorch.geometry.model import LipConfig, default_params
    from liptorch.speaking.framesfile import build_frames, save_frames
    from liptorch.video.testsignal import synthetic_audio
    from liptorch.motion.arkit import arkit_to_coeffs
    from liptorch.motion.pca import fit_motion
    from liptorch.motion.postures import ict_postures
    from liptorch.sources.ict import ICTModel, ict_contours

    model = ICTModel.from_npz(ICT if ICT.is_file() else FIXTURE)
    ps = ict_postures(model, 3, 30)
    motion = fit_motion(ps, 10)
    contours = contours_from_dict(ict_contours(model, ps.neutral.astype(np.float64)))
    cfg = LipConfig()
    speaker = Speaker(contours, cfg, default_params(cfg), default_params(cfg), {})
    t = np.arange(frames) / 60.0
    w = torch.zeros(frames, len(motion.expression_names))
    w[:, motion.expression_names.index("jawOpen")] = torch.tensor(
        0.5 - 0.5 * np.cos(2 * np.pi * 2.0 * t), dtype=torch.float32)
    save_frames(build_frames(speaker, motion, arkit_to_coeffs(motion, w).float(), 60),
                d / "frames.npz")
    dur = frames / 60.0
    bursts = [(f * dur, f * dur + 0.05) for f in (0.1, 0.4, 0.7)]
    soundfile.write(d / "speech.wav", synthetic_audio(bursts, dur, 16000, seed=7), 16000)


def write_manifest(d: Path, rows: int) -> Path:
    path = d / "manifest.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["name", "frames", "speaker", "motion", "coeffs", "audio", "condition",
                    "camera"])
        for i in range(rows):
            cond, cam = CONDITIONS[i % len(CONDITIONS)]
            w.writerow([f"r{i:03d}", "frames.npz", "", "", "", "" if cond == "video-only"
                        else "speech.wav", cond, cam])
    return path


def cli_run(manifest: Path, out: Path, size: str, extra: list[str], env: dict) -> float:
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "liptorch.cli", "stimuli", str(manifest), "-o", str(out),
           "--size", size, *extra]
    t0 = time.perf_counter()
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if res.returncode != 0:
        sys.exit(f"bench: {' '.join(cmd)} exited {res.returncode}:\n{res.stderr[-2000:]}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rows", type=int, default=6)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    work = Path(tempfile.mkdtemp(prefix="bench-stimuli-"))
    try:
        build_inputs(work, a.frames)
        manifest = write_manifest(work, a.rows)
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        env1 = dict(env, OMP_NUM_THREADS="1")
        variants = [("serial", [], env), ("serial, OMP_NUM_THREADS=1", [], env1),
                    (f"ray, {a.workers} workers", ["--engine", "ray", "--workers",
                                                   str(a.workers)], env)]
        times: dict[str, list[float]] = {v[0]: [] for v in variants}
        for _ in range(a.repeats):  # interleaved, so the machine's load hits each alike
            for name, extra, e in variants:
                times[name].append(cli_run(manifest, work / "out", a.size, extra, e))
        med = {k: statistics.median(v) for k, v in times.items()}
        n_frames = a.rows * a.frames
        print(f"{a.rows} rows x {a.frames} frames at {a.size}, {os.cpu_count()} CPUs, load "
              f"{os.getloadavg()[0]:.1f}; CLI wall time, median of {a.repeats}")
        base = med["serial"]
        print(f"{'engine':28s} {'median s':>9s} {'runs s':>24s} {'frames/s':>9s} "
              f"{'ray / this':>10s}")
        ray_t = med[variants[2][0]]
        for name, _, _ in variants:
            runs = " ".join(f"{t:.1f}" for t in times[name])
            print(f"{name:28s} {med[name]:9.1f} {runs:>24s} {n_frames / med[name]:9.1f} "
                  f"{ray_t / med[name]:10.2f}")
        print(f"ray / serial = {ray_t / base:.2f} (the issue's bar: <= {1 / 0.6:.2f})")

        # object-store traffic and the driver's time per row, one run on a warm runtime
        import ray

        from liptorch.stimuli import StimuliSettings, VideoSettings
        from liptorch.stimuli.ray import RaySettings, RayStats, run_ray
        from liptorch.stimuli.run import Run

        w, h = (int(x) for x in a.size.split("x"))
        ray.init(num_cpus=a.workers, include_dashboard=False, log_to_driver=False,
                 logging_level=logging.WARNING)
        try:
            for _ in range(2):  # the first run starts the workers (imports, GL): not timed
                shutil.rmtree(work / "out", ignore_errors=True)
                run = Run(manifest, work / "out",
                          StimuliSettings(video=VideoSettings(width=w, height=h)))
                stats = RayStats()
                t0 = time.perf_counter()
                run_ray(run, RaySettings(workers=a.workers), stats=stats)
                warm = time.perf_counter() - t0
        finally:
            ray.shutdown()
        assert len(run.made) == a.rows, run.failed
        per_row_in = stats.put_bytes / a.rows
        per_row_video = stats.video_bytes / a.rows
        driver_row = stats.driver_s / a.rows
        row_s_worker = a.rows / warm / a.workers
        print(f"\nobject store, one run: inputs {stats.put_bytes / 1e6:.2f} MB in "
              f"{stats.put_files} puts (each file once), videos back {stats.video_bytes / 1e6:.2f} "
              f"MB; per row: inputs {per_row_in / 1e6:.3f} MB (amortised), video "
              f"{per_row_video / 1e6:.3f} MB; driver {1e3 * driver_row:.1f} ms per row")
        print(f"warm runtime: {a.rows} rows in {warm:.1f} s = {row_s_worker:.3f} rows/s per "
              f"worker ({a.workers} workers on {os.cpu_count()} CPUs)")
        print("\nscale-out on paper (rows/s per worker x workers; inputs put once per run, "
              "each node fetching them once):")
        print(f"{'workers':>8s} {'rows/s':>8s} {'videos MB/s':>12s} {'driver busy':>12s} "
              f"{'1000 rows':>10s}")
        for n in (1, 2, 4, 8, 16, 32, 64, 128):
            rate = row_s_worker * n
            busy = rate * driver_row
            print(f"{n:8d} {rate:8.2f} {rate * per_row_video / 1e6:12.2f} {100 * busy:11.1f}% "
                  f"{1000 / rate / 60:8.1f} min")
        print(f"the driver saturates near {1 / driver_row / row_s_worker:.0f} workers "
              f"({1 / driver_row:.0f} rows/s); per-node input fetch {stats.put_bytes / 1e6:.1f} "
              f"MB once")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
