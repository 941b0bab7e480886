"""Make the ICT Face Model Light that ships with liptorch (``liptorch/data/ict_light/``).

A compact build of the packed ICT Face Model Light (``../shared/data/ict/ict_face_dev.npz``,
USC ICT-FaceKit, MIT licence: its ``LICENSE`` is copied beside the files)::

    .venv/bin/python experiments/make_ict_light.py --npz ../shared/data/ict/ict_face_dev.npz

What is kept: the regions ``face``, ``mouth_socket``, ``gums_tongue`` and ``teeth`` and the
unnamed eye sockets (as a region ``eye_sockets``; every vertex; ``head_neck``, the back of the
head, is dropped: registration fits the face region, the renderer shows face, mouth and teeth), all 50 identity modes and all 53 expression
blendshapes (registration fits eyes and brows too).  Vertices are renumbered region by region in
their original order (``source_vertex_ids`` keeps the original numbers); triangles whose three
vertices are kept; the 68 landmarks (all in the face region).  Neutral positions float32,
identity and expression deltas rounded to 2⁻¹² cm (2.4 µm) and stored as float16 (error at most
about 5 µm on the identity modes, 11 µm on the largest expression deltas).

Files (each under the repository's 2 MB limit, deterministic bytes): ``base.npz`` (faces,
neutral, landmarks, regions, names), ``identity_a.npz`` / ``identity_b.npz`` (identity modes
0..24 / 25..49), ``expression.npz`` (the blendshapes), ``LICENSE``.
:func:`liptorch.sources.ict.packaged.load_packaged` reads them into an ``ICTModel``.
"""
from __future__ import annotations

import argparse
import io
import shutil
import sys
import zipfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from liptorch.io.outputs import atomic_path  # noqa: E402
from liptorch.sources.ict import ICTModel  # noqa: E402

KEEP = ("face", "mouth_socket", "gums_tongue", "teeth")
DELTA_STEP_CM = 2.0 ** -12
ZIP_DATE = (2024, 1, 1, 0, 0, 0)
OUT = ROOT / "liptorch" / "data" / "ict_light"


def to_float16(deltas: np.ndarray) -> np.ndarray:
    """Deltas (cm) rounded to multiples of 2⁻¹² cm, then float16."""
    return (np.round(deltas.astype(np.float64) / DELTA_STEP_CM) * DELTA_STEP_CM).astype(np.float16)


def write_npz(path: Path, arrays: dict) -> Path:
    """A compressed npz whose bytes depend only on the arrays (fixed zip dates, key order)."""
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w") as zf:
            for key, arr in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asarray(arr), allow_pickle=False)
                info = zipfile.ZipInfo(f"{key}.npy", date_time=ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue(), compresslevel=9)
    return path


def build(model: ICTModel) -> dict[str, dict]:
    """The arrays of the four files."""
    named = np.zeros(model.n_vertices, dtype=bool)
    for n in model.regions:
        named[model.region_vertices(n)] = True
    eyes = np.flatnonzero(~named)  # the unnamed eye sockets: kept as a region of their own
    parts = [model.region_vertices(n) for n in KEEP] + [eyes]
    ids = np.concatenate(parts)
    remap = np.full(model.n_vertices, -1, dtype=np.int64)
    remap[ids] = np.arange(len(ids))
    faces = model.faces[(remap[model.faces] >= 0).all(1)]
    lm = remap[model.landmarks68]
    if (lm < 0).any():
        raise SystemExit("a landmark lies outside the kept regions")
    regions, start = [], 0
    for part in parts:
        regions.append((start, start + len(part)))
        start += len(part)
    n_id = model.n_identity
    half = (n_id + 1) // 2
    idm = to_float16(model.identity_modes[:, ids])
    return {
        "base": {"faces": remap[faces].astype(np.int32), "neutral": model.neutral[ids].astype(np.float32),
                 "landmarks68": lm.astype(np.int32), "regions": np.array(regions, dtype=np.int32),
                 "region_names": np.array(KEEP + ("eye_sockets",)), "identity_names": np.array(model.identity_names),
                 "expression_names": np.array(model.expression_names), "units": np.array("cm"),
                 "source_vertex_ids": ids.astype(np.int32)},
        "identity_a": {"identity_modes": idm[:half]},
        "identity_b": {"identity_modes": idm[half:]},
        "expression": {"expression_modes": to_float16(model.expression_modes[:, ids])},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--npz", type=Path, required=True, help="the packed ict_face_dev.npz")
    ap.add_argument("-o", "--output", type=Path, default=OUT, help="output folder")
    a = ap.parse_args(argv)
    model = ICTModel.from_npz(a.npz)
    a.output.mkdir(parents=True, exist_ok=True)
    for name, arrays in build(model).items():
        p = write_npz(a.output / f"{name}.npz", arrays)
        print(f"{p}: {p.stat().st_size / 1e6:.2f} MB")
    lic = a.npz.parent / "LICENSE"
    if lic.is_file():
        shutil.copyfile(lic, a.output / "LICENSE")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
