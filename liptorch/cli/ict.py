"""``liptorch ict``: an ICT Face Model face and its lip contours."""
from __future__ import annotations

import math

from ..errors import ConfigError
from ._common import check_seed, parse_expr, EXPR_RANGE


def add_parser(sub) -> None:
    s = sub.add_parser("ict", help="build an ICT Face Model face and its lip contours")
    s.add_argument("--npz", help="packed ict_face_dev.npz")
    s.add_argument("--facekit", help="ICT-FaceKit checkout (FaceXModel/*.obj)")
    s.add_argument("--identity-seed", "--seed", dest="identity_seed", type=int, default=None,
                   help="which ICT identity: a seed of the identity weights (0 or none: the neutral "
                        "identity; --seed is the old spelling)")
    s.add_argument("--expr", type=parse_expr, nargs="*", metavar="NAME=W",
                   help="expression weights in [0, 1] (ARKit blendshapes), e.g. jawOpen=0.3")
    s.add_argument("--pack", metavar="NPZ",
                   help="also write the loaded model as a packed npz (load it later with --npz)")
    s.add_argument("--raw-contours", action="store_true",
                   help="outer lip contours along mesh edges (the staircase) instead of the smooth "
                        "contour points (for comparison; pair with postures --raw-contours)")
    s.add_argument("-o", "--output", required=True, help="output folder")
    s.set_defaults(func=run)


def run(a) -> None:
    from ..io.outputs import check_output_dir, check_output_file, output_folder
    from ..geometry.contour_smoothing import ContourSmoothing
    from ..sources.ict import ICTModel, write_ict

    if (a.npz is None) == (a.facekit is None):
        raise ConfigError("ict: expected exactly one of --npz PATH or --facekit DIR")
    out = check_output_dir(a.output, arg="-o")
    for name in ("face.ply", "gt.ply", "contours.json"):
        check_output_file(out / name, arg="-o")
    pack = check_output_file(a.pack, arg="--pack", suffixes=(".npz",)) if a.pack else None
    check_seed("--identity-seed", a.identity_seed)
    expressions = {}
    for name, w in a.expr or []:
        if not (math.isfinite(w) and EXPR_RANGE[0] <= w <= EXPR_RANGE[1]):
            raise ConfigError(f"--expr {name}: expected a weight in [{EXPR_RANGE[0]:g}, {EXPR_RANGE[1]:g}] "
                              f"(ARKit blendshape weights), got {w!r}")
        if name in expressions:
            raise ConfigError(f"--expr: expected each expression once, got {name!r} twice")
        expressions[name] = w
    model = ICTModel.from_npz(a.npz) if a.npz else ICTModel.from_facekit(a.facekit)
    with output_folder(out):  # all files or none
        paths = write_ict(model, out, seed=a.identity_seed, expressions=expressions,
                          smoothing=ContourSmoothing(enabled=not a.raw_contours))
    if pack is not None:
        paths["pack"] = model.save_npz(pack)
    for k, p in paths.items():
        print(f"{k}: {p}")
