"""What the smooth contour points cost per frame: LipAnimator throughput with the edge-path
contours (``raw``, 39 + 39 outer points on ICT) and the smooth ones (``smooth``, 99 + 89), on the
speakers and motion models that ``experiments/junction.py DIR`` left in ``DIR/<seed>_<variant>/``.

Smooth random coefficient trajectories (sums of sinusoids, each component scaled by its standard
deviation), T frames, the default backend (the native kernel on the CPU), lips with contact;
the variants are interleaved, best of ``--repeats``.

    PYTHONPATH=. .venv/bin/python experiments/bench_contours.py DIR [--seeds 3] [--frames 10000]
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch


def trajectories(motion, t: int, seed: int = 0) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    sd = np.sqrt(motion.explained_variance.numpy())
    x = np.arange(t) / 60.0
    c = np.zeros((t, len(sd)))
    for p in range(len(sd)):
        for _ in range(3):
            c[:, p] += np.sin(2 * np.pi * rng.uniform(0.3, 3.0) * x + rng.uniform(0, 6.3))
    return torch.from_numpy(c / 3 * 1.5 * sd).float()


def main() -> None:
    from liptorch.animation.animator import LipAnimator
    from liptorch.fitting.speaker import load_speaker
    from liptorch.motion.pca import load_motion

    ap = argparse.ArgumentParser()
    ap.add_argument("dir", type=Path)
    ap.add_argument("--seeds", default="3")
    ap.add_argument("--frames", type=int, default=10000)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args()
    for seed in a.seeds.split(","):
        anims, coeffs = {}, None
        for variant in ("raw", "smooth"):
            d = a.dir / f"{seed}_{variant}"
            motion = load_motion(d / "motion.npz")
            anims[variant] = LipAnimator.from_speaker(load_speaker(d / "speaker.pt"), motion)
            if coeffs is None:
                coeffs = trajectories(motion, a.frames)
        best = {v: float("inf") for v in anims}
        with torch.no_grad():
            for _ in range(a.repeats):
                for v, an in anims.items():
                    t0 = time.perf_counter()
                    an(coeffs)
                    best[v] = min(best[v], time.perf_counter() - t0)
        print(seed, {v: f"{a.frames / b:.0f} frames/s" for v, b in best.items()},
              f"smooth/raw time {best['smooth'] / best['raw']:.2f}")


if __name__ == "__main__":
    main()
