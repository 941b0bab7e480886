"""The face/lip junction before and after the smooth contour cut (issue 12, item 4), on whole ICT
identities driven by the Live Link capture of ``tests/data/speech``.

For each identity and each variant (``raw``: the outer contours along mesh edges, the face cut
along whole triangles, ``ict``/``postures --raw-contours``; ``smooth``: the defaults), the README
route through the CLI into ``DIR/<seed>_<variant>/``: ``ict``, ``scan --noise-mm 0.1``, ``fit``,
``postures --count N``, ``motion --components 12``, ``animate --arkit CAPTURE --arkit-neutral
first``; then over every frame of ``frames.npz`` the measures of
:mod:`liptorch.render.junction` (gap between the lips' outer rim and the face's hole, the
shading step across it — the angle between the normals the renderer lights on either side —
and the crease, the same angle with every part's own normals, each in the middle and at the
corners; how far the outer contour runs back in θ), the time ``ict_postures`` takes
for the N postures with and without the contour points (their one-off computation apart), and
a figure ``DIR/junction_<seed>.png`` (raw above smooth, frames 0 and 150 at mouth framing).

    PYTHONPATH=. .venv/bin/python experiments/junction.py DIR [--npz ../shared/data/ict/ict_face_dev.npz]
        [--seeds 3,4242] [--count 200] [--reuse]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CAPTURE = ROOT / "tests" / "data" / "speech" / "livelink_capture_328.csv"


def route(npz: Path, seed: int, d: Path, raw: bool, count: int) -> Path:
    from liptorch.cli import main

    flag = ["--raw-contours"] if raw else []
    d.mkdir(parents=True, exist_ok=True)
    assert main(["ict", "--npz", str(npz), "--seed", str(seed), "-o", str(d / "ict"), *flag]) == 0
    origin_y = json.loads((d / "ict" / "contours.json").read_text())["axis"]["origin"][1]
    assert main(["scan", str(d / "ict" / "face.ply"), "-o", str(d / "scan.ply"), "--noise-mm", "0.1",
                 "--axis-origin", f"0,{origin_y},0"]) == 0
    assert main(["fit", "--scan", str(d / "scan.ply"), "--contours", str(d / "ict" / "contours.json"),
                 "-o", str(d / "speaker.pt")]) == 0
    assert main(["postures", "--ict-npz", str(npz), "--seed", str(seed), "--count", str(count),
                 "-o", str(d / "postures.npz"), *flag]) == 0
    assert main(["motion", str(d / "postures.npz"), "-o", str(d / "motion.npz"),
                 "--components", "12"]) == 0
    assert main(["animate", str(d / "speaker.pt"), str(d / "motion.npz"), "--arkit", str(CAPTURE),
                 "--arkit-neutral", "first", "-o", str(d / "frames.npz")]) == 0
    return d / "frames.npz"


def posture_times(npz: Path, seed: int, count: int) -> dict:
    from liptorch.geometry.contour_smoothing import ContourSmoothing
    from liptorch.motion.postures import ict_postures
    from liptorch.sources.ict import ICTModel
    from liptorch.sources.ict.smoothpaths import contour_points

    model = ICTModel.from_npz(npz)
    t0 = time.perf_counter()
    contour_points(model)
    once = time.perf_counter() - t0
    out = {"contour_points_once_s": once}
    for name, s in (("raw", ContourSmoothing(enabled=False)), ("smooth", ContourSmoothing())):
        best = min(_timed(lambda: ict_postures(model, seed, count, smoothing=s)) for _ in range(3))
        out[f"postures_{name}_s"] = best
    return out


def _timed(f) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def figure(dirs: dict, out: Path, frames=(0, 150)) -> None:
    """Rows raw / smooth, columns ``frames``: 960x720 renders at 0.6 x the mouth framing's radius,
    the middle 640x360 kept (README's renders/figures/junction_ict3.png)."""
    import numpy as np
    from PIL import Image

    from liptorch.render.compose import Composer
    from liptorch.speaking.framesfile import load_frames
    from liptorch.render.renderer import FaceRenderer, RenderSettings

    rows = []
    for variant in ("raw", "smooth"):
        comp = Composer(load_frames(dirs[variant] / "frames.npz"))
        c, r = comp.framing("mouth")
        s = RenderSettings(width=960, height=720, camera="front", target_center=c,
                           target_radius=0.6 * r)
        with FaceRenderer(comp.parts(), s) as ren:
            rows.append(np.concatenate([ren.render(comp.frame_verts(k), frame=k)[180:540, 160:800]
                                        for k in frames], 1))
    Image.fromarray(np.concatenate(rows, 0)).save(out)


def main() -> None:
    from liptorch.render.compose import Composer
    from liptorch.speaking.framesfile import load_frames
    from liptorch.render.junction import junction_report

    ap = argparse.ArgumentParser()
    ap.add_argument("dir", type=Path)
    ap.add_argument("--npz", type=Path, default=ROOT.parent / "shared" / "data" / "ict" / "ict_face_dev.npz")
    ap.add_argument("--seeds", default="3,4242")
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--reuse", action="store_true", help="measure the frames.npz already in DIR")
    a = ap.parse_args()
    results = {}
    for seed in (int(s) for s in a.seeds.split(",")):
        for variant in ("raw", "smooth"):
            d = a.dir / f"{seed}_{variant}"
            frames = d / "frames.npz" if a.reuse and (d / "frames.npz").is_file() else \
                route(a.npz, seed, d, variant == "raw", a.count)
            comp = Composer(load_frames(frames))
            rep = junction_report(comp)
            rep["cut"] = comp.topology.cut
            results[f"{seed} {variant}"] = rep
            print(seed, variant, json.dumps(rep), flush=True)
        figure({v: a.dir / f"{seed}_{v}" for v in ("raw", "smooth")}, a.dir / f"junction_{seed}.png")
        results[f"{seed} times"] = posture_times(a.npz, seed, a.count)
        print(seed, "times", json.dumps(results[f"{seed} times"]), flush=True)
    (a.dir / "junction.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
