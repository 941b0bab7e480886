"""Make ``tests/data/ict_mouth.npz``: the mouth of the ICT Face Model Light, for the test suite.

The tests need real lip geometry with an inside of the mouth, but not the whole 11 MB head.  This
script crops the packed ICT model (``ict_face_dev.npz``) or an ICT-FaceKit checkout to what the
tests use and writes it in the key layout of ``ict_face_dev.npz``, so that
:meth:`liptorch.sources.ict.ICTModel.from_npz` loads it as it is::

    python tests/data/make_ict_fixture.py --npz ../shared/data/ict/ict_face_dev.npz
    python tests/data/make_ict_fixture.py --facekit path/to/ICT-FaceKit \\
        --template ../shared/data/ict/ict_face_dev.npz

What is kept (see ``tests/data/README.md``):

* ``face``: every face vertex that the virtual scan of the mouth can see
  (:func:`liptorch.sources.ict.mouth_scan_settings`: θ ±60°, z ±40 mm about the lips' scanner axis) on
  identities 0..``--poses-identities``-1 as the crop poses them (their first
  ``--identity-modes`` weights), each neutral and with one kept
  :data:`liptorch.motion.postures.MOUTH_EXPRESSIONS` blendshape at its maximum (jawOpen 0.6),
  widened by ``--margin-deg`` (5) / ``--margin-mm`` (15, so that the renderer's framing of
  the mouth shows no edge of the crop): every face triangle that meets that window
  (by its (θ, z) bounding box) with its three corners.  That holds the lips with their lip paths
  (landmarks 48..67), the face boundary where the lips roll into the mouth socket, and the
  chin and nose tip.  The 68 landmark vertices are always kept: those outside the crop (eyes,
  brows, nose bridge) stay as vertices of no triangle, so every landmark index is valid
  and keeps its position.
* ``mouth_socket``: whole (it closes the open mouth for the renderer).
* ``teeth``: the teeth (connected components) whose centre lies within ``--teeth-mm`` (30) of
  the frontmost tooth point, the 20 front ones; ``gums_tongue``: its vertices within
  ``--tongue-mm`` (60) of its front, the front gums and the tongue's front two thirds (what an
  open mouth shows the front and three-quarter cameras).
* ``head_neck`` and the unnamed eye sockets are dropped (nothing of them is near the mouth).
* the first ``--identity-modes`` (10) identity modes (``ICTModel.identity_weights(seed)`` then
  draws that many numbers, the first ones of the full model's draw: the same person, truncated),
  and the 21 expression modes that :func:`liptorch.motion.postures.ict_postures` mixes
  (:data:`~liptorch.motion.postures.MOUTH_EXPRESSIONS` and ``mouthClose``; ``--expressions`` to choose
  others).

Vertices are renumbered region by region in their original order, so the regions are
contiguous ``[start, stop)`` ranges; triangles, landmarks and the extra key
``source_vertex_ids`` (the original index of every vertex) follow.  Identity and expression
deltas are stored as float16 (:func:`to_float16`: at most 4 µm from the float32 originals on
the identity modes, 11 µm on the largest expression deltas), the neutral face as float32.
The file is deterministic: the same input gives the same bytes (the zip entries carry a fixed
date, see :func:`write_npz`).
"""
from __future__ import annotations

import argparse
import io
import logging
import sys
import zipfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing liptorch
    sys.path.insert(0, str(ROOT))

from liptorch.errors import ConfigError, LiptorchError  # noqa: E402
from liptorch.io.outputs import atomic_path  # noqa: E402
from liptorch.sources.ict import ICTModel  # noqa: E402
from liptorch.sources.ict.lippaths import region_faces  # noqa: E402
from liptorch.motion.postures import MOUTH_EXPRESSIONS  # noqa: E402

OUT = HERE / "ict_mouth.npz"
#: key order of ict_face_dev.npz (its README), then the fixture's extra key
KEYS = ("faces", "neutral", "identity_modes", "identity_names", "expression_modes",
        "expression_names", "landmarks68", "regions", "region_names", "units",
        "source_vertex_ids")
KEEP_REGIONS = ("face", "mouth_socket", "gums_tongue", "teeth")
SCAN_THETA_DEG = 60.0  # liptorch.sources.ict.mouth_scan_settings
SCAN_Z_MM = 40.0
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
DELTA_STEP_CM = 2.0 ** -12  # 2.4 µm, see to_float16


def _poses(model: ICTModel, identities: int, identity_modes: int, expressions: list[str]
           ) -> list[np.ndarray]:
    """Posed faces (V, 3) mm over which the scan window is taken, as the crop can pose them:
    identities 0..N-1 (their first ``identity_modes`` weights), each neutral and with one of
    the ``expressions`` that are in :data:`MOUTH_EXPRESSIONS` at its maximum."""
    weights = np.zeros((1, model.n_expressions))
    for name, w in MOUTH_EXPRESSIONS.items():
        if name in expressions:
            weights = np.vstack([weights, model.expression_vector({name: w})])
    out = []
    for seed in range(identities):
        w = model.identity_weights(seed)
        w[identity_modes:] = 0.0
        out.extend(model.faces_from_weights(weights, w))
    return out


def face_crop(model: ICTModel, identities: int, identity_modes: int, expressions: list[str],
              margin_deg: float, margin_mm: float) -> np.ndarray:
    """Sorted face-region vertex ids of the crop: the corners of every face triangle whose
    (θ, z) bounding box meets the scan window (widened by the margins) in one of the poses.
    A ray at (θ, z) can only hit a triangle whose box holds (θ, z), so the crop keeps every
    triangle that the scan of those poses can see, the ones across the window's edge whole."""
    tris = region_faces(model, ["face"])
    keep = np.zeros(len(tris), dtype=bool)
    lm = model.landmarks68
    for v in _poses(model, identities, identity_modes, expressions):
        rel = v - np.array([0.0, v[lm[48:60], 1].mean(), 0.0])
        theta = np.degrees(np.arctan2(rel[:, 0], rel[:, 2]))[tris]  # (F, 3)
        z = rel[:, 1][tris]
        keep |= (theta.min(1) <= SCAN_THETA_DEG + margin_deg) \
            & (theta.max(1) >= -SCAN_THETA_DEG - margin_deg) \
            & (z.min(1) <= SCAN_Z_MM + margin_mm) & (z.max(1) >= -SCAN_Z_MM - margin_mm)
    return np.unique(tris[keep])


def front_crop(model: ICTModel, name: str, front_mm: float, by_component: bool) -> np.ndarray:
    """Vertex ids of region ``name`` within ``front_mm`` (depth, z) of its front; whole
    connected components (a tooth) judged by their centre when ``by_component``."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    ids = model.region_vertices(name)
    z = model.neutral[ids, 2].astype(np.float64) * 10.0
    if not by_component:
        return ids[z >= z.max() - front_mm]
    tris = region_faces(model, [name]) - ids[0]
    n = len(ids)
    adj = sp.coo_matrix((np.ones(2 * len(tris)), (np.r_[tris[:, 0], tris[:, 1]],
                                                 np.r_[tris[:, 1], tris[:, 2]])), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    centre = np.bincount(label, weights=z) / np.bincount(label)
    return ids[centre[label] >= z.max() - front_mm]


def crop(model: ICTModel, identity_modes: int, expressions: list[str], identities: int,
         margin_deg: float, margin_mm: float, teeth_mm: float, tongue_mm: float
         ) -> dict[str, np.ndarray]:
    """The fixture's arrays, keys :data:`KEYS`."""
    for name in KEEP_REGIONS:
        if name not in model.regions:
            raise ConfigError(f"model.regions: expected {list(KEEP_REGIONS)}, got "
                              f"{sorted(model.regions)}")
    if not 1 <= identity_modes <= model.n_identity:
        raise ConfigError(f"--identity-modes: expected 1..{model.n_identity}, got {identity_modes}")
    missing = [n for n in expressions if n not in model.expression_names]
    if missing:
        raise ConfigError(f"--expressions: expected names of the model, got unknown {missing}")
    parts = {
        "face": np.union1d(face_crop(model, identities, identity_modes, expressions,
                                     margin_deg, margin_mm), model.landmarks68),
        "mouth_socket": model.region_vertices("mouth_socket"),
        "gums_tongue": front_crop(model, "gums_tongue", tongue_mm, by_component=False),
        "teeth": front_crop(model, "teeth", teeth_mm, by_component=True),
    }
    f0, f1 = model.regions["face"]
    outside = parts["face"][(parts["face"] < f0) | (parts["face"] >= f1)]
    if len(outside):
        raise ConfigError(f"model.landmarks68: expected vertices of the face region "
                          f"[{f0}, {f1}), got {outside[:5].tolist()}")
    order = np.argsort([model.regions[n][0] for n in KEEP_REGIONS], kind="stable")
    names = [KEEP_REGIONS[i] for i in order]
    ids = np.concatenate([parts[n] for n in names])
    remap = np.full(model.n_vertices, -1, dtype=np.int64)
    remap[ids] = np.arange(len(ids))
    faces = remap[model.faces]
    faces = faces[(faces >= 0).all(axis=1)]
    bounds = np.cumsum([0] + [len(parts[n]) for n in names])
    ex = [model.expression_names.index(n) for n in expressions]
    return {
        "faces": faces.astype(np.int32),
        "neutral": model.neutral[ids].astype(np.float32),
        "identity_modes": to_float16(model.identity_modes[:identity_modes, ids]),
        "identity_names": np.array(model.identity_names[:identity_modes]),
        "expression_modes": to_float16(model.expression_modes[ex][:, ids]),
        "expression_names": np.array(expressions),
        "landmarks68": remap[model.landmarks68].astype(np.int32),
        "regions": np.stack([bounds[:-1], bounds[1:]], 1).astype(np.int32),
        "region_names": np.array(names),
        "units": np.array("cm"),
        "source_vertex_ids": ids.astype(np.int32),
    }


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    """A compressed ``.npz`` that is the same bytes for the same arrays.

    ``numpy.savez_compressed`` stamps each zip entry with the current time, so two runs differ;
    this writes the same ``<key>.npy`` entries (``numpy.lib.format``, deflate) in :data:`KEYS`
    order with a fixed date.  Written to a temporary name and renamed.
    """
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w") as zf:
            for key in KEYS:
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asarray(arrays[key]),
                                          allow_pickle=False)
                info = zipfile.ZipInfo(f"{key}.npy", date_time=ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                zf.writestr(info, buf.getvalue(), compresslevel=9)
    return path


def default_expressions(model: ICTModel) -> list[str]:
    """The blendshapes that :func:`liptorch.motion.postures.ict_postures` mixes, in model order."""
    used = {*MOUTH_EXPRESSIONS, "mouthClose"}
    return [n for n in model.expression_names if n in used]


def to_float16(deltas: np.ndarray) -> np.ndarray:
    """Deltas (cm) rounded to multiples of :data:`DELTA_STEP_CM`, then to float16.

    float16's own spacing reaches the step at 0.25 cm, so the step only clears low mantissa
    bits of the smaller deltas (which compresses them 20 % better); the error is at most half
    the step (1.2 µm) plus float16's half spacing (2.4 µm at the identity modes' 0.7 cm,
    10 µm at jawOpen's 4 cm).
    """
    return (np.round(deltas.astype(np.float64) / DELTA_STEP_CM) * DELTA_STEP_CM).astype(np.float16)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--npz", type=Path, help="the packed ict_face_dev.npz")
    src.add_argument("--facekit", type=Path, help="an ICT-FaceKit checkout (FaceXModel/ OBJs)")
    ap.add_argument("--template", type=Path,
                    help="with --facekit: a packed npz giving landmarks and regions")
    ap.add_argument("-o", "--output", type=Path, default=OUT)
    ap.add_argument("--identity-modes", type=int, default=10)
    ap.add_argument("--expressions", nargs="+",
                    help="default: the mouth and jaw blendshapes of ict_postures")
    ap.add_argument("--poses-identities", type=int, default=10,
                    help="identities 0..N-1 over which the scan window is taken")
    ap.add_argument("--margin-deg", type=float, default=5.0)
    ap.add_argument("--margin-mm", type=float, default=15.0,
                    help="15: the renderer's mouth framing shows no edge of the crop")
    ap.add_argument("--teeth-mm", type=float, default=30.0,
                    help="keep the teeth whose centre is this close to the front")
    ap.add_argument("--tongue-mm", type=float, default=60.0,
                    help="keep the gums_tongue vertices this close to its front")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.template is not None and args.facekit is None:
        ap.error("--template goes with --facekit")
    try:
        if args.npz is not None:
            model = ICTModel.from_npz(args.npz)
        else:
            model = ICTModel.from_facekit(args.facekit, template=args.template)
        arrays = crop(model, args.identity_modes, args.expressions or default_expressions(model),
                      args.poses_identities, args.margin_deg, args.margin_mm, args.teeth_mm,
                      args.tongue_mm)
        write_npz(args.output, arrays)
    except LiptorchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    regions = dict(zip(arrays["region_names"].tolist(), arrays["regions"].tolist()))
    print(f"wrote {args.output}: {args.output.stat().st_size} bytes, "
          f"{len(arrays['neutral'])} vertices, {len(arrays['faces'])} triangles, "
          f"{len(arrays['identity_names'])} identity and {len(arrays['expression_names'])} "
          f"expression modes, regions {regions}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
