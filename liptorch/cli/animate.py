"""``liptorch animate``: per-frame lips of a fitted speaker from PCA-predicted contours."""
from __future__ import annotations

import json
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("animate", help="regenerate the lips for every frame of a sequence")
    p.add_argument("speaker", help="speaker file from `liptorch fit`")
    p.add_argument("motion", help="motion model from `liptorch motion`")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--coeffs", help="coefficient sequence (.npz with coeffs and fps, or CSV time,c0..)")
    src.add_argument("--arkit", help="ARKit / Live Link Face CSV (ICT-based speakers)")
    p.add_argument("--arkit-fps", default="60", help="timecode frame rate of the ARKit CSV")
    p.add_argument("--arkit-neutral", metavar="first|REST.csv",
                   help="subtract a rest calibration: the capture's first frame, or the mean "
                        "frame of a Live Link CSV of the face at rest")
    p.add_argument("--no-seal", action="store_true",
                   help="ARKit: do not seal the lips of frames with MouthClose >= 0.9 x JawOpen")
    p.add_argument("-o", "--output", required=True, help="frames.npz")
    p.add_argument("--report", help="contact.json")
    p.add_argument("--no-contact", action="store_true", help="skip contact detection and correction")
    p.add_argument("--chunk", type=int, default=2048, help="frames per batch (1..100000)")
    p.add_argument("--backend", choices=("auto", "native", "torch"), default="auto",
                   help="auto: the native C kernel where it applies (CPU), else PyTorch")
    p.set_defaults(func=run)


def run(a) -> None:
    import torch
    from tqdm import tqdm

    from ..animation.animator import LipAnimator, run_animation
    from ..animation.strength import run_with_strength
    from ..errors import ConfigError
    from ..io.outputs import check_output_file, output_group, write_text_atomic
    from ..motion.arkit import arkit_sequence
    from ..motion.sequences import check_coeffs, load_coeffs
    from ..speaking.framesfile import pack_frames, save_frames
    from ..motion.pca import load_motion
    from ..io.rates import MAX_FRAMES, parse_fps
    from ..fitting.speaker import load_speaker

    # every output and argument is checked before any work
    out = check_output_file(a.output, arg="-o/--output", suffixes=(".npz",))
    if a.report is not None:
        rep = check_output_file(a.report, arg="--report")
        if rep.resolve() == out.resolve():
            raise ConfigError(f"--report: expected another file than -o/--output, got {a.report}")
    if not 1 <= a.chunk <= MAX_FRAMES:
        raise ConfigError(f"--chunk: expected 1 to {MAX_FRAMES} frames per batch, got {a.chunk}")
    arkit_fps = parse_fps(a.arkit_fps, "--arkit-fps") if a.arkit else None
    if a.arkit_neutral is not None:
        if not a.arkit:
            raise ConfigError("--arkit-neutral: expected it with --arkit, got --coeffs")
        if a.arkit_neutral != "first" and not Path(a.arkit_neutral).is_file():
            raise ConfigError(f"--arkit-neutral: expected 'first' or an existing Live Link CSV, "
                              f"got {a.arkit_neutral!r}")
    speaker = load_speaker(a.speaker)
    motion = load_motion(a.motion)
    if a.coeffs:
        seq = load_coeffs(a.coeffs, motion.n_components)
        source = f"coefficient file {a.coeffs}"
    else:
        seq = arkit_sequence(motion, a.arkit, fps=arkit_fps, neutral=a.arkit_neutral)
        source = f"ARKit file {a.arkit} (as motion coefficients)"
    check_coeffs(source, seq.coeffs, motion)
    animator = LipAnimator.from_speaker(speaker, motion, chunk=a.chunk, contact=not a.no_contact,
                                       backend=a.backend)
    coeffs = torch.as_tensor(seq.coeffs, dtype=torch.float32)
    seal = None
    if seq.seal is not None and not a.no_seal and not a.no_contact:
        seal = seq.seal if seq.strength is None else seq.strength
    with tqdm(total=len(coeffs), unit="frame", desc="animate", disable=None) as bar:
        if seal is None:
            lips, corrected, report = run_animation(animator, coeffs, progress=bar.update)
        else:  # graded closures (ARKit: MouthClose rising toward JawOpen)
            lips, corrected, report = run_with_strength(animator, coeffs, seal, progress=bar.update)
    ff = pack_frames(speaker, motion, lips, seq.coeffs, seq.fps, seq.time, corrected, texture=speaker.texture)
    with output_group():  # frames file and report appear together or not at all
        save_frames(ff, out)
        if a.report:
            write_text_atomic(a.report, json.dumps(report, indent=1))
    print(f"wrote {a.output}: {report['frames']} frames at {seq.fps} fps, {report['contact_frames']} with lip contact "
          f"(max penetration {report['max_penetration_before_mm']:.2f} mm → {report['max_penetration_after_mm']:.2f} mm), "
          f"{report['sealed_frames']} sealed, {report['frames_per_s']:.0f} frames/s ({report['backend']})")
