"""Frames per second of rendering an ICT-size face (42 572 triangles), baseline vs liptorch.

    PYOPENGL_PLATFORM=egl .venv/bin/python experiments/bench_render.py [--frames 60] [--repeats 3]

(a) baseline: a new pyrender Mesh (from a trimesh) and a new OffscreenRenderer every frame,
    default physically based shading with one directional light (the naive loop);
(b) ours, render only: one FaceRenderer, vertex buffers updated in place, CPU lighting + FLAT;
(c) ours, render + H.264 encode to a temporary MP4 (libx264 crf 18, preset veryfast);
(d) as (c) with antialias=False (no 4x MSAA: the GL part of a frame roughly halves).
Each cell is the median over repeats of frames / wall time; ratios are vs (a) at the same size.
"cpu ms/f" is process CPU time (all threads: llvmpipe, x264) per frame: on a dedicated 2-core
machine, 30 fps needs it below ~66 ms.  Wall-clock numbers on a shared machine are noisy.
The face is animated with the jawOpen blendshape (weight 0..1..0 over the frames).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from liptorch.render.renderer import FaceRenderer, RenderPart, RenderSettings, select_backend  # noqa: E402
from liptorch.video.writer import VideoWriter  # noqa: E402

DATA = ROOT / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz"
SKIN = (0.85, 0.65, 0.55)


def load_face():
    d = np.load(DATA)
    names = [str(n) for n in d["expression_names"]]
    neutral = d["neutral"].astype(np.float32) * 10.0  # cm -> mm
    jaw = d["expression_modes"][names.index("jawOpen")].astype(np.float32) * 10.0
    return neutral, d["faces"].astype(np.int64), jaw


def frames_of(neutral, jaw, n):
    for k in range(n):
        w = 0.5 - 0.5 * np.cos(2 * np.pi * k / max(n, 1))
        yield neutral + np.float32(w) * jaw


def bench_baseline(neutral, faces, jaw, n, w, h, pose, yfov):
    import pyrender
    import trimesh

    t, c = time.perf_counter(), time.process_time()
    for v in frames_of(neutral, jaw, n):
        tm = trimesh.Trimesh(vertices=v, faces=faces, process=False)
        tm.visual.vertex_colors = np.tile(np.uint8(np.array([*SKIN, 1.0]) * 255), (len(v), 1))
        mesh = pyrender.Mesh.from_trimesh(tm, smooth=True)
        scene = pyrender.Scene(bg_color=(0.22, 0.22, 0.25, 1.0), ambient_light=(0.3, 0.3, 0.3))
        scene.add(mesh)
        cam = pyrender.PerspectiveCamera(yfov=np.radians(yfov), aspectRatio=w / h,
                                         znear=100.0, zfar=3000.0)
        scene.add(cam, pose=pose)
        scene.add(pyrender.DirectionalLight(intensity=2.5), pose=pose)
        r = pyrender.OffscreenRenderer(w, h)
        color, _ = r.render(scene)
        r.delete()
    return n / (time.perf_counter() - t), (time.process_time() - c) / n * 1000, color


def bench_ours(neutral, faces, jaw, n, w, h, encode: bool, antialias: bool = True):
    settings = RenderSettings(width=w, height=h, antialias=antialias)
    part = RenderPart(faces=faces, colors=SKIN, n_verts=len(neutral))
    with tempfile.TemporaryDirectory() as tmp:
        with FaceRenderer([part], settings) as r:
            r.render([neutral])  # framing + first upload (shader compile) outside the timing
            t, c = time.perf_counter(), time.process_time()
            if encode:
                with VideoWriter(Path(tmp) / "bench.mp4", fps=30) as vw:
                    for k, v in enumerate(frames_of(neutral, jaw, n)):
                        vw.write(r.render([v], frame=k))
            else:
                for k, v in enumerate(frames_of(neutral, jaw, n)):
                    img = r.render([v], frame=k)
            fps = n / (time.perf_counter() - t)
            cpu = (time.process_time() - c) / n * 1000
            pose, yfov = r.camera_pose, settings.yfov_deg
            img = r.render([neutral])
    return fps, cpu, pose, yfov, img


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per repeat (ours)")
    ap.add_argument("--baseline-frames", type=int, default=15, help="frames per repeat (a)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--save", type=Path, default=None, help="folder for sample PNGs")
    args = ap.parse_args()
    backend = select_backend()
    neutral, faces, jaw = load_face()
    print(f"ICT face: {len(neutral)} vertices, {len(faces)} triangles; backend {backend}; "
          f"{os.cpu_count()} CPUs; LP_NUM_THREADS={os.environ.get('LP_NUM_THREADS', 'default')}")
    rows = []
    for w, h in [(640, 480), (1280, 720)]:
        res = {k: [] for k in "abcd"}
        cpu = {k: [] for k in "abcd"}
        for _ in range(args.repeats):  # interleaved, so load changes hit every variant alike
            fb, cb, pose, yfov, ours_img = bench_ours(neutral, faces, jaw, args.frames, w, h, False)
            res["b"].append(fb), cpu["b"].append(cb)
            fc, cc, *_ = bench_ours(neutral, faces, jaw, args.frames, w, h, True)
            res["c"].append(fc), cpu["c"].append(cc)
            fd, cd, *_ = bench_ours(neutral, faces, jaw, args.frames, w, h, True, antialias=False)
            res["d"].append(fd), cpu["d"].append(cd)
            fa, ca, base_img = bench_baseline(neutral, faces, jaw, args.baseline_frames, w, h,
                                              pose, yfov)
            res["a"].append(fa), cpu["a"].append(ca)
        rows.append((f"{w}x{h}", res, cpu))
        if args.save:
            from PIL import Image

            args.save.mkdir(parents=True, exist_ok=True)
            Image.fromarray(ours_img).save(args.save / f"ours_{w}x{h}.png")
            Image.fromarray(base_img).save(args.save / f"baseline_{w}x{h}.png")
    names = {"a": "(a) baseline", "b": "(b) ours render", "c": "(c) ours render+encode",
             "d": "(d) (c) no MSAA"}
    print()
    print(f"{'size':>9} | " + " | ".join(f"{names[k]:>23}" for k in "abcd"))
    print("-" * 108)
    for size, res, cpu in rows:
        med = {k: float(np.median(v)) for k, v in res.items()}
        cells = []
        for k in "abcd":
            ratio = "" if k == "a" else f" {med[k] / med['a']:4.1f}x"
            cells.append(f"{med[k]:6.1f} fps{ratio:>6} {float(np.median(cpu[k])):5.0f}cpu")
        print(f"{size:>9} | " + " | ".join(f"{c:>23}" for c in cells))
    print()
    print(f"fps = median of {args.repeats} repeats of wall-clock frames/s; Nx = ratio vs (a); "
          f"cpu = median process CPU ms per frame; (a) {args.baseline_frames} frames/repeat, "
          f"others {args.frames}")
    for size, res, _ in rows:
        print(f"  {size} raw fps: " + "; ".join(f"{k}: " + ", ".join(f"{x:.1f}" for x in v)
                                                for k, v in res.items()))


if __name__ == "__main__":
    main()
