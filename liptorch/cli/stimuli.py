"""``liptorch stimuli``: every row of a manifest CSV to a stimulus video (see
:mod:`liptorch.stimuli.manifest` for the manifest columns, the conditions and ``index.csv``).

Rows may give a transcript (a TextGrid or ``.pho``) instead of coeffs, and blend two
transcripts into a visual continuum step (the ``transcript``, ``tier`` and ``blend`` columns);
``--speech-fps``, ``--rest``, ``--visemes`` and ``--synth-seed`` are ``liptorch speak``'s
options for those rows.

``--engine ray`` renders the rows as Ray tasks (:mod:`liptorch.stimuli.ray`): on the cluster
at ``--ray-address HOST:PORT`` (``ray start --head`` there), or on a local Ray runtime with
``--workers`` CPUs; the same videos, index.csv and resume as the serial engine (the default).
One progress bar counts the videos, with the frames rendered so far beside it.

Failed rows are printed (one line each, on stdout) and recorded in index.csv; the other rows are still
made; the exit status is 2 when any row failed.  A re-run skips the rows already made.

Stopped at any point (Ctrl-C, SIGTERM; exit 130/143), or with its Ray cluster lost (exit 2, one
line: ``error: the Ray cluster at HOST:PORT was lost (head raylet died); 1 made, 3 failed, 2 not
run; run again to resume``), the command leaves ``index.csv`` in the output folder listing every
manifest row (``ok``, ``error`` or ``not-run``) and exactly the finished videos in the folder,
even when the signal lands before the run began (:mod:`liptorch.stimuli.run`).
"""
from __future__ import annotations

from pathlib import Path


from .render import size


def add_parser(sub) -> None:
    p = sub.add_parser("stimuli", help="make the stimulus videos of a manifest CSV")
    p.add_argument("manifest", help="CSV: name,frames,speaker,motion,coeffs,audio,condition,camera "
                                    "[,transcript,tier,blend,text,recording]")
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
    p.add_argument("--dictionary", metavar="EXTRA.dict", default=None,
                   help="text rows: extra pronunciations (CMUdict lines, e.g. 'yknow Y AH N OW') "
                        "for every row's alignment")
    p.add_argument("--engine", choices=("serial", "ray"), default="serial",
                   help="serial: one row after another here (default); ray: rows as Ray tasks "
                        "(pip install liptorch[ray])")
    p.add_argument("--ray-address", metavar="HOST:PORT", default=None,
                   help="--engine ray: the Ray cluster's head (default: a local Ray runtime)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="--engine ray: rows rendered at once (default: every CPU)")
    p.add_argument("--max-retries", type=int, default=2, metavar="N",
                   help="--engine ray: retries of a row whose worker died (default 2)")
    p.add_argument("--gpus-per-row", type=float, default=0.0, metavar="G",
                   help="--engine ray: GPUs each row's task asks for (default 0: CPU rendering)")
    p.set_defaults(func=run)


def run(a) -> None:
    from ..io.outputs import Terminated
    from ..stimuli.index import write_start_index

    started = []
    try:
        _make(a, started)
    except (KeyboardInterrupt, Terminated):  # stopped before the run began: index.csv all the same
        if not started:
            write_start_index(a.manifest, a.output)
        raise


def _make(a, started: list) -> None:
    from tqdm import tqdm

    from ..io.outputs import check_output_dir
    from ..io.rates import parse_fps
    from ..errors import ConfigError, LiptorchError
    from ..speaking.utterance import SpeakSettings
    from ..stimuli import StimuliSettings, VideoSettings, make_stimuli, read_manifest
    from ._common import check_seed

    check_output_dir(a.output, arg="-o/--output")
    fps = None if a.fps is None else parse_fps(a.fps, "--fps")
    video = VideoSettings(width=a.size[0], height=a.size[1], camera=a.camera, framing=a.framing,
                          fps=fps)
    if a.visemes is not None and not Path(a.visemes).is_file():
        raise ConfigError(f"--visemes: expected an existing JSON file, got {a.visemes!r}")
    speak = SpeakSettings(fps=parse_fps(a.speech_fps, "--speech-fps"), rest=a.rest,
                          visemes=a.visemes, synth_seed=check_seed("--synth-seed", a.synth_seed))
    ray = _ray_settings(a)
    n_rows = len(read_manifest(a.manifest))
    bar = _SetBar(tqdm(total=n_rows, desc="stimuli", unit="video", disable=None))

    def on_row(entry, what: str) -> None:
        bar.row_done()
        if what == "error":  # on stdout: stderr keeps the run's one error line
            tqdm.write(f"failed {entry.name or '(no name)'}: {entry.error}")
        elif what == "skipped":
            tqdm.write(f"skipped {entry.name}: done ({entry.file}, sha256 {entry.sha256[:12]})")
        else:
            tqdm.write(f"made {entry.file}: {entry.frame_count} frames at {entry.fps} fps, "
                       f"{entry.duration_s} s, {entry.condition}")

    try:
        res = make_stimuli(a.manifest, a.output, StimuliSettings(video=video, speak=speak,
                                                                  dictionary=a.dictionary),
                           on_row=on_row, progress_factory=bar.frames, engine=a.engine, ray=ray,
                           on_start=started.append)
    except LiptorchError as exc:
        bar.close()
        _exit_if_cluster_lost(exc)
        raise
    finally:
        bar.close()
    print(f"{res.index_path}: {len(res.made)} made, {len(res.skipped)} skipped, "
          f"{len(res.failed)} failed")
    if res.failed:
        raise LiptorchError(f"stimuli: {len(res.failed)} of {len(res.rows)} rows failed "
                            f"({', '.join(n or '(no name)' for n in res.failed)}); see "
                            f"{res.index_path}")


def _exit_if_cluster_lost(exc) -> None:
    """A lost Ray cluster: print the one line and end the process now, with status 2.  Ray's
    own teardown of a driver whose raylet died (``ray.shutdown``, also run at exit) ends the
    process with status 1 and prints more lines after ours; index.csv is already written."""
    import os
    import sys

    from ..stimuli.ray import ClusterLostError

    if isinstance(exc, ClusterLostError):
        print(f"error: {exc}", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(2)


def _ray_settings(a):
    """``--engine ray``'s RaySettings (None for the serial engine, whose Ray options are
    refused); a bad value names its option."""
    from ..errors import ConfigError

    if a.engine == "ray":
        from ..stimuli.ray import RaySettings

        try:
            return RaySettings(address=a.ray_address, workers=a.workers,
                               max_retries=a.max_retries, gpus_per_row=a.gpus_per_row)
        except ConfigError as exc:  # name the option, not the field
            field, _, rest = str(exc).partition(":")
            raise ConfigError(f"--{'ray-address' if field == 'address' else field.replace('_', '-')}:"
                              f"{rest}") from None
    for flag, value, default in (("--ray-address", a.ray_address, None),
                                 ("--workers", a.workers, None),
                                 ("--max-retries", a.max_retries, 2),
                                 ("--gpus-per-row", a.gpus_per_row, 0.0)):
        if value != default:
            raise ConfigError(f"{flag}: expected it with --engine ray, got {flag} {value} "
                              f"with --engine {a.engine}")
    return None


class _SetBar:
    """One tqdm bar for the whole set: the videos done of all, the frames rendered in the
    postfix (make_stimuli's progress_factory is :meth:`frames`)."""

    def __init__(self, bar):
        self._bar = bar
        self._frames = 0

    def frames(self, name: str, total: int):
        def step(n: int) -> None:
            self._frames += n
            self._bar.set_postfix_str(f"{self._frames} frames", refresh=False)
            self._bar.refresh()

        return step

    def row_done(self) -> None:
        self._bar.update()

    def close(self) -> None:
        self._bar.close()
