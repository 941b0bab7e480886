"""Stimulus video files: H.264 MP4 (AAC audio) or MOV (PCM audio).  Audio loading is in
:mod:`.audio`, PNG sequences in :mod:`.png`, reading a file back in :mod:`.probing`.

Timing rules (what the tests prove with :func:`probe` and by decoding):

* **Video.** Stream time base ``1/fps`` (fps a :class:`fractions.Fraction`, e.g. 30000/1001);
  frame ``k`` has pts ``k`` and is shown at exactly ``k / fps`` s.  B-frame reordering delay is
  hidden by the MP4 edit list FFmpeg writes, so frame 0 is shown at 0.
* **Audio offset.** Sample ``j`` of the WAV plays at ``audio_offset_ms / 1000 + j / rate`` s.
  Positive offset = audio lags the video: with ``audio_gap="edit"`` (default) the first audio
  packet gets pts ``offset`` so the track starts late (the container holds an exact empty edit;
  the movie timescale is set to the audio rate so the gap is sample-exact, not rounded to ms);
  with ``audio_gap="silence"`` exact digital silence is prepended instead and the track starts at
  0 (for players that ignore empty edits).  Negative offset = audio leads: the first
  ``-offset * rate`` samples are dropped and the rest starts at 0.
* **AAC priming.** An AAC encoder emits ``1024`` priming samples before the first real one; FFmpeg
  gives that first packet pts ``first_pts - 1024`` and the MP4 muxer records it in the edit list
  (or, for a late start, in the length of the empty edit), so the first *real* sample is presented
  at exactly the requested time.  :func:`probe` reverses this: first packet pts + priming.
  ``.mov`` output uses PCM (no priming, no lossy codec).
* **Unequal lengths: the video rules.**  The audio track covers ``[max(offset, 0), n_frames/fps)``:
  audio beyond the last frame's end is trimmed, audio that ends earlier is padded with exact
  silence up to it.  An offset at or after the video's end is an error.
* **Atomic files.** Output is written under the target's name in a hidden temporary folder
  beside it (:func:`liptorch.io.outputs.atomic_path`) and renamed only when
  :meth:`VideoWriter.close` finished without an exception; a failed or killed render leaves no
  finished-looking ``.mp4`` (``glob("*.mp4")`` never sees the temporary), and a later run
  removes a killed run's folder.
"""
from __future__ import annotations

import logging
import math
import os
from contextlib import ExitStack
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, RenderError
from ..io.outputs import atomic_path
from ..io.rates import parse_fps
from .audio import AAC_FRAME_SAMPLES, AAC_RATES, MAX_AUDIO_OFFSET_MS, load_audio, resample_audio

log = logging.getLogger(__name__)

__all__ = ["VideoWriter"]


class VideoWriter:
    """Write RGB frames (and optional audio) to an H.264 ``.mp4`` (AAC) or ``.mov`` (PCM).

    ``with VideoWriter("out.mp4", fps="30000/1001", audio="speech.wav", audio_offset_ms=0) as w:
    w.write(img)``

    path: ``.mp4`` or ``.mov``.
    fps: see :func:`liptorch.io.rates.parse_fps`.
    audio: a sound file path (read with soundfile, mono/stereo, any rate) or ``(samples, rate)``
        with samples (N,) or (N, C) float in [-1, 1]; None = no audio.
    audio_offset_ms: when the audio's first sample plays, relative to frame 0 (see module doc).
    audio_gap: ``"edit"`` or ``"silence"``: how a positive offset is realised (module doc).
    crf, preset: libx264 quality (18 = visually lossless) and speed; at a fixed crf the preset
        trades file size, not quality, and "veryfast" leaves the CPU to the renderer.
    audio_bitrate: AAC bit rate (bits/s).
    duration_s: the video's length if known (frames / fps): audio past it is neither read nor
        resampled, and an offset at or after it is refused before any frame is written.
    Sound files: 4 kHz to 384 kHz, mono or stereo; ``|audio_offset_ms|`` at most one hour.
    Frames are (H, W, 3) uint8 RGB, all the same size, H and W even (yuv420p).  The colour matrix
    is BT.601 below 720 lines and BT.709 from 720 up (what untagged players assume), tagged,
    limited range.
    """

    def __init__(self, path: str | os.PathLike, fps: Any = 30, *, audio: Any = None,
                 audio_offset_ms: float = 0.0, audio_gap: str = "edit", crf: int = 18,
                 preset: str = "veryfast", audio_bitrate: int = 192_000,
                 duration_s: float | None = None):
        import av

        self._av = av
        self._closed = True       # until the container is open: nothing to abort
        self._container = None
        self._stack = None
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in (".mp4", ".mov"):
            raise ConfigError(f"path: expected a .mp4 or .mov file name, got {str(path)!r}")
        self.fps = parse_fps(fps)
        if not (isinstance(audio_offset_ms, (int, float)) and not isinstance(audio_offset_ms, bool)
                and math.isfinite(audio_offset_ms)
                and abs(audio_offset_ms) <= MAX_AUDIO_OFFSET_MS):
            raise ConfigError(f"audio_offset_ms: expected a finite number of milliseconds within "
                              f"±{MAX_AUDIO_OFFSET_MS:g}, got {audio_offset_ms!r}")
        if duration_s is not None and not (isinstance(duration_s, (int, float))
                                           and math.isfinite(duration_s) and duration_s > 0):
            raise ConfigError(f"duration_s: expected None or a positive number of seconds, got "
                              f"{duration_s!r}")
        self._duration_s = duration_s
        if audio is not None and duration_s is not None and audio_offset_ms / 1000.0 >= duration_s:
            raise ConfigError(f"audio_offset_ms: {audio_offset_ms:g} ms starts the audio at or "
                              f"after the end of the {duration_s:.3f} s video")
        if audio_gap not in ("edit", "silence"):
            raise ConfigError(f"audio_gap: expected 'edit' or 'silence', got {audio_gap!r}")
        if isinstance(crf, bool) or not isinstance(crf, int) or not 0 <= crf <= 51:
            raise ConfigError(f"crf: expected an integer in 0..51, got {crf!r}")
        presets = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow",
                   "slower", "veryslow")
        if preset not in presets:
            raise ConfigError(f"preset: expected one of {presets}, got {preset!r}")
        self._container_format = "mp4" if suffix == ".mp4" else "mov"
        self._crf, self._preset, self._audio_bitrate = crf, preset, int(audio_bitrate)
        self.audio_offset_ms = float(audio_offset_ms)
        self._audio = None
        if audio is not None:
            self._prepare_audio(audio, audio_gap)

        self._frames = 0
        self._vstream = None
        self._astream = None
        self._shape: tuple[int, int] | None = None
        options = {"movflags": "+faststart"}
        if self._audio is not None:
            # Edit lists are written in the movie timescale (default 1000/s): make it the audio
            # rate so that an empty edit (late audio start) is exact to the sample.
            options["movie_timescale"] = str(self.audio_rate)
        stack = ExitStack()
        try:
            # the target's name in a hidden .liptorch.tmp-<pid>-xxxx folder beside it (io/outputs),
            # swept by a later run if this one is killed
            self._tmp = stack.enter_context(atomic_path(self.path))
            self._container = av.open(str(self._tmp), mode="w", format=self._container_format,
                                      options=options)
        except av.error.FFmpegError as exc:
            stack.close()
            raise RenderError(f"path: could not open {str(self.path)!r} for writing: "
                              f"{' '.join(str(exc).split())}") from None
        except BaseException as exc:
            stack.__exit__(type(exc), exc, exc.__traceback__)
            raise
        self._stack = stack
        self._closed = False

    # ---- audio timeline ------------------------------------------------------------------------

    def _prepare_audio(self, audio: Any, gap: str) -> None:
        need = None
        if self._duration_s is not None:  # audio past the video's end is trimmed: not read
            need = self._duration_s - min(self.audio_offset_ms, 0.0) / 1000.0 + 0.1
        data, rate = load_audio(audio, need)
        codec = "aac" if self._container_format == "mp4" else "pcm_s16le"
        if codec == "aac" and rate not in AAC_RATES:
            new_rate = 48000
            log.info("audio: resampling %d Hz to %d Hz for AAC", rate, new_rate)
            data, rate = resample_audio(data, rate, new_rate), new_rate
        offset = round(self.audio_offset_ms * rate / 1000.0)  # in samples
        if offset < 0:
            if -offset >= data.shape[0]:
                raise ConfigError(f"audio_offset_ms: {self.audio_offset_ms} ms drops every sample "
                                  f"of the {data.shape[0] / rate:.3f} s audio")
            data = data[-offset:]
            start = 0
        elif gap == "silence":
            data = np.concatenate([np.zeros((offset, data.shape[1]), np.float32), data])
            start = 0
        else:
            start = offset
        if codec == "pcm_s16le":
            data = np.clip(data, -1.0, 1.0)
        self._audio = data           # (N, C) float32, sample i plays at (start + i) / rate
        self.audio_rate = rate
        self._audio_codec = codec
        self._audio_start = start    # pts (1/rate) of the first real sample
        self._audio_cursor = 0       # next sample index (relative to start) to encode
        self._audio_pending = np.zeros((0, data.shape[1]), np.float32)

    def _audio_end_sample(self, n_frames: int) -> int:
        """Audio samples (from the track start) up to the end of frame n_frames - 1."""
        return round(Fraction(n_frames) / self.fps * self.audio_rate) - self._audio_start

    def _encode_audio(self, upto: int, final: bool) -> None:
        """Encode audio samples [cursor, upto) (source samples or silence past the source end)."""
        data = self._audio
        cur = self._audio_cursor
        if upto > cur:
            piece = data[cur:min(upto, data.shape[0])]
            if upto > data.shape[0]:  # the video is longer: pad with exact silence
                pad = upto - max(cur, data.shape[0])
                piece = np.concatenate([piece, np.zeros((pad, data.shape[1]), np.float32)])
            self._audio_pending = np.concatenate([self._audio_pending, piece])
            self._audio_cursor = upto
        pending = self._audio_pending
        n_full = pending.shape[0] // AAC_FRAME_SAMPLES * AAC_FRAME_SAMPLES
        n_send = pending.shape[0] if final else n_full
        first = self._audio_cursor - pending.shape[0]  # index of pending[0] on the track
        for i in range(0, n_send, AAC_FRAME_SAMPLES):
            self._mux_audio_chunk(pending[i:min(i + AAC_FRAME_SAMPLES, n_send)], self._audio_start + first + i)
        self._audio_pending = pending[n_send:]

    def _mux_audio_chunk(self, chunk: np.ndarray, pts: int) -> None:
        av = self._av
        layout = "mono" if chunk.shape[1] == 1 else "stereo"
        if self._audio_codec == "aac":
            frame = av.AudioFrame.from_ndarray(np.ascontiguousarray(chunk.T), format="fltp",
                                               layout=layout)
        else:
            pcm = np.round(chunk * 32767.0).astype(np.int16).reshape(1, -1)
            frame = av.AudioFrame.from_ndarray(pcm, format="s16", layout=layout)
        frame.sample_rate = self.audio_rate
        frame.pts = pts
        frame.time_base = Fraction(1, self.audio_rate)
        for packet in self._astream.encode(frame):
            self._container.mux(packet)

    # ---- streams -------------------------------------------------------------------------------

    def _open_streams(self, height: int, width: int) -> None:
        from av.video.reformatter import ColorRange, Colorspace

        if height % 2 or width % 2:
            raise ConfigError(f"frame: expected even width and height for yuv420p, got "
                              f"{width}x{height}")
        vs = self._container.add_stream("libx264", rate=self.fps,
                                        options={"crf": str(self._crf), "preset": self._preset})
        vs.width, vs.height, vs.pix_fmt = width, height, "yuv420p"
        self._vtb = Fraction(1) / self.fps
        vs.time_base = self._vtb
        vs.codec_context.time_base = self._vtb
        hd = height >= 720
        self._colorspace = Colorspace.ITU709 if hd else Colorspace.ITU601
        self._color_range = ColorRange.MPEG
        cc = vs.codec_context
        cc.colorspace = 1 if hd else 6          # AVCOL_SPC_BT709 / AVCOL_SPC_SMPTE170M
        cc.color_primaries = 1                  # BT.709 primaries (= sRGB)
        cc.color_trc = 1                        # BT.709 transfer
        cc.color_range = 1                      # limited (MPEG) range
        self._vstream = vs
        if self._audio is not None:
            if self._audio_codec == "aac":
                a = self._container.add_stream("aac", rate=self.audio_rate)
                a.bit_rate = self._audio_bitrate
            else:
                a = self._container.add_stream("pcm_s16le", rate=self.audio_rate)
            a.layout = "mono" if self._audio.shape[1] == 1 else "stereo"
            a.time_base = Fraction(1, self.audio_rate)
            self._astream = a
        self._shape = (height, width)
        log.debug("video %s: %dx%d at %s fps, audio %s", self.path, width, height, self.fps,
                  None if self._audio is None else f"{self._audio_codec} {self.audio_rate} Hz")

    # ---- public --------------------------------------------------------------------------------

    @property
    def frames_written(self) -> int:
        return self._frames

    def write(self, frame: Any) -> None:
        """Append one (H, W, 3) uint8 RGB frame; it is shown at ``frames_written / fps`` s."""
        av = self._av
        if self._closed:
            raise RenderError(f"write: {str(self.path)!r} is already closed")
        img = np.asarray(frame)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ConfigError(f"frame {self._frames}: expected an (H, W, 3) uint8 RGB image, got "
                              f"shape {img.shape} dtype {img.dtype}")
        try:
            if self._shape is None:
                self._open_streams(img.shape[0], img.shape[1])
            elif img.shape[:2] != self._shape:
                raise ConfigError(f"frame {self._frames}: expected size {self._shape[1]}x"
                                  f"{self._shape[0]} like frame 0, got "
                                  f"{img.shape[1]}x{img.shape[0]}")
            vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            yuv = vf.reformat(format="yuv420p", dst_colorspace=self._colorspace,
                              dst_color_range=self._color_range)
            yuv.pts = self._frames
            # 1/fps, fixed: the stream's own time base changes when the header is written
            yuv.time_base = self._vtb
            for packet in self._vstream.encode(yuv):
                self._container.mux(packet)
            self._frames += 1
            if self._audio is not None:
                self._encode_audio(max(0, self._audio_end_sample(self._frames)), final=False)
        except av.error.FFmpegError as exc:
            raise RenderError(f"write: encoding frame {self._frames} of {str(self.path)!r} "
                              f"failed: {exc}") from exc

    def close(self) -> None:
        """Flush the encoders, finish the file and rename it into place.

        On any failure the temporary file is deleted and nothing appears at ``path``.
        """
        if self._closed:
            return
        done = False
        try:
            self._finish()
            done = True
        finally:
            if not done:
                self.abort()
        self._closed = True
        self._stack.close()  # atomic rename onto self.path
        log.info("wrote %s: %d frames at %s fps", self.path, self._frames, self.fps)

    def _finish(self) -> None:
        av = self._av
        if self._frames == 0:
            raise RenderError(f"close: no frames were written to {str(self.path)!r}")
        try:
            if self._audio is not None:
                end = self._audio_end_sample(self._frames)
                if end <= 0:
                    raise ConfigError(
                        f"audio_offset_ms: {self.audio_offset_ms} ms starts the audio at or after "
                        f"the end of the {self._frames}-frame video "
                        f"({float(self._frames / self.fps):.3f} s)")
                self._encode_audio(end, final=True)
                for packet in self._astream.encode(None):
                    self._container.mux(packet)
            for packet in self._vstream.encode(None):
                self._container.mux(packet)
            self._container.close()
        except av.error.FFmpegError as exc:
            raise RenderError(f"close: finishing {str(self.path)!r} failed: {exc}") from exc

    def abort(self, exc: BaseException | None = None) -> None:
        """Give up: close the container and delete the temporary file (no output appears)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._container is not None:
                self._container.close()
        except (self._av.error.FFmpegError, OSError) as err:
            log.debug("ignoring error while aborting %s: %s", self.path, err)
        finally:
            if self._stack is not None:  # removes the temporary: no output appears
                failure = exc if exc is not None else RenderError("aborted")
                self._stack.__exit__(type(failure), failure, failure.__traceback__)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc is not None:
            self.abort(exc)  # the exception propagates; no file appears
        else:
            self.close()

    def __del__(self) -> None:
        if getattr(self, "_closed", True) is False and getattr(self, "_stack", None) is not None:
            log.warning("VideoWriter for %s was not closed; discarding it", self.path)
            self.abort()

