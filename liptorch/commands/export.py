"""``liptorch export``: the lip mesh of a speaker file at one stage."""
from __future__ import annotations


def add_parser(sub) -> None:
    p = sub.add_parser("export", help="write the lip mesh of a speaker file")
    p.add_argument("speaker", help="speaker file from `liptorch fit`")
    p.add_argument("--stage", choices=("basic", "thickness", "adapted"), default="adapted")
    p.add_argument("-o", "--output", required=True, help="lips.ply (with labels) or lips.obj (with UVs)")
    p.set_defaults(func=run)


def run(a) -> None:
    from ..cli import _summary
    from ..meshio import lip_mesh_arrays, write_lip_mesh
    from ..speaker import load_speaker

    speaker = load_speaker(a.speaker)
    mesh = speaker.model()(speaker.contours, a.stage)
    write_lip_mesh(a.output, lip_mesh_arrays(mesh))
    _summary(mesh, a.output)
