"""``liptorch render``: a frames file (``liptorch-frames/1``) to a stimulus video.

``--fps`` other than the file's rate resamples the animation by nearest time (frames repeated or
dropped, never interpolated; see :mod:`liptorch.stimuli.one_video`).  ``.mov`` output carries PCM audio,
``.mp4`` AAC.  A render error stops the video and names the frame; nothing is left at the
output path (atomic output).
"""
from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path


from ..render.cameras import CAMERAS


def size(text: str) -> tuple[int, int]:
    """``WxH`` -> (W, H) for argparse."""
    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT such as 640x480, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def add_parser(sub) -> None:
    p = sub.add_parser("render", help="render a frames file to a video (mp4/mov) or PNGs")
    p.add_argument("frames", help="liptorch-frames/1 file (frames.npz)")
    p.add_argument("-o", "--output", help="out.mp4 (H.264 + AAC) or out.mov (H.264 + PCM audio)")
    p.add_argument("--audio", help="WAV file to put on the video")
    p.add_argument("--audio-offset-ms", type=float, default=0.0,
                   help="audio lags the video by this many ms (negative: leads)")
    p.add_argument("--camera", choices=CAMERAS, default="front")
    p.add_argument("--framing", choices=("face", "mouth"), default="face",
                   help="the whole face or a close-up of the mouth")
    p.add_argument("--size", type=size, default=(640, 480), metavar="WxH")
    p.add_argument("--fps", default=None,
                   help="output frame rate (default: the file's; another rate resamples the "
                        "frames by nearest time)")
    p.add_argument("--png-dir", help="also write the frames as DIR/frame_000000.png ...")
    p.add_argument("--no-antialias", action="store_true", help="no 4x multisampling (faster)")
    p.add_argument("--report", help="render.json: frames, fps, length, the OpenGL backend and "
                                    "renderer (GPU or llvmpipe), frames/s")
    p.set_defaults(func=run)


def run(a) -> None:
    from tqdm import tqdm

    from ..errors import ConfigError
    from ..render.backend import backend_info
    from ..speaking.framesfile import load_frames
    from ..io.outputs import check_output_dir, check_output_file, write_text_atomic
    from ..io.rates import parse_fps
    from ..video.audio import MAX_AUDIO_OFFSET_MS
    from ..stimuli.one_video import VideoSettings, output_frame_map, render_video

    if a.output is None and a.png_dir is None:
        raise ConfigError("output: expected -o out.mp4 / out.mov or --png-dir DIR, got neither")
    # every output and argument is checked before any work
    if a.output is not None:
        check_output_file(a.output, arg="-o/--output", suffixes=(".mp4", ".mov"))
    if a.png_dir is not None:
        check_output_dir(a.png_dir, arg="--png-dir")
        if a.output is not None and Path(a.png_dir).resolve() == Path(a.output).resolve():
            raise ConfigError(f"--png-dir: expected another path than -o/--output, got {a.png_dir}")
    if a.report is not None:
        check_output_file(a.report, arg="--report", suffixes=(".json",))
    fps = None if a.fps is None else parse_fps(a.fps, "--fps")
    if not (math.isfinite(a.audio_offset_ms) and abs(a.audio_offset_ms) <= MAX_AUDIO_OFFSET_MS):
        raise ConfigError(f"--audio-offset-ms: expected a finite number of milliseconds within "
                          f"±{MAX_AUDIO_OFFSET_MS:g}, got {a.audio_offset_ms!r}")
    if a.audio is not None and not Path(a.audio).is_file():
        raise ConfigError(f"--audio: expected an existing sound file, got {a.audio!r}")
    vs = VideoSettings(width=a.size[0], height=a.size[1], camera=a.camera, framing=a.framing,
                       fps=fps, audio=a.audio, audio_offset_ms=a.audio_offset_ms,
                       png_dir=a.png_dir, antialias=not a.no_antialias)
    ff = load_frames(a.frames)
    total = len(output_frame_map(ff.time, ff.fps, vs.fps if vs.fps is not None else ff.fps))
    with tqdm(total=total, desc="render", unit="frame", leave=False, disable=None) as bar:
        res = render_video(ff, a.output, vs, progress=bar.update)
    gl = backend_info()
    if a.report is not None:
        write_text_atomic(a.report, json.dumps({
            "output": None if res.path is None else str(res.path), "png_dir": a.png_dir,
            "frames": res.frames, "source_frames": res.source_frames, "fps": str(res.fps),
            "duration_s": res.duration_s, "audio": a.audio, "audio_offset_ms": res.audio_offset_ms,
            "size": list(a.size), "camera": a.camera, "framing": a.framing,
            "render_fps": res.render_fps, "gl": None if gl is None else gl.as_dict()}, indent=2) + "\n")
    where = ", ".join(str(x) for x in (res.path, a.png_dir) if x is not None)
    audio = ("no audio" if res.audio_offset_ms is None
             else f"audio {a.audio} at {res.audio_offset_ms:+g} ms")
    print(f"wrote {where}: {res.frames} frames at {res.fps} fps ({res.duration_s:.3f} s) from "
          f"{res.source_frames} animation frames, {a.size[0]}x{a.size[1]} {a.camera}, {audio}; "
          f"{res.render_fps:.1f} frames/s" + ("" if gl is None else f" on {gl.device}"))
