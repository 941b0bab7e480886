"""``liptorch export``: the lip mesh of a speaker file at one stage."""
from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="write the lip mesh of a speaker file")
    p.add_argument("speaker", help="speaker file from `liptorch fit`")
    p.add_argument("--stage", choices=("basic", "thickness", "adapted"), default="adapted")
    p.add_argument("-o", "--output", required=True, help="lips.ply (with labels) or lips.obj (with UVs)")
    p.set_defaults(func=run)


def run(a) -> None:
    from ._common import print_mesh_summary
    from ..io.outputs import check_output_file
    from ..io.meshes import LIP_MESH_SUFFIXES, write_lip_mesh
    from ..fitting.speaker import load_speaker
    from ..geometry.model import lip_mesh_arrays

    out = check_output_file(a.output, arg="-o", suffixes=LIP_MESH_SUFFIXES)
    speaker = load_speaker(a.speaker)  # NaN params or contours, a zero axis: refused here
    mesh = speaker.model()(speaker.contours, a.stage)
    write_lip_mesh(out, lip_mesh_arrays(mesh))  # a non-finite mesh is refused, nothing written
    print_mesh_summary(mesh, out)
