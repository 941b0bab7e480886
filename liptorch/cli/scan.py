"""``liptorch scan``: virtual laser range scan of a mesh."""
from __future__ import annotations

import time

from ._common import check_number, check_seed, check_vec3, parse_vec3, MAX_NOISE_MM


def add_parser(sub) -> None:
    s = sub.add_parser("scan", help="virtual laser range scan of a mesh")
    s.add_argument("mesh")
    s.add_argument("-o", "--output", required=True,
                   help="scan.ply / .obj / .stl (triangulated) or scan.npz (range image)")
    s.add_argument("--axis-origin", type=parse_vec3, default=(0.0, 0.0, 0.0), metavar="X,Y,Z")
    s.add_argument("--axis-direction", type=parse_vec3, default=(0.0, 1.0, 0.0), metavar="X,Y,Z")
    s.add_argument("--front", type=parse_vec3, default=(0.0, 0.0, 1.0), metavar="X,Y,Z",
                   help="direction from the axis toward the face")
    s.add_argument("--dtheta-deg", type=float, default=0.7)
    s.add_argument("--dz-mm", type=float, default=0.6)
    s.add_argument("--noise-mm", type=float, default=0.1)
    s.add_argument("--rng-seed", "--seed", dest="rng_seed", type=int, default=0,
                   help="seed of the range noise (--seed is the old spelling)")
    s.add_argument("--units", default=None, choices=("auto", "mm", "cm", "m"),
                   help="units of the mesh's numbers (default mm; auto: from its extent)")
    s.set_defaults(func=run)


#: Output formats of `scan -o`: a triangulated mesh, or the range image itself.
SCAN_SUFFIXES = (".ply", ".obj", ".stl", ".npz")


def run(a) -> None:
    import numpy as np

    from ..io.outputs import atomic_path, check_output_file
    from ..fitting.scanio import read_mesh
    from ..sources.scanner import ScanSettings, virtual_scan

    out = check_output_file(a.output, arg="-o", suffixes=SCAN_SUFFIXES)
    check_vec3("--axis-origin", a.axis_origin)
    check_vec3("--axis-direction", a.axis_direction, nonzero=True)
    check_vec3("--front", a.front, nonzero=True)
    check_number("--dtheta-deg", a.dtheta_deg, 0.0, 90.0, lo_open=True)
    check_number("--dz-mm", a.dz_mm, 0.0, 1000.0, lo_open=True)
    check_number("--noise-mm", a.noise_mm, 0.0, MAX_NOISE_MM)
    check_seed("--rng-seed", a.rng_seed)
    mesh = read_mesh(a.mesh, "mesh", a.units or "mm", refuse_metres=a.units is None)
    settings = ScanSettings(axis_origin=a.axis_origin, axis_direction=a.axis_direction, front=a.front,
                            dtheta_deg=a.dtheta_deg, dz_mm=a.dz_mm, noise_mm=a.noise_mm, seed=a.rng_seed)
    t0 = time.perf_counter()
    image = virtual_scan(mesh, settings)
    if out.suffix.lower() == ".npz":
        image.save_npz(out)
    else:
        m = image.to_mesh()
        with atomic_path(out) as tmp:
            m.export(tmp, file_type=out.suffix.lower()[1:])
    hits = int((~np.isnan(image.r)).sum())
    print(f"wrote {out}: {image.r.shape[0]}×{image.r.shape[1]} rays, {hits} hits, {time.perf_counter() - t0:.2f} s")
