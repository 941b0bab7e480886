"""``liptorch synth``: write a synthetic speaker (scan, contours, texture, ground truth)."""
from __future__ import annotations

from ..errors import ConfigError
from ._common import check_number, check_seed, MAX_POSTURES, MAX_NOISE_MM


def add_parser(sub) -> None:
    s = sub.add_parser("synth", help="write a synthetic speaker (scan, contours, texture, ground truth)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--noise-mm", type=float, default=0.1, help="range noise of the virtual scan")
    s.add_argument("--postures", type=int, default=0, help="also write N face postures (postures.npz)")
    s.add_argument("-o", "--output", required=True, help="output folder")
    s.set_defaults(func=run)


def run(a) -> None:
    from ..io.outputs import check_output_dir, check_output_file, output_folder
    from ..sources.synth import SpeakerParams, make_speaker, write_speaker

    out = check_output_dir(a.output, arg="-o")
    for name in ("scan.ply", "gt.ply", "contours.json", "texture.png") + (("postures.npz",) if a.postures else ()):
        check_output_file(out / name, arg="-o")
    check_seed("--seed", a.seed)
    check_number("--noise-mm", a.noise_mm, 0.0, MAX_NOISE_MM)
    if not 0 <= a.postures <= MAX_POSTURES:
        raise ConfigError(f"--postures: expected a count in 0 … {MAX_POSTURES}, got {a.postures}")
    speaker = make_speaker(SpeakerParams.from_seed(a.seed))
    postures = None
    if a.postures:  # made before anything is written: an error leaves no partial speaker
        from ..sources.synth import synth_postures
        postures = synth_postures(a.seed, a.postures)
    with output_folder(out):  # all files or none
        paths = write_speaker(speaker, out, noise_mm=a.noise_mm)
        if postures is not None:
            from ..io.postureset import save_postures
            save_postures(postures, out / "postures.npz")
            paths = {**paths, "postures": out / "postures.npz"}
    for k, p in paths.items():
        print(f"{k}: {p}")
