"""Lips that move like a talker's: liptorch against real articulography (issue 21's table).

    PYTHONPATH=. .venv/bin/python experiments/talker_kinematics.py [TOKEN.mat ...]
        [--identity 4242] [--out DIR] [--fps 100]

For the identity it builds the speaker as ``experiments/articulation.py`` does, through the
command line (``ict --seed N``, ``scan --noise-mm 0.1``, ``fit``, ``postures --count 200
--visemes``, ``motion --components 12``; cached in ``--out DIR/ict<seed>/``).  Then, for the
shipped token (``../shared/data/ema/F01_B01_S01_R01_N.mat``, development only: it is never
copied into the repository) and every other token given (MVIEW .mat, or a CSV of sensor tracks
with ``--textgrid`` beside it as ``NAME.TextGrid``):

1. ``liptorch kinematics --ema TOKEN --write-textgrid --write-wav``: the token's own alignment
   and audio;
2. ``liptorch speak`` on that TextGrid at ``--fps`` (100, the sensors' rate);
3. ``liptorch kinematics frames.npz --ema TOKEN --report --plot``

and prints one row per token: aperture r, the onset and release error of every bilabial closure
(ms, liptorch − talker), their mean |error|, the aperture range ratio (5–95 %) and the fastest lip
motion, liptorch vs talker (ratio), with the acceptance beside them (r ≥ 0.85, mean |error| ≤ 20
ms, range 0.8–1.25×, fastest ≤ 1.3×).  Beside each token's row, the same speaker and
alignment without the closure gestures (:mod:`liptorch.speech.gestures` disabled: the Cohen &
Massaro blend alone, with the stress scaling).  The reports and plots are in ``--out``.

Measured (identity 4242, 100 fps; one development token, the acceptance is checked on held-out
talkers):

=========================  ==========  ================  ================  =====  =============
token                      aperture r  onset error, ms   release error,    range  fastest mm/s
                                                         ms                ratio  (ratio)
=========================  ==========  ================  ================  =====  =============
F01, closure gestures      0.62        −18, +17, +17     +32, +65, +44     0.88   275/218 (1.26)
F01, blend only            0.65        −13, +23, +20     +25, +60, +40     0.88   293/218 (1.35)
=========================  ==========  ================  ================  =====  =============
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "experiments"))

from articulation import build_speaker, cli  # noqa: E402

SHIPPED = (ROOT / ".." / "shared" / "data" / "ema" / "F01_B01_S01_R01_N.mat").resolve()


def run_token(token: Path, spk: Path, motion: Path, out: Path, fps: str,
              speak_args: tuple = ()) -> dict:
    name = token.stem
    tg, wav = out / f"{name}.TextGrid", out / f"{name}.wav"
    if token.suffix.lower() == ".mat":
        cli("kinematics", "--ema", token, "--write-textgrid", tg, "--write-wav", wav)
    else:
        tg = token.with_suffix(".TextGrid")
    frames = out / f"{name}.npz"
    cli("speak", spk, motion, "--textgrid", tg, "--fps", fps, "-o", frames, *speak_args)
    report = out / f"{name}.kinematics.json"
    extra = () if token.suffix.lower() == ".mat" else ("--textgrid", tg)
    cli("kinematics", frames, "--ema", token, *extra, "--report", report, "--plot",
        out / f"{name}.kinematics.png")
    return json.loads(report.read_text())


def blend_only(token: Path, spk: Path, motion: Path, out: Path, fps: str) -> dict:
    """The same route without the closure gestures (``ClosureKinematics(enabled=False)``,
    through the library: ``speak`` has no option for it), for the side-by-side row."""
    from liptorch.fitting.speaker import load_speaker
    from liptorch.motion.pca import load_motion
    from liptorch.speaking.framesfile import save_frames
    from liptorch.speaking.utterance import SpeakSettings, speak
    from liptorch.speech.coarticulation import CoarticulationSettings
    from liptorch.speech.gestures import ClosureKinematics
    from liptorch.speech.transcripts import read_transcript

    name = token.stem
    tg = out / f"{name}.TextGrid" if token.suffix.lower() == ".mat" else token.with_suffix(
        ".TextGrid")
    settings = SpeakSettings(fps=fps, coarticulation=CoarticulationSettings(
        closure=ClosureKinematics(enabled=False)))
    (u,) = speak(load_speaker(spk), load_motion(motion), [read_transcript(tg)], settings)
    frames = out / f"{name}.blend.npz"
    save_frames(u.frames, frames)
    report = out / f"{name}.blend.kinematics.json"
    extra = () if token.suffix.lower() == ".mat" else ("--textgrid", tg)
    cli("kinematics", frames, "--ema", token, *extra, "--report", report)
    return json.loads(report.read_text())


def row(name: str, r: dict) -> str:
    def ms(key):
        return ", ".join("–" if c[key] is None else f"{c[key]:+.0f}" for c in r["closures"])
    sp = r["speed_mm_s"]
    mean = r["mean_abs_error_ms"]
    ok = [r["aperture_r"] >= 0.85, mean is not None and mean <= 20,
          0.8 <= r["range_ratio"] <= 1.25, r["fastest_ratio"] <= 1.3]
    return (f"| {name} | {r['aperture_r']:.2f} | {ms('onset_error_ms')} | "
            f"{ms('release_error_ms')} | {'–' if mean is None else f'{mean:.0f}'} | "
            f"{r['range_ratio']:.2f} | {sp['liptorch']['fastest_mm_s']:.0f} vs "
            f"{sp['talker']['fastest_mm_s']:.0f} ({r['fastest_ratio']:.2f}x) | "
            f"{'/'.join('yes' if k else 'no' for k in ok)} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("tokens", nargs="*", type=Path, help="more tokens (.mat, or .csv with a "
                                                        "TextGrid of the same name)")
    ap.add_argument("--identity", type=int, default=4242)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--fps", default="100")
    a = ap.parse_args()
    out = a.out or Path(tempfile.mkdtemp(prefix="talker_kinematics-"))
    out.mkdir(parents=True, exist_ok=True)
    spk, motion = build_speaker(a.identity, out / f"ict{a.identity}")
    tokens = ([SHIPPED] if SHIPPED.is_file() else []) + list(a.tokens)
    if not tokens:
        raise SystemExit(f"no token: {SHIPPED} is missing and none was given")
    print(f"identity {a.identity}, {a.fps} fps; reports and plots in {out}")
    print("| token | aperture r | closure onset error, ms | release error, ms | mean abs, ms "
          "| range ratio | fastest, liptorch vs talker mm/s | r/timing/range/speed ok |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for token in tokens:
        token = token.resolve()
        print(row(token.stem, run_token(token, spk, motion, out, a.fps)), flush=True)
        print(row(f"{token.stem}, blend only", blend_only(token, spk, motion, out, a.fps)),
              flush=True)


if __name__ == "__main__":
    main()
