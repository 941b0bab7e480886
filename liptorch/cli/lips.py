"""``liptorch lips``: the lip mesh of a contour file."""
from __future__ import annotations

from ._common import check_number, print_mesh_summary


def add_parser(sub) -> None:
    s = sub.add_parser("lips", help="build the lip mesh of a contour file")
    s.add_argument("--contours", required=True, help="liptorch-contours/1 JSON file")
    s.add_argument("--stage", choices=("basic", "thickness"), default="thickness")
    s.add_argument("--depth-mm", type=float, default=12.0, help="d_c of the depth model (8 < d_c < 20)")
    s.add_argument("--allow-any-depth", action="store_true", help="accept d_c outside (8, 20)")
    s.add_argument("-o", "--output", required=True, help="lips.ply (with labels) or lips.obj (with UVs)")
    s.set_defaults(func=run)


def run(a) -> None:
    from ..geometry.contours import load_contours
    from ..io.outputs import check_output_file
    from ..io.meshes import LIP_MESH_SUFFIXES, write_lip_mesh
    from ..geometry.model import LipConfig, LipModel, lip_mesh_arrays

    out = check_output_file(a.output, arg="-o", suffixes=LIP_MESH_SUFFIXES)
    check_number("--depth-mm", a.depth_mm, 0.0, 100.0, lo_open=True)
    contours = load_contours(a.contours)
    model = LipModel(LipConfig(depth_mm=a.depth_mm, allow_any_depth=a.allow_any_depth))
    mesh = model(contours, a.stage)
    write_lip_mesh(out, lip_mesh_arrays(mesh))
    print_mesh_summary(mesh, out)
