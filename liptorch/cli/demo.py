"""``liptorch demo``: the built-in synthetic speaker end to end."""
from __future__ import annotations

from ._common import check_seed


def add_parser(sub) -> None:
    s = sub.add_parser("demo", help="the built-in synthetic speaker end to end")
    s.add_argument("-o", "--output", default="renders/demo.mp4")
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(func=run)


def run(a) -> None:
    from ..demo import DemoSettings, run_demo
    from ..io.outputs import check_output_dir, check_output_file

    out = check_output_file(a.output, arg="-o", suffixes=(".mp4", ".mov"))
    check_output_file(out.with_name(out.stem + "_profile" + out.suffix), arg="-o")
    check_output_file(out.with_name(out.stem + "_contact_sheet.png"), arg="-o")
    check_output_dir(out.parent / "demo", arg="-o")
    check_seed("--seed", a.seed)
    for line in run_demo(DemoSettings(output=out, seed=a.seed)):
        print(line)
