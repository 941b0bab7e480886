"""Shared fixtures: an analytic mouth on a cylinder, the ICT test data, the native kernel."""
from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The ICT test data: the mouth of the ICT Face Model Light, cropped from ict_face_dev.npz and
#: committed with the tests (tests/data/README.md; made by tests/data/make_ict_fixture.py).
ICT_NPZ = ROOT / "tests" / "data" / "ict_mouth.npz"


def require_ict() -> Path:
    """The ICT test data file (always there: it is part of the repository)."""
    if not ICT_NPZ.is_file():  # a broken checkout, not a missing optional download
        pytest.fail(f"ICT test data missing at {ICT_NPZ} (tests/data/make_ict_fixture.py makes it)")
    return ICT_NPZ


def require_native():
    """The native animation kernel; skipped only where there is no C compiler (a failure under
    CI=true, and wherever a compiler is found but the build fails)."""
    from liptorch.animation import native

    k = native.load()
    if k is None:
        why = native.unavailable_reason() or ""
        if "no C compiler" in why and os.environ.get("CI") != "true":
            pytest.skip(f"native kernel: {why}")
        pytest.fail(f"native kernel unavailable: {why}")
    return k


def ict_animation_rig(seed: int, postures: int = 40, components: int = 12) -> dict:
    """An ICT identity fitted to its virtual scan, and the motion PCA of its postures: model,
    identity weights w, contours, fit, motion."""
    from liptorch.geometry.contours import contours_from_dict
    from liptorch.fitting.fit import FitSettings, fit_speaker
    from liptorch.sources.ict import ICTModel, face_mesh, ict_contours
    from liptorch.sources.ict.faces import mouth_scan_settings
    from liptorch.motion.pca import fit_motion
    from liptorch.motion.postures import ict_postures
    from liptorch.sources.scanner import scan_mesh

    model = ICTModel.from_npz(require_ict())
    w = model.identity_weights(seed)
    verts = model.face(w, {})
    doc = ict_contours(model, verts)
    contours = contours_from_dict(doc)
    # the fit these rigs' probes were measured on (FitSettings' defaults before issue 20 item 3,
    # which moved the hidden half): the animation tests keep their lips whatever the fit defaults
    legacy = FitSettings(w_learned=0.002, w_conditional=0.0001, w_smooth_hidden=0.002)
    fit = fit_speaker(scan_mesh(face_mesh(model, verts), mouth_scan_settings(doc)), contours, settings=legacy)
    motion = fit_motion(ict_postures(model, seed, postures), components)
    return {"model": model, "w": w, "contours": contours, "fit": fit, "motion": motion}


def ict_cli_speaker(d: Path, visemes: bool = False) -> Path:
    """The fixture's ICT identity 3 the README's way, through the CLI, into folder ``d``:
    ``ict``, ``scan`` (axis at the contours' origin height), ``fit`` → ``speaker.pt``,
    ``postures --count 30`` (``--visemes`` if asked) and ``motion --components 10`` →
    ``motion.npz``.  Returns ``d``."""
    import json

    from liptorch.cli import main

    npz = require_ict()
    assert main(["ict", "--npz", str(npz), "--seed", "3", "-o", str(d / "ict")]) == 0
    origin_y = json.loads((d / "ict" / "contours.json").read_text())["axis"]["origin"][1]
    assert main(["scan", str(d / "ict" / "face.ply"), "-o", str(d / "scan.ply"),
                 "--axis-origin", f"0,{origin_y},0"]) == 0
    assert main(["fit", "--scan", str(d / "scan.ply"), "--contours", str(d / "ict" / "contours.json"),
                 "-o", str(d / "speaker.pt")]) == 0
    assert main(["postures", "--ict-npz", str(npz), "--seed", "3", "--count", "30",
                 *(["--visemes"] if visemes else []), "-o", str(d / "postures.npz")]) == 0
    assert main(["motion", str(d / "postures.npz"), "-o", str(d / "motion.npz"),
                 "--components", "10"]) == 0
    return d


#: the columns of a ``liptorch stimuli`` manifest
MANIFEST_HEADER = ("name", "frames", "speaker", "motion", "coeffs", "audio", "condition", "camera")


def write_manifest(path, rows, header=MANIFEST_HEADER) -> Path:
    """A stimuli manifest CSV at ``path``: the header, then the rows."""
    import csv

    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)
    return Path(path)


def read_index(out) -> dict:
    """``index.csv`` of a stimuli output folder, its rows by name."""
    import csv

    with open(Path(out) / "index.csv", newline="") as f:
        return {r["name"]: r for r in csv.DictReader(f)}


def rewrite_npz(src, dst, **changes):
    """Copy an .npz with ``changes``: None deletes a key, a callable maps the old array, anything
    else replaces it.  For the file-validation tests."""
    import numpy as np

    with np.load(src) as d:
        arrays = {k: d[k] for k in d.files}
    for k, v in changes.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v(arrays[k]) if callable(v) else v
    np.savez(dst, **arrays)
    return dst


def analytic_contours_doc(radius=80.0, half_width=25.0, upper=9.0, lower=11.0, bow=1.5, gap=1.5, n=41,
                          bulge=3.0) -> dict:
    """A mouth on a cylinder of the given radius about the y axis, face toward +z (mm)."""
    W = half_width / radius
    Wi = (half_width - 3.0) / radius

    def pt(th, z, r):
        return [r * math.sin(th), z, r * math.cos(th)]

    ths = [-W + 2 * W * i / (n - 1) for i in range(n)]
    thi = [-Wi + 2 * Wi * i / (n - 1) for i in range(n)]
    xu = lambda th: th / W  # noqa: E731
    r_o = lambda th: radius + bulge * (1 - xu(th) ** 2)  # noqa: E731
    return {
        "format": "liptorch-contours/1", "units": "mm",
        "axis": {"origin": [0.0, 0.0, 0.0], "direction": [0.0, 1.0, 0.0]},
        "outer_upper": [pt(t, upper * (1 - xu(t) ** 2) ** 0.8 - bow * math.exp(-(xu(t) / 0.12) ** 2), r_o(t)) for t in ths],
        "outer_lower": [pt(t, -lower * (1 - xu(t) ** 2) ** 0.9, r_o(t)) for t in ths],
        "inner_upper": [pt(t, gap * (1 - (t / Wi) ** 2), radius + bulge + 1) for t in thi],
        "inner_lower": [pt(t, -gap * (1 - (t / Wi) ** 2), radius + bulge + 1) for t in thi],
    }


@pytest.fixture
def contours_doc():
    return analytic_contours_doc()


@pytest.fixture(scope="session")
def gl():
    """The offscreen OpenGL backend; skipped where there is none, but a failure under CI=true."""
    from liptorch.errors import RenderError
    from liptorch.render.renderer import select_backend

    try:
        return select_backend()
    except RenderError as exc:
        if os.environ.get("CI") == "true":
            pytest.fail(f"no OpenGL backend under CI: {exc}")
        pytest.skip(f"no offscreen OpenGL backend: {exc}")
