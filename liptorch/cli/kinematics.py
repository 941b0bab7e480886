"""``liptorch kinematics``: an animation's lips against a talker's articulography.

    liptorch kinematics --ema TOKEN.mat --write-textgrid T.TextGrid --write-wav T.wav
    liptorch kinematics frames.npz --ema TOKEN.mat [--report k.json] [--plot k.png]
    liptorch kinematics frames.npz --ema TRACKS.csv --textgrid T.TextGrid ...

The first form writes the token's own alignment (an MFA-style TextGrid) and its audio, for
``liptorch speak``; the second compares the frames file with the talker
(:mod:`liptorch.speech.kinematics`: aperture r, closure onset/release errors, range ratio,
opening and closing speeds) and draws the Praat-style plot.  A CSV of sensor tracks has no
alignment: ``--textgrid`` gives it (it also overrides a .mat file's own).
"""
from __future__ import annotations

import json


def add_parser(sub) -> None:
    p = sub.add_parser("kinematics", help="compare an animation's lips with a talker's "
                                          "articulography (EMA .mat / CSV)")
    p.add_argument("frames", nargs="?", help="frames.npz from `liptorch speak`")
    p.add_argument("--ema", required=True, help="the talker's token: MVIEW .mat or a CSV of "
                                                "sensor tracks")
    p.add_argument("--textgrid", help="the alignment (default: the .mat file's own)")
    p.add_argument("--max-dropout-s", type=float, default=None,
                   help="longest sensor dropout interpolated (default 0.05 s)")
    p.add_argument("--write-textgrid", help="write the token's alignment as a TextGrid")
    p.add_argument("--write-wav", help="write the token's audio as a WAV")
    p.add_argument("--report", help="k.json")
    p.add_argument("--plot", help="k.png: the talker's aperture and liptorch's gap under the "
                                  "phone labels")
    p.set_defaults(func=run)


def run(a) -> None:
    from ..errors import ConfigError
    from ..io.outputs import check_output_file, output_group, write_text_atomic
    from ..sources.ema import EMASettings, read_ema
    from ..speech.kinematics import compare_frames, summary_line, token_transcript
    from ..speech.textgrid_writer import write_textgrid
    from ..speech.transcripts import read_transcript

    outs = {k: check_output_file(v, arg=f"--{k.replace('_', '-')}", suffixes=s)
            for k, v, s in (("write_textgrid", a.write_textgrid, (".TextGrid", ".textgrid")),
                            ("write_wav", a.write_wav, (".wav",)),
                            ("report", a.report, (".json",)), ("plot", a.plot, (".png",)))
            if v is not None}
    if a.frames is None and not ({"write_textgrid", "write_wav"} & set(outs)):
        raise ConfigError("frames: expected a frames.npz to compare, or --write-textgrid / "
                          "--write-wav, found neither")
    if a.frames is None and ({"report", "plot"} & set(outs)):
        raise ConfigError("--report/--plot: expected a frames.npz to compare, found none")
    settings = EMASettings() if a.max_dropout_s is None else EMASettings(a.max_dropout_s)
    token = read_ema(a.ema, settings)
    transcript = read_transcript(a.textgrid) if a.textgrid else None
    report = None
    if a.frames is not None:
        from ..speaking.framesfile import load_frames

        frames = load_frames(a.frames)
        report = compare_frames(frames, token, transcript)
    with output_group():
        if "write_textgrid" in outs:
            token_transcript(token)  # refuses a token without an alignment
            write_textgrid(outs["write_textgrid"], token.tiers(), token.duration_s)
        if "write_wav" in outs:
            token.write_wav(outs["write_wav"])
        if "report" in outs:
            write_text_atomic(outs["report"], json.dumps(report, indent=1) + "\n")
        if "plot" in outs:
            from ..speech.kinematics_plot import plot_kinematics

            plot_kinematics(frames, token, transcript or token_transcript(token), outs["plot"])
    for k, v in outs.items():
        print(f"{k.replace('_', ' ')}: {v}")
    if report is not None:
        print(summary_line(report))
