"""One stimulus video: a frames file rendered and encoded (camera, fps, audio, conditions):
:func:`render_video`, the step every row of a stimulus set goes through
(:mod:`liptorch.stimuli`), and ``liptorch render``.

Timing
------
Video frame ``j`` is shown at ``j / fps`` s (:mod:`liptorch.video.writer`).  With the file's own rate
(``VideoSettings.fps`` None) video frame ``j`` is animation frame ``j``.  With another rate the
animation is **resampled by nearest time**: video frame ``j`` (at ``t_j = j / fps`` after the
first frame) shows the animation frame ``k`` whose ``time[k] − time[0]`` is nearest to ``t_j``
(the earlier one on a tie), for ``j = 0 .. round(T · fps / fps_file) − 1`` (the same duration;
frames are repeated or dropped, never interpolated, so every shown mouth is a real model
frame).  The audio's sample 0 plays at ``audio_offset_ms`` after video frame 0 (positive: the
audio lags), exactly as :class:`liptorch.video.writer.VideoWriter` lays it out.
"""
from __future__ import annotations

import logging
import os
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..errors import ConfigError, RenderError
from ..io.outputs import TMP_PREFIX, check_output_dir, check_output_file, signals_deferred, sweep_stale
from ..io.rates import MAX_FRAMES
from ..render.cameras import CAMERAS
from ..speaking.framesfile import FramesFile, load_frames

log = logging.getLogger(__name__)

__all__ = ["CAMERAS", "VideoResult", "VideoSettings", "output_frame_map", "render_video"]




# --------------------------------------------------------------------------------------------
# one video
# --------------------------------------------------------------------------------------------

X264_PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")


@dataclass
class VideoSettings:
    """How :func:`render_video` renders and encodes one video.

    width, height: pixels (even, for H.264).  camera: ``front`` / ``three-quarter`` /
    ``profile`` (or anything :class:`liptorch.render.renderer.RenderSettings` accepts).  framing:
    ``"face"`` (the whole scanned face) or ``"mouth"`` (a close-up), from the mean face so the
    view never moves.  fps: output rate (None = the file's; another rate resamples by nearest
    time, see the module docstring).  audio: a WAV path or ``(samples, rate)``; None = no audio
    track.  audio_offset_ms: when the audio's sample 0 plays after video frame 0 (> 0: lags).
    png_dir: also write every frame as ``png_dir/frame_000000.png`` ... (replacing an older
    sequence there once the render succeeded).  static_frame: show this animation frame in every
    video frame (the audio-only condition), None = animate.  antialias, crf, preset: see
    :class:`~liptorch.render.renderer.RenderSettings` and :class:`~liptorch.video.writer.VideoWriter`.
    """

    width: int = 640
    height: int = 480
    camera: Any = "front"
    framing: str = "face"
    fps: Any = None
    audio: Any = None
    audio_offset_ms: float = 0.0
    png_dir: str | os.PathLike | None = None
    static_frame: int | None = None
    antialias: bool = True
    crf: int = 18
    preset: str = "veryfast"
    elevation_deg: float = 0.0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 2 <= v <= 8192:
                raise ConfigError(f"{name}: expected an integer in 2..8192, got {v!r}")
        from ..render.scene import MAX_PIXELS
        from ..render.renderer import RenderSettings
        from ..settings import check_bool, check_choice, check_float, check_int

        if self.width * self.height > MAX_PIXELS:
            raise ConfigError(f"width × height: expected at most {MAX_PIXELS} pixels (7680 × 4320), "
                              f"got {self.width} × {self.height}")
        if self.framing not in ("face", "mouth"):
            raise ConfigError(f"framing: expected 'face' or 'mouth', got {self.framing!r}")
        # a minute either way: more is no asynchrony condition, and the silence padding grows
        self.audio_offset_ms = check_float("audio_offset_ms", self.audio_offset_ms, -60000.0, 60000.0)
        self.elevation_deg = check_float("elevation_deg", self.elevation_deg, -89.0, 89.0)
        RenderSettings(camera=self.camera)  # the camera as RenderSettings checks it
        self.antialias = check_bool("antialias", self.antialias)
        self.crf = check_int("crf", self.crf, 0, 51)
        self.preset = check_choice("preset", self.preset, X264_PRESETS)
        if not (self.audio is None or isinstance(self.audio, (str, os.PathLike))
                or (isinstance(self.audio, tuple) and len(self.audio) == 2)):
            raise ConfigError(f"audio: expected None, a WAV path or a (samples, rate) tuple, "
                              f"got {type(self.audio).__name__}")
        if not (self.png_dir is None or isinstance(self.png_dir, (str, os.PathLike))):
            raise ConfigError(f"png_dir: expected None or a directory path, got {type(self.png_dir).__name__}")
        if self.static_frame is not None and (isinstance(self.static_frame, bool) or not
                                              isinstance(self.static_frame, (int, np.integer))
                                              or self.static_frame < 0):
            raise ConfigError(f"static_frame: expected None or a frame index >= 0, "
                              f"got {self.static_frame!r}")
        if self.fps is not None:
            from ..io.rates import parse_fps

            self.fps = parse_fps(self.fps)


@dataclass
class VideoResult:
    """What :func:`render_video` made: ``path`` (None with PNGs only), ``frames`` written,
    ``fps``, ``duration_s`` (frames / fps), ``audio_offset_ms`` (None without audio),
    ``source_frames`` (T), ``render_s`` wall time and ``render_fps`` frames per second of
    rendering + encoding, ``png_paths``."""

    path: Path | None
    frames: int
    fps: Fraction
    duration_s: float
    audio_offset_ms: float | None
    source_frames: int
    render_s: float
    render_fps: float
    png_paths: list[Path] = field(default_factory=list)


def output_frame_map(time: np.ndarray, fps_in: Fraction, fps_out: Fraction) -> np.ndarray:
    """Animation frame shown in each video frame: ``(N,) int64`` (module docstring).

    ``time: (T,)`` s of the animation frames; ``N = T`` when the rates are equal (the identity),
    else ``round(T · fps_out / fps_in)`` video frames resampled by nearest time.
    """
    t = np.asarray(time, dtype=np.float64) - float(time[0])
    n_in = len(t)
    if fps_out == fps_in:
        return np.arange(n_in, dtype=np.int64)
    n_out = max(1, round(Fraction(n_in) * fps_out / fps_in))
    if n_out > MAX_FRAMES:
        raise ConfigError(f"fps: {fps_out} fps makes {n_out} video frames of the {n_in} "
                          f"animation frames at {fps_in} fps, more than the limit of {MAX_FRAMES}")
    tj = np.arange(n_out, dtype=np.float64) * (fps_out.denominator / fps_out.numerator)
    right = np.clip(np.searchsorted(t, tj, side="left"), 0, n_in - 1)
    left = np.clip(right - 1, 0, n_in - 1)
    tie = 1e-6 * float(fps_out.denominator / fps_out.numerator)  # float noise in the times
    take_left = np.abs(tj - t[left]) <= np.abs(t[right] - tj) + tie
    return np.where(take_left, left, right).astype(np.int64)


def _as_frames(frames_file) -> FramesFile:
    if isinstance(frames_file, FramesFile):
        return frames_file
    if isinstance(frames_file, (str, os.PathLike)):
        return load_frames(frames_file)
    raise ConfigError(f"frames_file: expected a FramesFile or a path, got "
                      f"{type(frames_file).__name__}")


def _replace_png_dir(tmp_dir: Path, target: Path, n: int) -> list[Path]:
    """Move ``tmp_dir/frame_*.png`` into ``target`` and drop older frames beyond ``n``."""
    target.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(n):
        name = f"frame_{k:06d}.png"
        os.replace(tmp_dir / name, target / name)
        paths.append(target / name)
    keep = set(paths)
    for old in target.glob("frame_*.png"):
        if old not in keep:
            old.unlink()
    tmp_dir.rmdir()
    return paths


def _check_outputs(s: VideoSettings, out_path) -> None:
    """The settings and output paths of :func:`render_video` (ConfigError naming them)."""
    if out_path is None and s.png_dir is None:
        raise ConfigError("out_path: expected a .mp4/.mov path (or settings.png_dir), got None")
    if s.width % 2 or s.height % 2:
        raise ConfigError(f"size: expected an even width and height for H.264, got "
                          f"{s.width}x{s.height}")
    if out_path is not None:
        check_output_file(out_path, arg="out_path", suffixes=(".mp4", ".mov"))
    if s.png_dir is not None:
        check_output_dir(s.png_dir, arg="png_dir")
        if out_path is not None and Path(s.png_dir).resolve() == Path(out_path).resolve():
            raise ConfigError(f"png_dir: expected another path than the video, got {s.png_dir}")


def _video_frames(s: VideoSettings, ff: FramesFile, fps_out: Fraction) -> np.ndarray:
    """The animation frame of every video frame (the static frame throughout for
    ``static_frame``), checked against :data:`MAX_FRAMES`."""
    frame_map = output_frame_map(ff.time, ff.fps, fps_out)
    if s.static_frame is not None:
        if s.static_frame >= ff.n_frames:
            raise ConfigError(f"static_frame: expected a frame in 0..{ff.n_frames - 1}, "
                              f"got {s.static_frame}")
        frame_map = np.full(len(frame_map), s.static_frame, dtype=np.int64)
    n = len(frame_map)
    if n > MAX_FRAMES:
        raise ConfigError(f"fps: {fps_out} fps makes {n} video frames of the {ff.n_frames} "
                          f"animation frames, more than the limit of {MAX_FRAMES}")
    return frame_map


def render_video(frames_file: FramesFile | str | os.PathLike, out_path: str | os.PathLike | None,
                 settings: VideoSettings | None = None,
                 progress: Callable[[int], None] | None = None) -> VideoResult:
    """Render a frames file to ``out_path`` (``.mp4`` H.264 + AAC, or ``.mov`` H.264 + PCM).

    ``frames_file``: a :class:`~liptorch.speaking.framesfile.FramesFile` or its path.  ``out_path`` may be
    None when ``settings.png_dir`` is set (PNGs only).  ``progress(n)`` is called after every
    ``n`` frames.  A :class:`RenderError` (naming the frame) stops the video: nothing appears at
    ``out_path`` (atomic output) and a PNG sequence is not touched either.
    """
    from ..render.compose import Composer
    from ..render.renderer import RenderSettings

    s = settings if settings is not None else VideoSettings()
    if not isinstance(s, VideoSettings):
        raise ConfigError(f"settings: expected a VideoSettings, got {type(s).__name__}")
    _check_outputs(s, out_path)
    ff = _as_frames(frames_file)
    fps_out = s.fps if s.fps is not None else ff.fps
    frame_map = _video_frames(s, ff, fps_out)
    composer = Composer(ff)
    center, radius = composer.framing(s.framing)
    rs = RenderSettings(width=s.width, height=s.height, camera=s.camera, target_center=center,
                        target_radius=radius, antialias=s.antialias,
                        elevation_deg=s.elevation_deg)
    n = len(frame_map)
    duration = float(Fraction(n) / fps_out)
    if s.audio is not None and out_path is not None and s.audio_offset_ms / 1000.0 >= duration:
        raise ConfigError(f"audio_offset_ms: {s.audio_offset_ms:g} ms starts the audio at or "
                          f"after the end of the {duration:.3f} s video")
    t0 = time.perf_counter()
    resampled = s.static_frame is not None or fps_out != ff.fps
    pngs = _render_frames(composer, rs, s, frame_map, out_path, fps_out, duration, resampled,
                          progress)
    dt = time.perf_counter() - t0
    result = VideoResult(path=None if out_path is None else Path(out_path), frames=n, fps=fps_out,
                         duration_s=float(Fraction(n) / fps_out),
                         audio_offset_ms=None if s.audio is None or out_path is None
                         else float(s.audio_offset_ms),
                         source_frames=ff.n_frames, render_s=dt, render_fps=n / max(dt, 1e-9),
                         png_paths=pngs)
    log.info("rendered %d frames (%s fps) in %.2f s (%.1f frames/s) to %s", n, fps_out, dt,
             result.render_fps, out_path if out_path is not None else s.png_dir)
    return result


def _render_frames(composer, rs, s: VideoSettings, frame_map: np.ndarray, out_path,
                   fps_out: Fraction, duration: float, resampled: bool,
                   progress: Callable[[int], None] | None) -> list[Path]:
    """Render every video frame of ``frame_map`` into the video writer (and the PNG sequence);
    returns the PNG paths (empty without ``png_dir``)."""
    import shutil
    import tempfile

    from PIL import Image

    from ..render.renderer import FaceRenderer
    from ..video.writer import VideoWriter

    n = len(frame_map)
    with ExitStack() as stack:
        png_tmp = None
        if s.png_dir is not None:  # a hidden temporary folder (fileio's), removed on any failure
            parent = Path(s.png_dir).parent
            parent.mkdir(parents=True, exist_ok=True)
            sweep_stale(parent)
            with signals_deferred():  # a signal between the two would leak the folder
                png_tmp = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{os.getpid()}-", dir=parent))
                stack.callback(shutil.rmtree, png_tmp, True)
        renderer = stack.enter_context(FaceRenderer(composer.parts(), rs))
        writer = None
        if out_path is not None:  # closed (or, on an exception, aborted) before the renderer
            writer = stack.enter_context(
                VideoWriter(out_path, fps=fps_out, audio=s.audio,
                            audio_offset_ms=s.audio_offset_ms, crf=s.crf, preset=s.preset,
                            duration_s=duration))
        last_k, img = -1, None
        for j, k in enumerate(frame_map.tolist()):
            if k != last_k:
                try:
                    img = renderer.render(composer.frame_verts(k), frame=k)
                except RenderError as exc:
                    if not resampled:
                        raise
                    raise RenderError(f"video frame {j} (animation frame {k}): "
                                      f"{exc}") from exc
                last_k = k
            if writer is not None:
                writer.write(img)
            if png_tmp is not None:
                Image.fromarray(img).save(png_tmp / f"frame_{j:06d}.png", format="PNG")
            if progress is not None:
                progress(1)
        if writer is not None:
            writer.close()  # the video is in place before the PNGs replace an older sequence
        return _replace_png_dir(png_tmp, Path(s.png_dir), n) if png_tmp is not None else []
