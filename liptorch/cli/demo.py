"""``liptorch demo``: a human face (the shipped ICT Face Model Light) says a sentence, end to end;
``--synthetic``: the synthetic speaker instead.

Without ``--textgrid`` it speaks the shipped ``liptorch/data/demo.TextGrid`` ("Pop may move five
wooden boats") with its synthesised voice; ``--textgrid FILE`` speaks another transcript
(TextGrid or ``.pho``), with ``--audio WAV`` (its recording) or else the synthesised voice.
"""
from __future__ import annotations

from ._common import check_seed


def add_parser(sub) -> None:
    s = sub.add_parser("demo", help="a human face (the shipped ICT face) says a sentence, end to end")
    s.add_argument("-o", "--output", default="renders/demo.mp4")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--textgrid", help="transcript to speak (TextGrid or .pho; default: the shipped "
                                      "demo.TextGrid)")
    s.add_argument("--tier", help="TextGrid tier (default: phones/phone/segments, else the only one)")
    s.add_argument("--audio", metavar="WAV", help="the transcript's recording (default: the "
                                                  "synthesised voice of the transcript)")
    s.add_argument("--fps", default="30", help="frame rate of the animation (default 30)")
    s.add_argument("--synthetic", action="store_true",
                   help="the synthetic speaker (its barrel-shaped head) instead of the ICT face")
    s.set_defaults(func=run)


def run(a) -> None:
    from ..demo import DemoSettings, run_demo
    from ..errors import ConfigError
    from ..io.outputs import check_output_dir, check_output_file
    from ..io.rates import parse_fps

    out = check_output_file(a.output, arg="-o", suffixes=(".mp4", ".mov"))
    check_output_file(out.with_name(out.stem + "_profile" + out.suffix), arg="-o")
    check_output_file(out.with_name(out.stem + "_contact_sheet.png"), arg="-o")
    check_output_dir(out.parent / "demo", arg="-o")
    check_seed("--seed", a.seed)
    if a.tier is not None and a.textgrid is None:
        raise ConfigError(f"--tier: expected it with --textgrid, got --tier {a.tier!r} alone")
    fps = parse_fps(a.fps, "--fps")
    try:
        settings = DemoSettings(output=out, seed=a.seed, textgrid=a.textgrid, tier=a.tier,
                                audio=a.audio, fps=fps, synthetic=a.synthetic)
    except ConfigError as exc:  # name the option, not the settings field
        msg = str(exc)
        for field in ("textgrid", "tier", "audio"):
            if msg.startswith(field + ":"):
                raise ConfigError(f"--{msg}") from None
        raise
    for line in run_demo(settings):
        print(line)
