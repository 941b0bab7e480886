"""The built-in demo: the synthetic speaker end to end (what ``make demo`` runs).

1. the synthetic speaker (seed 0) is written and virtually laser-scanned;
2. its lip model is fitted to the scan (speaker adaptation) → ``speaker.pt``, ``fit.png``,
   ``lips.ply`` (the adapted lips, with their labels);
3. a motion PCA of synthetic postures, and the built-in syllable sequence "ba ma pa" (lip
   closures, pressed for /p b/, released into the vowels) projected onto it;
4. the lips of every frame, with contact detection and correction → ``frames.npz``,
   ``contact.json``;
5. a synthetic audio track whose bursts line up with the mouth openings → ``audio.wav``;
6. the videos (front → the requested output, profile beside it) and a contact sheet.

Intermediate files go to ``<output folder>/demo/``.
"""
from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Iterator

import numpy as np
import torch

from .errors import ConfigError
from .settings import check_bool, check_int

log = logging.getLogger(__name__)


@dataclass
class DemoSettings:
    output: Path = Path("renders/demo.mp4")
    seed: int = 0
    syllables: str = "ba ma pa"
    fps: Fraction = Fraction(30)
    postures: int = 60
    components: int = 10
    size: tuple[int, int] = (640, 480)
    render: bool = True
    #: (width, height) of each mouth close-up of the contact sheet
    sheet_tile: tuple[int, int] = (320, 240)

    def __post_init__(self):
        from .sources.synth.syllables import _parse_syllables
        from .media.video import parse_fps

        if not isinstance(self.output, (str, os.PathLike)):
            raise ConfigError(f"output: expected a video path, got {type(self.output).__name__}")
        self.output = Path(self.output)
        if self.output.suffix.lower() not in (".mp4", ".mov"):
            raise ConfigError(f"output: expected a .mp4 or .mov path, got {str(self.output)!r}")
        self.seed = check_int("seed", self.seed, 0, 2**63 - 1)
        try:
            _parse_syllables(self.syllables)
        except ConfigError as exc:
            raise ConfigError(f"syllables: {str(exc).partition(': ')[2]}") from None
        self.fps = parse_fps(self.fps)  # the one fps parser, with its range
        self.postures = check_int("postures", self.postures, 3, 5000)
        self.components = check_int("components", self.components, 1, self.postures - 1)
        for name in ("size", "sheet_tile"):
            v = getattr(self, name)
            if isinstance(v, (str, bytes)) or not isinstance(v, Iterable) or len(tuple(v)) != 2:
                raise ConfigError(f"{name}: expected (width, height), got {v!r}")
            w, h = (check_int(f"{name}", x, 16, 4096) for x in v)
            if w % 2 or h % 2:  # H.264 (the video; the sheet's tiles are rendered through the same path)
                raise ConfigError(f"{name}: expected an even width and height, got {w} × {h}")
            setattr(self, name, (w, h))
        self.render = check_bool("render", self.render)


def run_demo(s: DemoSettings) -> Iterator[str]:
    """Run the demo; yields one summary line per stage."""
    import soundfile

    from .animation.animator import LipAnimator, run_animation
    from .geometry.contours import contours_from_dict
    from .io.outputs import atomic_path, write_text_atomic
    from .fitting.fit import fit_speaker
    from .fitting.plot import plot_fit
    from .media.framesfile import pack_frames, save_frames
    from .io.meshes import write_lip_mesh
    from .geometry.model import LipConfig, lip_mesh_arrays
    from .motion.pca import fit_motion
    from .fitting.scanio import load_scan
    from .fitting.speaker import Speaker, save_speaker
    from .sources.synth import SpeakerParams, articulation_faces, make_speaker, syllable_track, synth_postures, write_speaker
    from .media.testsignal import synthetic_audio

    out = Path(s.output)
    work = out.parent / "demo"
    work.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()

    t0 = time.perf_counter()
    params = SpeakerParams.from_seed(s.seed)
    speaker = make_speaker(params)
    paths = write_speaker(speaker, work)
    scan = load_scan(paths["scan"])
    contours = contours_from_dict(speaker.contours)
    yield (f"synthetic speaker {s.seed}: mouth {params.mouth_width_mm:.1f} mm wide, scan {len(scan.vertices)} "
           f"points → {work} ({time.perf_counter() - t0:.1f} s)")

    t0 = time.perf_counter()
    config = LipConfig()
    fit = fit_speaker(scan, contours, config)
    texture = speaker.texture
    sp = Speaker(contours, config, fit.params, fit.start, fit.report, texture)
    save_speaker(work / "speaker.pt", sp)
    plot_fit(work / "fit.png", fit, fit.geometry, config.layout.x().numpy(), config.layout.kind().numpy())
    lips = sp.model()(contours, "adapted")
    write_lip_mesh(work / "lips.ply", lip_mesh_arrays(lips))
    rep = fit.report
    yield (f"fit: {rep['covered_sections']}/{rep['sections']} sections, median residual "
           f"{rep['residual_rms_mm_median']:.3f} mm (thickness only {rep['residual_rms_mm_thickness_median']:.3f} mm), "
           f"targets {rep['targets_s']:.2f} s + optimisation {rep['optimize_s']:.2f} s → {work / 'lips.ply'}: "
           f"{lips.verts.shape[-2]} vertices, {len(lips.faces)} triangles")

    t0 = time.perf_counter()
    motion = fit_motion(synth_postures(s.seed, s.postures), s.components)
    arts, times, bursts = syllable_track(s.syllables, s.fps, params)
    faces = torch.as_tensor(articulation_faces(params, arts))
    coeffs = motion.project(faces).to(torch.float32)
    yield (f"motion: {s.components} components explain {100 * float(motion.cumulative_ratio()[-1]):.1f} % of "
           f"{s.postures} postures; '{s.syllables}': {len(times)} frames at {s.fps} fps "
           f"({time.perf_counter() - t0:.1f} s)")

    animator = LipAnimator.from_speaker(sp, motion)
    lips_t, corrected, contact = run_animation(animator, coeffs)
    ff = pack_frames(sp, motion, lips_t, coeffs.numpy(), s.fps, times, corrected, texture=texture)
    save_frames(ff, work / "frames.npz")
    write_text_atomic(work / "contact.json", json.dumps(contact, indent=1))
    yield (f"animate: {contact['contact_frames']} of {contact['frames']} frames with lip contact, max penetration "
           f"{contact['max_penetration_before_mm']:.2f} → {contact['max_penetration_after_mm']:.2f} mm, "
           f"{contact['frames_per_s']:.0f} frames/s → {work / 'frames.npz'}")

    rate = 16000
    duration = len(times) / float(s.fps)
    audio = synthetic_audio(bursts, duration, rate=rate)
    with atomic_path(work / "audio.wav") as tmp:
        soundfile.write(tmp, audio, rate)
    if not s.render:
        yield f"done in {time.perf_counter() - t_all:.1f} s (rendering skipped)"
        return

    from .media.stimuli import VideoSettings, render_video

    w, h = s.size
    t0 = time.perf_counter()
    res = render_video(ff, out, VideoSettings(width=w, height=h, camera="front", audio=work / "audio.wav"))
    prof = out.with_name(out.stem + "_profile" + out.suffix)
    render_video(ff, prof, VideoSettings(width=w, height=h, camera="profile", audio=work / "audio.wav"))
    sheet = out.with_name(out.stem + "_contact_sheet.png")
    contact_sheet(ff, sheet, bursts, times, tile=s.sheet_tile)
    yield (f"render: {out} and {prof} ({res.frames} frames, {res.duration_s:.2f} s with audio, "
           f"{res.render_fps:.0f} fps) and {sheet} ({time.perf_counter() - t0:.1f} s)")
    yield f"done in {time.perf_counter() - t_all:.1f} s"


def contact_sheet(ff, path: Path, bursts, times: np.ndarray, columns: int = 4, tile: tuple[int, int] = (320, 240)) -> None:
    """A grid of mouth close-ups (``tile`` = (width, height) pixels each, ``columns`` a row): each
    syllable's closure and its release (front view)."""
    tw, th = tile
    from PIL import Image, ImageDraw

    from .io.outputs import atomic_path
    from .media.stimuli import VideoSettings, render_video

    picks = []
    for start, _ in bursts:
        k_open = int(np.searchsorted(times, start + 0.06))
        k_closed = max(0, int(np.searchsorted(times, start - 0.05)))
        picks += [k_closed, min(k_open, len(times) - 1)]
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        from .media.framesfile import subset_frames

        sub = subset_frames(ff, picks)
        render_video(sub, None, VideoSettings(width=tw, height=th, camera="front", framing="mouth",
                                              png_dir=Path(tmp) / "png"))
        imgs = [Image.open(p).convert("RGB") for p in sorted((Path(tmp) / "png").glob("frame_*.png"))]
    rows = (len(imgs) + columns - 1) // columns
    sheet = Image.new("RGB", (columns * tw, rows * th), "white")
    for i, (im, k) in enumerate(zip(imgs, picks)):
        d = ImageDraw.Draw(im)
        d.text((6, 6), f"frame {k}  t={times[k]:.2f}s  {'closed' if i % 2 == 0 else 'open'}", fill=(255, 255, 255))
        sheet.paste(im, ((i % columns) * tw, (i // columns) * th))
    with atomic_path(path) as tmp_path:
        sheet.save(tmp_path)
