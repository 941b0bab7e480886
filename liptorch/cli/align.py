"""``liptorch align AUDIO --text "words …" -o out.TextGrid``: forced alignment built in.

PocketSphinx's US English acoustic model and the CMU dictionary (both in its wheel: nothing is
downloaded) align the words with the recording; the TextGrid has a ``words`` and a ``phones``
tier (ARPAbet) as the Montreal Forced Aligner writes them, silences as empty intervals, ``xmax``
the recording's length, so ``speak --textgrid`` and everything that reads MFA output reads it.
Words the dictionaries lack are one error naming them (add them with ``--dictionary``, CMUdict
lines such as ``yknow Y AH N OW``); words that are not what the recording says are refused when
the alignment is implausible, unless ``--force`` (then written with a warning naming the
stretch).
"""
from __future__ import annotations


def add_text_arguments(p, required: bool) -> None:
    """--text / --text-file / --dictionary (shared with ``speak``)."""
    if required:
        src = p.add_mutually_exclusive_group(required=True)
        src.add_argument("--text", help='the words the recording says, e.g. "Don\'t break the glass!"')
        src.add_argument("--text-file", metavar="F", help="a UTF-8 file with the words")
    p.add_argument("--dictionary", metavar="EXTRA.dict",
                   help="extra pronunciations, CMUdict lines (e.g. 'yknow Y AH N OW'), looked "
                        "up before the shipped CMU dictionary")


def add_parser(sub) -> None:
    p = sub.add_parser("align", help="align a recording with its words (a TextGrid as MFA writes)")
    p.add_argument("audio", help="the recording: WAV (8/16/24/32-bit, float), FLAC or OGG, any rate")
    add_text_arguments(p, required=True)
    p.add_argument("--force", action="store_true",
                   help="write an implausible alignment anyway (with a warning naming the stretch)")
    p.add_argument("-o", "--output", required=True, help="out.TextGrid")
    p.set_defaults(func=run)


def read_text_argument(text: str | None, text_file: str | None) -> str:
    """The words of --text, or of --text-file (UTF-8)."""
    from pathlib import Path

    from ..errors import ConfigError

    if text is not None:
        return text
    p = Path(text_file)
    if not p.is_file():
        raise ConfigError(f"--text-file: expected an existing text file, got {text_file!r}")
    try:
        return p.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"--text-file: expected UTF-8 text, got {text_file!r} ({exc})") from None


def align_to_file(audio: str, text: str, dictionary: str | None, output, force: bool):
    """Align and write ``output`` (a TextGrid) → the Alignment; a forced implausible alignment
    prints one warning line per problem (stderr)."""
    import sys

    from tqdm import tqdm

    from ..speech.align import ALIGN_STEPS, AlignSettings, align

    with tqdm(total=ALIGN_STEPS, unit="step", desc="align", disable=None) as bar:
        result = align(audio, text, dictionary, AlignSettings(force=force), progress=bar.update)
    result.write(output)
    for problem in result.problems:
        print(f"warning: implausible alignment written anyway (--force): {problem.message}",
              file=sys.stderr)
    return result


def run(a) -> None:
    from ..io.outputs import check_output_file

    out = check_output_file(a.output, arg="-o/--output", suffixes=(".TextGrid",))
    text = read_text_argument(a.text, a.text_file)
    r = align_to_file(a.audio, text, a.dictionary, out, a.force)
    rep = r.report
    print(f"wrote {a.output}: {rep['words']} words, {rep['phones']} phones over "
          f"{r.xmax:.2f} s (score {rep['score_per_frame']:.1f} per frame, "
          f"{rep['seconds']:.2f} s to align)")
