"""``liptorch speak``: lips from a transcript — a Praat TextGrid (as the Montreal Forced Aligner
writes it), an MBROLA ``.pho``, or a recording (``--audio``) and its words (``--text`` /
``--text-file``, aligned as ``liptorch align`` aligns them) — through viseme targets, Cohen & Massaro coarticulation and
requested closures (every bilabial sealed at its middle, through the whole phone when it lasts
≥ 3 frames; silences of 250 ms or more settle sealed), into a ``liptorch-frames/1`` file that lasts
the transcript's ``xmax`` and works with ``render`` and ``stimuli`` unchanged.

The report (``--report speak.json``) has the phone set detected, the phones read, the viseme of
every phone, the closures requested with the lip gap at each one's middle frame (mm, over the
middle third of the mouth, measured on the output lips), each labiodental with the lower lip's
distance from the upper incisors' edge at its middle (``liptorch.animation.labiodental``), the
max penetration and frames/s.
"""
from __future__ import annotations

import json
import time
from pathlib import Path


def add_parser(sub) -> None:
    from .align import add_text_arguments

    p = sub.add_parser("speak", help="animate the lips from a TextGrid or .pho transcript, or "
                                     "from a recording and its words (aligned)")
    p.add_argument("speaker", help="speaker file from `liptorch fit`")
    p.add_argument("motion", help="motion model from `liptorch motion`")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--textgrid", help="Praat TextGrid (long or short text format)")
    src.add_argument("--pho", help="MBROLA .pho file (SAMPA phones, durations in ms)")
    src.add_argument("--text", help="the words --audio says: aligned (liptorch align) and spoken")
    src.add_argument("--text-file", metavar="F", help="a UTF-8 file with the words --audio says")
    p.add_argument("--audio", metavar="WAV",
                   help="this utterance's recording (required with --text/--text-file, which "
                        "it aligns; otherwise noted in the report)")
    add_text_arguments(p, required=False)
    p.add_argument("--textgrid-out", metavar="OUT.TextGrid",
                   help="with --text/--text-file: also write the alignment there")
    p.add_argument("--tier", help="TextGrid tier (default: phones/phone/segments, else the only one)")
    p.add_argument("--fps", default="60", help="frame rate of the animation (default 60)")
    p.add_argument("--visemes", metavar="TABLE.json", help="viseme table overriding the default")
    p.add_argument("--rest", choices=("sealed", "open"), default="sealed",
                   help="long silences: lips sealed at rest (default) or left as the rest target")
    p.add_argument("--synth-seed", type=int, default=None,
                   help="the built-in synthetic speaker's seed (its motion model has no ICT "
                        "expression modes: targets come from its articulation parameters)")
    p.add_argument("-o", "--output", required=True, help="frames.npz")
    p.add_argument("--report", help="speak.json")
    p.set_defaults(func=run)


def run(a) -> None:
    from tqdm import tqdm

    from ..errors import ConfigError
    from ..fitting.speaker import load_speaker
    from ..io.outputs import check_output_file, output_group, write_text_atomic
    from ..speaking.framesfile import save_frames
    from ..speaking.utterance import SpeakSettings, speak
    from ..motion.pca import load_motion
    from ..speech.transcripts import read_transcript

    out = check_output_file(a.output, arg="-o/--output", suffixes=(".npz",))
    if a.report is not None:
        rep = check_output_file(a.report, arg="--report", suffixes=(".json",))
        if rep.resolve() == out.resolve():
            raise ConfigError(f"--report: expected another file than -o/--output, got {a.report}")
    if a.pho is not None and a.tier is not None:
        raise ConfigError("--tier: expected it with --textgrid, got --pho (a .pho file has no tiers)")
    aligning = a.text is not None or a.text_file is not None
    _check_alignment_arguments(a, aligning, out)
    if a.visemes is not None and not Path(a.visemes).is_file():
        raise ConfigError(f"--visemes: expected an existing JSON file, got {a.visemes!r}")
    settings = SpeakSettings(fps=_fps(a.fps), rest=a.rest, visemes=a.visemes, synth_seed=a.synth_seed)
    t0 = time.perf_counter()
    alignment = _alignment(a) if aligning else None
    if alignment is not None:
        transcript = alignment.transcript(str(a.audio))
    else:
        transcript = read_transcript(a.textgrid or a.pho, a.tier)
    speaker = load_speaker(a.speaker)
    motion = load_motion(a.motion)
    if not motion.has_expression_modes and a.synth_seed is None:
        raise ConfigError("--synth-seed: expected the synthetic speaker's seed, got none (the "
                          "motion model has no ICT expression modes, so the viseme targets "
                          "come from the synthetic speaker's articulation parameters)")
    with tqdm(unit="frame", desc="speak", disable=None) as bar:
        (utt,) = speak(speaker, motion, [transcript], settings, progress=bar.update)
    doc = {**utt.report, "frames_per_s": len(utt.lips) / (time.perf_counter() - t0),
           "source": str(a.textgrid or a.pho or a.audio)}
    if a.audio is not None:
        doc["audio"] = str(a.audio)
    if alignment is not None:
        doc["alignment"] = alignment.report
    with output_group():  # frames file and report appear together or not at all
        save_frames(utt.frames, out)
        if alignment is not None and a.textgrid_out is not None:
            alignment.write(a.textgrid_out)
        if a.report is not None:
            write_text_atomic(a.report, json.dumps(doc, indent=1) + "\n")
    gaps = [c["gap_mm"] for c in doc["closures"]]
    print(f"wrote {a.output}: {doc['frames']} frames at {settings.fps} fps ({doc['duration_s']:.2f} s), "
          f"{doc['phones']} phones ({doc['phoneset']}), {len(gaps)} closures sealed (gap at their "
          f"middle {max(gaps) if gaps else 0:.2f} mm at most), penetration "
          f"{doc['max_penetration_mm']:.3f} mm, {doc['frames_per_s']:.0f} frames/s")


def _check_alignment_arguments(a, aligning: bool, out) -> None:
    """--audio, --dictionary and --textgrid-out go with --text/--text-file as documented."""
    from pathlib import Path

    from ..errors import ConfigError
    from ..io.outputs import check_output_file

    if aligning and a.audio is None:
        raise ConfigError("--audio: expected the recording --text/--text-file says, got none")
    if a.audio is not None and not Path(a.audio).is_file():
        raise ConfigError(f"--audio: expected an existing sound file, got {a.audio!r}")
    if a.tier is not None and aligning:
        raise ConfigError("--tier: expected it with --textgrid, got --text/--text-file")
    for name, value in (("--dictionary", a.dictionary), ("--textgrid-out", a.textgrid_out)):
        if value is not None and not aligning:
            raise ConfigError(f"{name}: expected it with --text/--text-file, got "
                              f"{'--textgrid' if a.textgrid else '--pho'}")
    if a.textgrid_out is not None:
        tg = check_output_file(a.textgrid_out, arg="--textgrid-out", suffixes=(".TextGrid",))
        if tg.resolve() == out.resolve():
            raise ConfigError(f"--textgrid-out: expected another file than -o/--output, got "
                              f"{a.textgrid_out}")


def _alignment(a):
    """--audio aligned with --text/--text-file (:func:`liptorch.speech.align.align`)."""
    from tqdm import tqdm

    from ..speech.align import ALIGN_STEPS, align
    from .align import read_text_argument

    text = read_text_argument(a.text, a.text_file)
    with tqdm(total=ALIGN_STEPS, unit="step", desc="align", disable=None) as bar:
        return align(a.audio, text, a.dictionary, progress=bar.update)


def _fps(text: str):
    from ..io.rates import parse_fps

    return parse_fps(text, "--fps")
