"""``liptorch postures``: write a posture set (``liptorch-postures/1``) of an ICT speaker."""
from __future__ import annotations

import time

from tqdm import tqdm


def add_parser(sub) -> None:
    s = sub.add_parser("postures", help="write face postures of an ICT speaker (postures.npz)")
    src = s.add_mutually_exclusive_group(required=True)
    src.add_argument("--ict-npz", help="packed ICT Face Model npz (e.g. ict_face_dev.npz)")
    src.add_argument("--facekit", help="ICT-FaceKit checkout (FaceXModel/*.obj)")
    s.add_argument("--seed", type=int, default=None,
                   help="identity seed, as for `liptorch ict --seed` (0 or none: neutral identity)")
    s.add_argument("--count", type=int, default=200, help="number of postures (posture 0 is neutral)")
    s.add_argument("--rng-seed", type=int, default=None,
                   help="seed of the expression mixes (default: from --seed)")
    s.add_argument("-o", "--output", required=True, help="postures.npz")
    s.set_defaults(func=run)


def run(a) -> None:
    from ..errors import ConfigError
    from ..sources.ict import ICTModel
    from ..io.outputs import check_output_file
    from ..io.postureset import MAX_POSTURES_BYTES, save_postures
    from ..motion.postures import ict_postures

    check_output_file(a.output, arg="-o/--output", suffixes=(".npz",))
    if a.count < 1:
        raise ConfigError(f"--count: expected at least 1 posture, got {a.count}")
    t0 = time.perf_counter()
    model = ICTModel.from_npz(a.ict_npz) if a.ict_npz else ICTModel.from_facekit(a.facekit)
    limit = MAX_POSTURES_BYTES // (12 * model.n_vertices)
    if a.count > limit:
        raise ConfigError(f"--count: expected at most {limit} postures of the "
                          f"{model.n_vertices}-vertex face (the {MAX_POSTURES_BYTES >> 30} GiB "
                          f"limit of a posture set), got {a.count}")
    # progress bars only on a terminal (disable=None), so piped stderr keeps one-line errors
    with tqdm(total=a.count, unit="posture", desc="postures", leave=False, disable=None) as bar:
        ps = ict_postures(model, a.seed, a.count, rng_seed=a.rng_seed, progress=bar.update)
    path = save_postures(ps, a.output)
    size_mb = path.stat().st_size / 1e6
    active = (ps.expr_weights != 0).sum(axis=1)
    print(f"wrote {path}: {ps.n_postures} postures of {ps.n_vertices} vertices "
          f"(identity seed {a.seed}, {int(active[1:].min()) if ps.n_postures > 1 else 0}-"
          f"{int(active.max())} expressions each), {size_mb:.1f} MB, "
          f"{time.perf_counter() - t0:.1f} s")
