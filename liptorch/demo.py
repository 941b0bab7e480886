"""The built-in demo: a human face says a sentence (what ``make demo`` runs).

1. the speaker: the ICT Face Model Light shipped with liptorch (identity ``seed``, 0 the generic
   face; :mod:`liptorch.sources.ict.packaged`), or with ``synthetic`` the synthetic speaker of
   :mod:`liptorch.sources.synth` (the barrel-shaped head), written and virtually laser-scanned;
2. its lip model is fitted to the scan (speaker adaptation) → ``speaker.pt``, ``fit.png``,
   ``lips.ply`` (the adapted lips, with their labels);
3. a motion PCA of the speaker's postures (ICT: random mouth expressions plus one posture per
   viseme, as ``postures --visemes``; synthetic: its own postures) → ``motion.npz``;
4. :func:`liptorch.speaking.utterance.speak` on a transcript: the shipped
   ``liptorch/data/demo.TextGrid`` (:data:`DEMO_TEXTGRID`, "Pop may move five wooden boats", an
   MFA-style ARPAbet words + phones TextGrid) or ``textgrid``: viseme targets of the synthetic
   speaker, coarticulation, every /p b m/ sealed → ``frames.npz``, ``speak.json``;
5. its sound: ``audio`` (a recording of it), else the synthesised voice of the transcript
   (:func:`liptorch.speech.voice.synthesize_voice`, every phone sounding inside its interval)
   → ``audio.wav``;
6. the videos with that sound (front → the requested output, profile beside it) and a contact
   sheet of mouth close-ups at the lip-visible phones.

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
from importlib import resources
from pathlib import Path
from typing import Iterator


from .errors import ConfigError
from .settings import check_bool, check_int

log = logging.getLogger(__name__)

#: the shipped transcript: "Pop may move five wooden boats" (2.7 s, 20 phones, ARPAbet)
DEMO_TEXTGRID = "data/demo.TextGrid"

#: phone classes the contact sheet shows (a run of phones of one class: its first phone)
SHEET_CLASSES = ("bilabial", "labiodental", "rounded", "open")
#: the contact sheet shows at most this many close-ups
SHEET_MAX = 12


def demo_textgrid() -> Path:
    """The path of the shipped demo TextGrid (package data, also in an installed wheel)."""
    return Path(str(resources.files("liptorch").joinpath(DEMO_TEXTGRID)))


def _optional_file(name: str, value, what: str) -> Path | None:
    if value is None:
        return None
    if not isinstance(value, (str, os.PathLike)):
        raise ConfigError(f"{name}: expected None or a path to {what}, got {type(value).__name__}")
    if not Path(value).is_file():
        raise ConfigError(f"{name}: expected an existing {what}, got {str(value)!r}")
    return Path(value)


@dataclass
class DemoSettings:
    """``textgrid``: a transcript (TextGrid or ``.pho``) to speak, None for the shipped one;
    ``tier``: its tier (None: phones/phone/segments, else the only interval tier); ``audio``: a
    recording of it (WAV etc.), None for the synthesised voice; ``fps``: the animation's rate;
    ``postures``/``components``: the motion model; ``size``: the videos' (width, height);
    ``render``: False stops after the audio; ``sheet_tile``: each close-up's (width, height)."""

    output: Path = Path("renders/demo.mp4")
    seed: int = 0
    textgrid: Path | None = None
    tier: str | None = None
    audio: Path | None = None
    fps: Fraction = Fraction(30)
    postures: int = 60
    components: int = 10
    size: tuple[int, int] = (640, 480)
    render: bool = True
    #: the synthetic speaker instead of the shipped ICT face
    synthetic: bool = False
    #: (width, height) of each mouth close-up of the contact sheet
    sheet_tile: tuple[int, int] = (320, 240)

    def __post_init__(self):
        from .io.rates import parse_fps

        if not isinstance(self.output, (str, os.PathLike)):
            raise ConfigError(f"output: expected a video path, got {type(self.output).__name__}")
        self.output = Path(self.output)
        if self.output.suffix.lower() not in (".mp4", ".mov"):
            raise ConfigError(f"output: expected a .mp4 or .mov path, got {str(self.output)!r}")
        self.seed = check_int("seed", self.seed, 0, 2**63 - 1)
        self.textgrid = _optional_file("textgrid", self.textgrid, "TextGrid or .pho file")
        if self.tier is not None and not (isinstance(self.tier, str) and self.tier.strip()):
            raise ConfigError(f"tier: expected None or a tier name, got {self.tier!r}")
        self.audio = _optional_file("audio", self.audio, "sound file")
        if self.audio is not None:
            _check_audio(self.audio)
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
        self.synthetic = check_bool("synthetic", self.synthetic)


def _check_audio(path: Path) -> dict:
    """The header of a recording, read before any work (a one-line error if unreadable)."""
    import soundfile

    try:
        info = soundfile.info(str(path))
    except (RuntimeError, ValueError, OSError, soundfile.LibsndfileError) as exc:
        raise ConfigError(f"audio: expected a readable sound file, got {str(path)!r} "
                          f"({' '.join(str(exc).split())[:200]})") from None
    if info.frames <= 0 or info.samplerate <= 0:
        raise ConfigError(f"audio: expected a sound file with samples, got {str(path)!r} "
                          f"({info.frames} frames)")
    return {"path": str(path), "rate": int(info.samplerate), "duration_s": info.frames / info.samplerate,
            "synthesised": False}


def run_demo(s: DemoSettings) -> Iterator[str]:
    """Run the demo; yields one summary line per stage."""
    from .animation.animator import LipAnimator
    from .io.outputs import write_text_atomic
    from .speaking.framesfile import save_frames
    from .io.wav import write_wav
    from .speaking.utterance import SpeakSettings, speak
    from .speech.voice import VoiceSettings, synthesize_voice
    from .speech.transcripts import read_transcript

    out = Path(s.output)
    work = out.parent / "demo"
    source = demo_textgrid() if s.textgrid is None else s.textgrid
    transcript = read_transcript(source, s.tier)  # a bad transcript: one line, before any work
    audio_info = None if s.audio is None else _check_audio(s.audio)
    work.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()

    stages = _synthetic_speaker(s, work) if s.synthetic else _ict_speaker(s, work)
    sp, motion = yield from stages

    t0 = time.perf_counter()
    animator = LipAnimator.from_speaker(sp, motion)
    (utt,) = speak(sp, motion, [transcript], SpeakSettings(fps=s.fps, synth_seed=s.seed), animator=animator)
    ff = utt.frames
    save_frames(ff, work / "frames.npz")
    if s.audio is None:
        vs = VoiceSettings(seed=s.seed)
        voice = synthesize_voice(transcript, vs)
        audio_path = write_wav(work / "audio.wav", voice, vs.rate)
        audio_info = {"path": str(audio_path), "rate": vs.rate, "duration_s": len(voice) / vs.rate,
                      "synthesised": True}
    else:
        audio_path = s.audio
    doc = {**utt.report, "source": str(source), "audio": audio_info}
    write_text_atomic(work / "speak.json", json.dumps(doc, indent=1) + "\n")
    gaps = [c["gap_mm"] for c in doc["closures"]]
    yield (f"speak {Path(source).name}: {doc['phones']} phones ({doc['phoneset']}), {doc['frames']} frames at "
           f"{s.fps} fps ({doc['duration_s']:.2f} s), {len(gaps)} closures sealed (gap at their middle "
           f"{max(gaps) if gaps else 0:.2f} mm at most), penetration {doc['max_penetration_mm']:.3f} mm; "
           f"{'synthesised voice' if audio_info['synthesised'] else 'audio'} {audio_path} "
           f"({audio_info['duration_s']:.2f} s) ({time.perf_counter() - t0:.1f} s)")
    if not s.render:
        yield f"done in {time.perf_counter() - t_all:.1f} s (rendering skipped)"
        return

    from .stimuli.one_video import VideoSettings, render_video

    w, h = s.size
    t0 = time.perf_counter()
    res = render_video(ff, out, VideoSettings(width=w, height=h, camera="front", audio=audio_path))
    prof = out.with_name(out.stem + "_profile" + out.suffix)
    render_video(ff, prof, VideoSettings(width=w, height=h, camera="profile", audio=audio_path))
    sheet = out.with_name(out.stem + "_contact_sheet.png")
    picks = sheet_picks(transcript, utt.track.classes, utt.track.grid)
    contact_sheet(ff, sheet, picks, tile=s.sheet_tile)
    yield (f"render: {out} and {prof} ({res.frames} frames, {res.duration_s:.2f} s with audio, "
           f"{res.render_fps:.0f} fps) and {sheet} ({len(picks)} close-ups) ({time.perf_counter() - t0:.1f} s)")
    yield f"done in {time.perf_counter() - t_all:.1f} s"


def _fit_stage(scan, contours, texture, work: Path):
    """Fit the lip model to the scan → (speaker, summary line); writes speaker.pt, fit.png, lips.ply."""
    from .fitting.fit import fit_speaker
    from .fitting.plot import plot_fit
    from .fitting.speaker import Speaker, save_speaker
    from .geometry.model import LipConfig, lip_mesh_arrays
    from .io.meshes import write_lip_mesh

    config = LipConfig()
    fit = fit_speaker(scan, contours, config)
    sp = Speaker(contours, config, fit.params, fit.start, fit.report, texture)
    save_speaker(work / "speaker.pt", sp)
    plot_fit(work / "fit.png", fit, fit.geometry, config.layout.x().numpy(), config.layout.kind().numpy())
    lips = sp.model()(contours, "adapted")
    write_lip_mesh(work / "lips.ply", lip_mesh_arrays(lips))
    rep = fit.report
    return sp, (f"fit: {rep['covered_sections']}/{rep['sections']} sections, median residual "
                f"{rep['residual_rms_mm_median']:.3f} mm (thickness only "
                f"{rep['residual_rms_mm_thickness_median']:.3f} mm), targets {rep['targets_s']:.2f} s + "
                f"optimisation {rep['optimize_s']:.2f} s → {work / 'lips.ply'}: "
                f"{lips.verts.shape[-2]} vertices, {len(lips.faces)} triangles")


def _synthetic_speaker(s: DemoSettings, work: Path):
    """Stages 1-3 with the synthetic speaker; yields summary lines, returns (speaker, motion)."""
    from .fitting.scanio import load_scan
    from .geometry.contours import contours_from_dict
    from .motion.pca import fit_motion, save_motion
    from .sources.synth import SpeakerParams, make_speaker, synth_postures, write_speaker

    t0 = time.perf_counter()
    params = SpeakerParams.from_seed(s.seed)
    speaker = make_speaker(params)
    paths = write_speaker(speaker, work)
    scan = load_scan(paths["scan"])
    contours = contours_from_dict(speaker.contours)
    yield (f"synthetic speaker {s.seed}: mouth {params.mouth_width_mm:.1f} mm wide, scan {len(scan.vertices)} "
           f"points → {work} ({time.perf_counter() - t0:.1f} s)")
    sp, line = _fit_stage(scan, contours, speaker.texture, work)
    yield line
    t0 = time.perf_counter()
    motion = fit_motion(synth_postures(s.seed, s.postures), s.components)
    save_motion(motion, work / "motion.npz")
    yield (f"motion: {s.components} components explain {100 * float(motion.cumulative_ratio()[-1]):.1f} % of "
           f"{s.postures} postures → {work / 'motion.npz'} ({time.perf_counter() - t0:.1f} s)")
    return sp, motion


def _ict_speaker(s: DemoSettings, work: Path):
    """Stages 1-3 with the shipped ICT face (identity ``s.seed``); yields summary lines, returns
    (speaker, motion)."""
    from .geometry.contours import contours_from_dict
    from .motion.pca import fit_motion, save_motion
    from .motion.postures import ict_postures
    from .sources.ict import write_ict
    from .sources.ict.faces import mouth_scan_settings
    from .sources.ict.packaged import load_packaged
    from .sources.scanner import scan_mesh
    from .speech.visemes import append_visemes, as_table, viseme_postures

    t0 = time.perf_counter()
    model = load_packaged()
    paths = write_ict(model, work / "ict", seed=s.seed)
    doc = json.loads(paths["contours"].read_text())
    import trimesh

    scan = scan_mesh(trimesh.load(paths["face"], process=False), mouth_scan_settings(doc))
    contours = contours_from_dict(doc)
    yield (f"ICT face (identity {s.seed}, the shipped ICT Face Model Light): mouth "
           f"{float(contours.outer_upper[-1, 0] - contours.outer_upper[0, 0]):.1f} mm wide, scan "
           f"{len(scan.vertices)} points → {work / 'ict'} ({time.perf_counter() - t0:.1f} s)")
    sp, line = _fit_stage(scan, contours, None, work)
    yield line
    t0 = time.perf_counter()
    ps = ict_postures(model, s.seed, s.postures)
    ps = append_visemes(ps, viseme_postures(ps, as_table(None)), 0.5 * s.postures)
    motion = fit_motion(ps, s.components)
    save_motion(motion, work / "motion.npz")
    yield (f"motion: {s.components} components explain {100 * float(motion.cumulative_ratio()[-1]):.1f} % of "
           f"{ps.n_postures} postures ({s.postures} + visemes) → {work / 'motion.npz'} "
           f"({time.perf_counter() - t0:.1f} s)")
    return sp, motion


def sheet_picks(transcript, classes, grid, max_tiles: int = SHEET_MAX) -> list[tuple[int, str, str]]:
    """The contact sheet's close-ups: ``(frame, label, class)`` at the middle (the nearest frame)
    of the first phone of every run of phones of one of :data:`SHEET_CLASSES`, in time order, at
    most ``max_tiles``."""
    picks, prev = [], None
    for p, cls in zip(transcript.phones, classes):
        if cls in SHEET_CLASSES and cls != prev:
            picks.append((grid.nearest_frame(p.centre_s), p.label, cls))
        prev = cls
    return picks[:max_tiles]


def contact_sheet(ff, path: Path, picks, columns: int = 4, tile: tuple[int, int] = (320, 240)) -> None:
    """A grid of mouth close-ups (``tile`` = (width, height) pixels each, ``columns`` a row), one
    per ``(frame, label, class)`` of ``picks`` (front view), each captioned with its frame, time
    and phone."""
    tw, th = tile
    import tempfile

    from PIL import Image, ImageDraw

    from .io.outputs import atomic_path
    from .speaking.framesfile import subset_frames
    from .stimuli.one_video import VideoSettings, render_video

    if not picks:
        raise ConfigError("picks: expected at least one frame for the contact sheet, got none")
    frames = [k for k, _, _ in picks]
    with tempfile.TemporaryDirectory() as tmp:
        sub = subset_frames(ff, frames)
        render_video(sub, None, VideoSettings(width=tw, height=th, camera="front", framing="mouth",
                                              png_dir=Path(tmp) / "png"))
        imgs = [Image.open(p).convert("RGB") for p in sorted((Path(tmp) / "png").glob("frame_*.png"))]
    rows = (len(imgs) + columns - 1) // columns
    # empty tiles take the renders' own background (the top-left pixel), not a white block
    sheet = Image.new("RGB", (columns * tw, rows * th), imgs[0].getpixel((0, 0)))
    for i, (im, (k, label, cls)) in enumerate(zip(imgs, picks)):
        d = ImageDraw.Draw(im)
        d.text((6, 6), f"frame {k}  t={ff.time[k]:.2f}s  /{label}/ {cls}", fill=(255, 255, 255))
        sheet.paste(im, ((i % columns) * tw, (i // columns) * th))
    with atomic_path(path) as tmp_path:
        sheet.save(tmp_path, format="PNG")
