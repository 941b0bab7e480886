"""``liptorch motion``: fit the PCA motion model (``liptorch-motion/1``) to a posture set."""
from __future__ import annotations

import time



def add_parser(sub) -> None:
    s = sub.add_parser("motion", help="fit the PCA motion model of a posture set")
    s.add_argument("postures", help="liptorch-postures/1 file (postures.npz)")
    s.add_argument("--components", type=int, default=12, help="number of PCA components P")
    s.add_argument("-o", "--output", required=True, help="motion.npz")
    s.set_defaults(func=run)


def run(a) -> None:
    from tqdm import tqdm

    from ..motion.pca import fit_motion, save_motion
    from ..io.outputs import check_output_file
    from ..io.postureset import load_postures

    check_output_file(a.output, arg="-o/--output", suffixes=(".npz",))
    t0 = time.perf_counter()
    # progress bars only on a terminal (disable=None), so piped stderr keeps one-line errors
    with tqdm(total=3, desc="motion", unit="step", leave=False, disable=None) as bar:
        bar.set_postfix_str("load")
        ps = load_postures(a.postures)
        bar.update()
        bar.set_postfix_str("PCA")
        m = fit_motion(ps, components=a.components)
        bar.update()
        bar.set_postfix_str("write")
        path = save_motion(m, a.output)
        bar.update()
    cum = m.cumulative_ratio()
    print(f"wrote {path}: {m.n_components} components of {m.n_postures} postures, "
          f"{m.n_vertices} vertices, {time.perf_counter() - t0:.1f} s")
    print("cumulative explained variance: " + " ".join(
        f"{p + 1}:{100 * float(c):.1f}%" for p, c in enumerate(cum)))
    print(f"contour reconstruction error: mean {m.contour_error_mm['mean']:.3f} mm, "
          f"max {m.contour_error_mm['max']:.3f} mm")
    if m.viseme_error_mm:
        print("viseme projection error (contour vertices, RMS / max mm): " + ", ".join(
            f"{name[len('viseme:'):]} {e['rms_mm']:.2f}/{e['max_mm']:.2f}"
            for name, e in m.viseme_error_mm.items()))
