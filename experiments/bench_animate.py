"""Benchmark: batched per-frame lips (LipAnimator) vs the same module called frame by frame.

Input: an ICT speaker (identity seed 3) fitted to its virtual scan, a 12-component motion PCA of
40 ICT postures, and smooth random coefficient trajectories (sums of sinusoids scaled by each
component's standard deviation, so lips open, close and press into each other).

Both backends of the module run side by side: ``torch`` (the PyTorch reference, batched tensor
ops) and ``native`` (the fused C kernel of liptorch.animation.native, the default on the CPU).  Printed:
frames/s for T = 1 000, 10 000, 100 000 of lips only and with contact detection and correction
(median of --repeats), the Python-loop baselines (the module called frame by frame, with each
backend) and the ratios, and the peak resident memory of a streamed run against T (each T in its
own subprocess, output discarded chunk by chunk, so flat memory means flat in T).

    .venv/bin/python experiments/bench_animate.py [--frames 1000,10000,100000] [--threads 2]
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
ICT = ROOT / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz"


def build_rig(dtype=torch.float32, chunk=2048):
    from liptorch.animation.animator import LipAnimator
    from liptorch.geometry.contours import contours_from_dict
    from liptorch.fitting.fit import fit_speaker
    from liptorch.sources.ict import ICTModel, face_mesh, ict_contours
    from liptorch.sources.ict.faces import mouth_scan_settings
    from liptorch.geometry.model import LipConfig
    from liptorch.motion.pca import fit_motion
    from liptorch.motion.postures import ict_postures
    from liptorch.sources.scanner import scan_mesh

    model = ICTModel.from_npz(ICT)
    w = model.identity_weights(3)
    verts = model.face(w, {})
    doc = ict_contours(model, verts)
    contours = contours_from_dict(doc)
    scan = scan_mesh(face_mesh(model, verts), mouth_scan_settings(doc))
    fit = fit_speaker(scan, contours)
    motion = fit_motion(ict_postures(model, 3, 40), 12)
    animator = LipAnimator(fit.params, LipConfig(), contours.frame, motion, chunk=chunk)
    return animator, motion


def trajectories(motion, T: int, seed: int = 0) -> torch.Tensor:
    """(T, P) smooth coefficient sequences at 60 fps."""
    rng = np.random.default_rng(seed)
    P = motion.n_components
    t = np.arange(T)[:, None] / 60.0
    sd = motion.explained_variance[:P].double().sqrt().numpy()
    c = np.zeros((T, P))
    for _ in range(3):
        f = rng.uniform(0.5, 4.0, P)
        ph = rng.uniform(0, 2 * np.pi, P)
        c += np.sin(2 * np.pi * f * t + ph) * sd / 1.7
    return torch.as_tensor(c, dtype=torch.float32)


def rate(fn, frames: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return frames / statistics.median(times)


def stream_all(animator, coeffs):
    with torch.no_grad():
        for _ in animator.stream(coeffs):
            pass


def memory_child(T: int, threads: int, backend: str) -> None:
    import resource

    torch.set_num_threads(threads)
    animator, motion = build_rig()
    animator.backend = backend
    co = trajectories(motion, T)
    stream_all(animator, co[:2048])  # warm: the kernel is loaded, the allocator primed
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    stream_all(animator, co)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"T": T, "base_mb": base / 1024, "peak_mb": peak / 1024}))


def loop_rate(animator, co, n: int) -> float:
    with torch.no_grad():
        animator(co[:1])  # warm
        return rate(lambda: [animator(co[k:k + 1]) for k in range(n)], n, 1)


def main() -> None:
    from liptorch.animation import native

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", default="1000,10000,100000")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--loop-frames", type=int, default=300, help="frames of the PyTorch frame-by-frame loop")
    ap.add_argument("--memory-child", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--backend", default="native", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.memory_child:
        memory_child(a.memory_child, a.threads, a.backend)
        return
    torch.set_num_threads(a.threads)
    animator, motion = build_rig()
    backends = ["torch"] + (["native"] if native.load() is not None else [])
    if len(backends) == 1:
        print(f"native kernel unavailable ({native.unavailable_reason()}): PyTorch only")
    Ts = [int(v) for v in a.frames.split(",")]
    co_all = trajectories(motion, max(Ts))
    loops = {}
    for b in backends:
        animator.backend = b
        loops[b] = loop_rate(animator, co_all, a.loop_frames if b == "torch" else 10 * a.loop_frames)
    print(f"threads: {torch.get_num_threads()}; lips: {animator.region.numel()} vertices, "
          f"{animator.config.layout.n_sections} sections")
    print("frame-by-frame loop (baseline): " + ", ".join(f"{b} {loops[b]:.0f} frames/s" for b in backends))
    print(f"{'T':>8} {'backend':>8} {'lips only':>11} {'+ contact':>11} {'contact frames':>15} "
          f"{'vs torch':>9} {'vs torch loop':>14} {'vs own loop':>12}")
    results = {}
    for T in Ts:
        co = co_all[:T]
        with torch.no_grad():
            animator.backend = "torch"
            pen = sum(int((r.penetration_before > 0).sum()) for r in animator.stream(co[: min(T, 10000)]))
        for b in backends:
            animator.backend = b
            animator.contact = False
            lips = rate(lambda: stream_all(animator, co), T, a.repeats)
            animator.contact = True
            full = rate(lambda: stream_all(animator, co), T, a.repeats)
            results[T, b] = full
            print(f"{T:>8} {b:>8} {lips:>11.0f} {full:>11.0f} {pen:>9} /{min(T, 10000):>5} "
                  f"{full / results[T, 'torch']:>8.1f}× {full / loops['torch']:>13.0f}× {full / loops[b]:>11.1f}×")
    print("peak resident memory of a streamed run (subprocess per T):")
    for b in backends:
        for T in Ts:
            out = subprocess.run([sys.executable, __file__, "--memory-child", str(T), "--threads", str(a.threads),
                                  "--backend", b], capture_output=True, text=True, check=True).stdout
            m = json.loads(out.strip().splitlines()[-1])
            print(f"{b:>8} {T:>8} frames: before {m['base_mb']:.0f} MB, peak {m['peak_mb']:.0f} MB "
                  f"(+{m['peak_mb'] - m['base_mb']:.0f} MB)")


if __name__ == "__main__":
    main()
