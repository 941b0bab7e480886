"""``liptorch postures``: write a posture set (``liptorch-postures/1``) of an ICT speaker.

``--visemes [TABLE.json]`` appends one posture per viseme target of the table (the default
table without a file: every class but ``rest``, the neutral posture 0; a user table's phones
with their own weights too), on the same identity, named ``viseme:<key>`` in the file and of
PCA weight ``--viseme-weight`` (default :data:`DEFAULT_VISEME_WEIGHT_SHARE` × ``--count``:
measured on the ICT Face Model Light, README "A real face").
"""
from __future__ import annotations

import math
import time
from pathlib import Path


#: default viseme posture weight, per random posture: W = 0.5 × count (100 for 200 postures)
DEFAULT_VISEME_WEIGHT_SHARE = 0.5


def add_parser(sub) -> None:
    s = sub.add_parser("postures", help="write face postures of an ICT speaker (postures.npz)")
    src = s.add_mutually_exclusive_group()
    src.add_argument("--ict-npz", help="packed ICT Face Model npz (e.g. ict_face_dev.npz; default "
                                       "with --identity-file: the model shipped with liptorch)")
    src.add_argument("--facekit", help="ICT-FaceKit checkout (FaceXModel/*.obj)")
    s.add_argument("--identity-seed", "--seed", dest="identity_seed", type=int, default=None,
                   help="which ICT identity, as for `liptorch ict --identity-seed` (0 or none: the "
                        "neutral identity; --seed is the old spelling)")
    s.add_argument("--identity-file", metavar="IDENTITY.json",
                   help="a registered talker (`liptorch register`'s identity.json): its identity and "
                        "face, in its scan's frame (instead of --seed)")
    s.add_argument("--count", type=int, default=200, help="number of postures (posture 0 is neutral)")
    s.add_argument("--rng-seed", type=int, default=None,
                   help="seed of the random expression mixes (default: from --identity-seed)")
    s.add_argument("--visemes", nargs="?", const="", default=None, metavar="TABLE.json",
                   help="append a posture per viseme target (the default table, or TABLE.json)")
    s.add_argument("--viseme-weight", type=float, default=None, metavar="W",
                   help="PCA weight of each viseme posture (default 0.5 x --count)")
    s.add_argument("--raw-contours", action="store_true",
                   help="outer lip contours along mesh edges instead of the smooth contour points "
                        "(for comparison; the speaker's contours must match: ict --raw-contours)")
    s.add_argument("-o", "--output", required=True, help="postures.npz")
    s.set_defaults(func=run)


def run(a) -> None:
    from tqdm import tqdm

    from ..errors import ConfigError
    from ..io.outputs import check_output_file
    from ..io.postureset import MAX_POSTURE_WEIGHT, MAX_POSTURES_BYTES, save_postures
    from ..geometry.contour_smoothing import ContourSmoothing
    from ..motion.postures import ict_postures

    check_output_file(a.output, arg="-o/--output", suffixes=(".npz",))
    if a.count < 1:
        raise ConfigError(f"--count: expected at least 1 posture, got {a.count}")
    table = None
    if a.visemes is not None:
        from ..speech.visemes import as_table

        if a.visemes and not Path(a.visemes).is_file():
            raise ConfigError(f"--visemes: expected an existing JSON file, got {a.visemes!r}")
        table = as_table(a.visemes or None)
    if a.viseme_weight is not None:
        if a.visemes is None:
            raise ConfigError(f"--viseme-weight: expected it with --visemes, got "
                              f"{a.viseme_weight:g} without")
        if not (math.isfinite(a.viseme_weight) and 0 < a.viseme_weight <= MAX_POSTURE_WEIGHT):
            raise ConfigError(f"--viseme-weight: expected a weight in (0, "
                              f"{MAX_POSTURE_WEIGHT:g}], got {a.viseme_weight:g}")
    if a.identity_file is None and a.ict_npz is None and a.facekit is None:
        raise ConfigError("postures: expected one of --ict-npz PATH or --facekit DIR (or "
                          "--identity-file IDENTITY.json)")
    if a.identity_file is not None and a.identity_seed is not None:
        raise ConfigError(f"--identity-seed: expected no identity seed with --identity-file, got {a.identity_seed}")
    t0 = time.perf_counter()
    from .register import load_model

    model = load_model(a.ict_npz, a.facekit)
    ident = None
    if a.identity_file is not None:
        from ..registration.files import read_identity

        ident = read_identity(a.identity_file, model)
    limit = MAX_POSTURES_BYTES // (12 * model.n_vertices)
    if table is not None:
        limit -= len(table.target_keys()) - 1
    if a.count > limit:
        raise ConfigError(f"--count: expected at most {limit} postures of the "
                          f"{model.n_vertices}-vertex face (the {MAX_POSTURES_BYTES >> 30} GiB "
                          f"limit of a posture set), got {a.count}")
    # progress bars only on a terminal (disable=None), so piped stderr keeps one-line errors
    with tqdm(total=a.count, unit="posture", desc="postures", leave=False, disable=None) as bar:
        ps = ict_postures(model, a.identity_seed, a.count, rng_seed=a.rng_seed, progress=bar.update,
                          smoothing=ContourSmoothing(enabled=not a.raw_contours),
                          identity_weights=None if ident is None else ident.identity,
                          offsets_mm=None if ident is None else ident.offsets)
    if ident is not None:
        from ..registration.files import posed_postures

        ps = posed_postures(ps, ident.pose)
    n_random = ps.n_postures
    if table is not None:
        from ..speech.visemes import append_visemes, viseme_postures

        weight = a.viseme_weight if a.viseme_weight is not None \
            else DEFAULT_VISEME_WEIGHT_SHARE * a.count
        ps = append_visemes(ps, viseme_postures(ps, table), weight)
    path = save_postures(ps, a.output)
    size_mb = path.stat().st_size / 1e6
    active = (ps.expr_weights[:n_random] != 0).sum(axis=1)
    visemes = ""
    if table is not None:
        visemes = (f" + {ps.n_postures - n_random} viseme postures of weight "
                   f"{float(ps.weights[-1]):g}")
    print(f"wrote {path}: {n_random} postures{visemes} of {ps.n_vertices} vertices "
          f"({'identity ' + str(a.identity_file) if ident is not None else f'identity seed {a.identity_seed}'}, {int(active[1:].min()) if n_random > 1 else 0}-"
          f"{int(active.max())} expressions each), {size_mb:.1f} MB, "
          f"{time.perf_counter() - t0:.1f} s")
