"""``liptorch stimuli``: every row of a manifest CSV to a stimulus video (see
:mod:`liptorch.media.stimuli` for the manifest columns, the conditions and ``index.csv``).

Rows may give a transcript (a TextGrid or ``.pho``) instead of coeffs, and blend two
transcripts into a visual continuum step (the ``transcript``, ``tier`` and ``blend`` columns);
``--speech-fps``, ``--rest``, ``--visemes`` and ``--synth-seed`` are ``liptorch speak``'s
options for those rows.

Failed rows are printed (one line each, on stdout) and recorded in index.csv; the other rows are still
made; the exit status is 2 when any row failed.  A re-run skips the rows already made.
"""
from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from .render import size


def add_parser(sub) -> None:
    p = sub.add_parser("stimuli", help="make the stimulus videos of a manifest CSV")
    p.add_argument("manifest", help="CSV: name,frames,speaker,motion,coeffs,audio,condition,camera "
                                    "[,transcript,tier,blend]")
    p.add_argument("-o", "--output", required=True, help="output folder (videos + index.csv)")
    p.add_argument("--size", type=size, default=(640, 480), metavar="WxH")
    p.add_argument("--camera", choices=("front", "three-quarter", "profile"), default="front",
                   help="camera of rows with an empty camera column")
    p.add_argument("--framing", choices=("face", "mouth"), default="face")
    p.add_argument("--fps", default=None, help="output frame rate (default: each file's own)")
    p.add_argument("--speech-fps", default="60",
                   help="frame rate of the animations of transcript rows (default 60)")
    p.add_argument("--rest", choices=("sealed", "open"), default="sealed",
                   help="transcript rows' long silences: lips sealed at rest (default) or not")
    p.add_argument("--visemes", metavar="TABLE.json",
                   help="viseme table of transcript rows (overriding the default)")
    p.add_argument("--synth-seed", type=int, default=None,
                   help="the built-in synthetic speaker's seed, for transcript rows of a motion "
                        "model without ICT expression modes")
    p.set_defaults(func=run)


def run(a) -> None:
    from ..io.outputs import check_output_dir
    from ..io.rates import parse_fps
    from ..errors import ConfigError, LiptorchError
    from ..media.stimuli import StimuliSettings, VideoSettings, make_stimuli, read_manifest
    from ..media.utterance import SpeakSettings
    from ._common import check_seed

    check_output_dir(a.output, arg="-o/--output")
    fps = None if a.fps is None else parse_fps(a.fps, "--fps")
    video = VideoSettings(width=a.size[0], height=a.size[1], camera=a.camera, framing=a.framing,
                          fps=fps)
    if a.visemes is not None and not Path(a.visemes).is_file():
        raise ConfigError(f"--visemes: expected an existing JSON file, got {a.visemes!r}")
    speak = SpeakSettings(fps=parse_fps(a.speech_fps, "--speech-fps"), rest=a.rest,
                          visemes=a.visemes, synth_seed=check_seed("--synth-seed", a.synth_seed))
    n_rows = len(read_manifest(a.manifest))
    rows_bar = tqdm(total=n_rows, desc="stimuli", unit="video", disable=None)

    def frames_bar(name: str, total: int):
        return _Bar(tqdm(total=total, desc=name, unit="frame", leave=False, disable=None))

    def on_row(entry, what: str) -> None:
        rows_bar.update()
        if what == "error":  # on stdout: stderr keeps the run's one error line
            tqdm.write(f"failed {entry.name or '(no name)'}: {entry.error}")
        elif what == "skipped":
            tqdm.write(f"skipped {entry.name}: done ({entry.file}, sha256 {entry.sha256[:12]})")
        else:
            tqdm.write(f"made {entry.file}: {entry.frames} frames at {entry.fps} fps, "
                       f"{entry.duration_s} s, {entry.condition}")

    try:
        res = make_stimuli(a.manifest, a.output, StimuliSettings(video=video, speak=speak),
                           on_row=on_row,
                           progress_factory=frames_bar)
    finally:
        rows_bar.close()
    print(f"{res.index_path}: {len(res.made)} made, {len(res.skipped)} skipped, "
          f"{len(res.failed)} failed")
    if res.failed:
        raise LiptorchError(f"stimuli: {len(res.failed)} of {len(res.rows)} rows failed "
                            f"({', '.join(n or '(no name)' for n in res.failed)}); see "
                            f"{res.index_path}")


class _Bar:
    """A tqdm bar as the per-row progress callable of make_stimuli."""

    def __init__(self, bar):
        self._bar = bar

    def __call__(self, n: int) -> None:
        self._bar.update(n)

    def close(self) -> None:
        self._bar.close()
