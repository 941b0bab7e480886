"""Redraw the seed's Figures 4-8 on a real ICT face (close-ups of the mouth).

    PYOPENGL_PLATFORM=egl .venv/bin/python experiments/figures.py [--out renders/figures]

The face: ICT Face Model Light identity 3 with ``jawOpen`` 0.3 (tests/test_fit.py fits 0.15),
read from ``../shared/data/ict/ict_face_dev.npz`` relative to the repository root (never
copied).  Every figure uses the same camera: three-quarter view (45 deg toward the speaker's
left, 10 deg above), framed on the outer lip contour, so the inside of the mouth shows.

* fig4.png  the virtual laser range scan around the lips (liptorch.sources.scanner, 0.7 deg x 0.6 mm,
  0.1 mm noise): shaded (left) and wireframe (right, hidden lines removed), closer than the
  others so the scan's grid shows;
* fig5.png  the face mesh with its own lips (the ICT mesh as it is; its lip region in lip colour);
* fig6.png  the face without its lips + the basic lip model (outer contours only, seed 2.1);
* fig7.png  + thickness correction (planes turned to the inner contour, seed 2.2);
* fig8.png  + speaker adaptation (liptorch.fitting.fit.fit_speaker on the virtual scan, seed 3).

Figures 6-8 are composed with liptorch.render.compose.Composer exactly as the stimulus renderer does
(lip region cut out of the face, the lip model stitched in at the outer contour).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from liptorch.render.compose import Colors, Composer  # noqa: E402
from liptorch.io.outputs import atomic_path  # noqa: E402
from liptorch.speaking.framesfile import FramesFile, validate_frames  # noqa: E402
from liptorch.render.renderer import FaceRenderer, RenderPart, RenderSettings, select_backend  # noqa: E402

DATA = (ROOT / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz").resolve()
IDENTITY, EXPRESSIONS = 3, {"jawOpen": 0.3}
CAMERA = dict(camera="three-quarter", elevation_deg=10.0)
BACKGROUND = (0.22, 0.22, 0.25)


def save_png(img: np.ndarray, path: Path) -> None:
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(img).save(tmp, format="PNG")


def render(parts, verts, size, center, radius, **kw) -> np.ndarray:
    s = RenderSettings(width=size[0], height=size[1], target_center=center, target_radius=radius,
                       background=BACKGROUND, **CAMERA, **kw)
    with FaceRenderer(parts, s) as r:
        return r.render(verts)


def wireframe(faces: np.ndarray, verts: np.ndarray, size, center, radius,
              supersample: int = 3) -> np.ndarray:
    """Hidden-line wireframe: every triangle gets its own three vertices coloured with the
    barycentric basis (red, green, blue), rendered unlit and single-sampled with the depth test
    at ``supersample`` times the size; a pixel near an edge has one barycentric coordinate near
    0.  Dark lines on white, box-filtered down to ``size`` (antialiased lines)."""
    tri = np.asarray(faces, dtype=np.int64)
    v = np.asarray(verts, dtype=np.float32)[tri.reshape(-1)]
    bary = np.tile(np.eye(3, dtype=np.float32), (len(tri), 1))
    part = RenderPart(faces=np.arange(len(v)).reshape(-1, 3), colors=bary, double_sided=True,
                      name="wire")
    big = (size[0] * supersample, size[1] * supersample)
    img = render([part], [v], big, center, radius, shading="unlit", antialias=False)
    bg = np.round(np.asarray(BACKGROUND) * 255).astype(np.uint8)
    fg = np.any(img != bg, axis=2)
    edge = fg & (img.min(axis=2) < 30)
    out = np.full(img.shape, 255.0)
    out[fg] = (235, 235, 240)
    out[edge] = (30, 30, 60)
    h, w = size[1], size[0]
    out = out.reshape(h, supersample, w, supersample, 3).mean(axis=(1, 3))
    return np.round(out).astype(np.uint8)


def label(img: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw, ImageFont

    im = Image.fromarray(img)
    d = ImageDraw.Draw(im)
    font = ImageFont.load_default(size=13)
    x0, y0, x1, y1 = d.textbbox((5, 3), text, font=font)
    d.rectangle((0, 0, x1 + 5, y1 + 4), fill=(255, 255, 255))
    d.text((5, 3), text, fill=(0, 0, 0), font=font)
    return np.asarray(im)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "renders" / "figures")
    ap.add_argument("--size", default="480x360", help="WxH of each panel")
    args = ap.parse_args()
    size = tuple(int(x) for x in args.size.lower().split("x"))
    select_backend()
    t0 = time.perf_counter()

    import torch

    from liptorch.geometry.contours import contours_from_dict
    from liptorch.fitting.fit import fit_speaker
    from liptorch.sources.ict import ICTModel, face_mesh, ict_contours, lip_region_mask
    from liptorch.sources.ict.faces import mouth_scan_settings
    from liptorch.geometry.model import LipConfig, LipModel
    from liptorch.io.postureset import PATH_KEYS
    from liptorch.sources.scanner import scan_mesh

    if not DATA.is_file():
        sys.exit(f"error: ICT data not found at {DATA}")
    model = ICTModel.from_npz(DATA)
    verts = model.face(model.identity_weights(IDENTITY), EXPRESSIONS)   # (Vf, 3) mm
    doc = ict_contours(model, verts)
    contours = contours_from_dict(doc)
    scan_settings = mouth_scan_settings(doc, noise_mm=0.1, seed=1)
    scan = scan_mesh(face_mesh(model, verts), scan_settings)
    fit = fit_speaker(scan, contours)
    print(f"scan {len(scan.vertices)} vertices; fit median residual "
          f"{fit.report['residual_rms_mm_median']:.3f} mm "
          f"({fit.report['covered_sections']}/{fit.report['sections']} sections)")
    lip_model = LipModel(LipConfig())
    with torch.no_grad():
        lip_model.params.copy_(fit.params)

    frame = contours.frame
    axis = np.stack([frame.origin.numpy(), frame.up.numpy(), frame.front.numpy()])
    paths = model.lip_paths()

    def frames_file(stage: str) -> FramesFile:
        with torch.no_grad():
            mesh = lip_model(contours, stage)
        return validate_frames(FramesFile(
            lips=mesh.verts.numpy()[None].astype(np.float32),
            lip_faces=mesh.faces.numpy().astype(np.int32),
            region=mesh.region.numpy().astype(np.int32), lip=mesh.lip.numpy().astype(np.int32),
            section=mesh.section.numpy().astype(np.int32),
            lip_uv=mesh.uv.numpy().astype(np.float32), fps=1, time=np.zeros(1),
            coeffs=np.zeros((1, 1), np.float32), face_mean=verts.astype(np.float32),
            face_components=np.zeros((1,) + verts.shape, np.float32),
            face_faces=model.faces.astype(np.int32),
            paths={k: paths[k].astype(np.int32) for k in PATH_KEYS},
            face_region=model.regions["face"], regions=dict(model.regions), axis=axis,
            corrected=np.zeros(1, bool)), f"figure lips ({stage})")

    composers = {stage: Composer(frames_file(stage)) for stage in ("basic", "thickness",
                                                                     "adapted")}
    center, radius = composers["adapted"].framing("mouth")
    args.out.mkdir(parents=True, exist_ok=True)

    # Fig 4: the scan, shaded and wireframe
    sv = np.asarray(scan.vertices, dtype=np.float32)
    sf = np.asarray(scan.faces, dtype=np.int64)
    shaded = render([RenderPart(faces=sf, colors=(0.82, 0.80, 0.78), n_verts=len(sv),
                                double_sided=True, name="scan")], [sv], size, center,
                    0.75 * radius)
    wire = wireframe(sf, sv, size, center, 0.75 * radius)
    save_png(np.concatenate([label(shaded, "scan (shaded)"), label(wire, "scan (wireframe)")],
                            axis=1), args.out / "fig4.png")

    # Fig 5: the ICT mesh with its own lips
    col = Colors()
    base = np.tile(np.asarray(col.skin, np.float32), (model.n_vertices, 1))
    for name, c in (("mouth_socket", col.mouth_socket), ("teeth", col.teeth),
                    ("gums_tongue", col.gums_tongue)):
        a, b = model.regions[name]
        base[a:b] = c
    base[lip_region_mask(model)] = col.lips
    img5 = render([RenderPart(faces=model.faces, colors=base, name="ict")],
                  [verts.astype(np.float32)], size, center, radius)
    save_png(label(img5, "face mesh with its own lips"), args.out / "fig5.png")

    # Fig 6-8: face without lips + lip model
    titles = {"basic": ("fig6.png", "basic lip model"),
              "thickness": ("fig7.png", "+ thickness correction"),
              "adapted": ("fig8.png", "+ speaker adaptation")}
    for stage, (fname, title) in titles.items():
        comp = composers[stage]
        img = render(comp.parts(), comp.frame_verts(0), size, center, radius)
        save_png(label(img, title), args.out / fname)
    print(f"wrote {', '.join(f'fig{i}.png' for i in range(4, 9))} to {args.out} "
          f"({time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
