"""Command-line interface: ``liptorch <command> ...``.

Each command turns its arguments into the library's settings dataclasses and calls the library;
no argparse namespace travels further.  A :class:`~liptorch.errors.LiptorchError` is printed as
one line (``error: ...``) without a traceback and the exit status is 2.
"""
from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import warnings
import time
from pathlib import Path

from .errors import ConfigError, LiptorchError

log = logging.getLogger("liptorch")


def _vec3(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z numbers, got {text!r}") from None
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"expected 3 comma-separated numbers, got {text!r}")
    return vals


def _expr(text: str) -> tuple[str, float]:
    name, sep, val = text.partition("=")
    try:
        return name, float(val) if sep else 1.0
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=WEIGHT, got {text!r}") from None


# --------------------------------------------------------------------------- argument checks
def check_number(name: str, value: float, lo: float, hi: float, *, lo_open: bool = False) -> float:
    """A finite CLI number within [lo, hi] (or (lo, hi]); else a one-line ConfigError naming it."""
    ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        raise ConfigError(f"{name}: expected a number in {'(' if lo_open else '['}{lo:g}, {hi:g}], got {value!r}")
    return value


def check_seed(name: str, value: int | None) -> int | None:
    if value is not None and not 0 <= value < 2 ** 63:
        raise ConfigError(f"{name}: expected an integer in 0 … 2^63-1, got {value}")
    return value


def check_vec3(name: str, v: tuple[float, float, float], *, nonzero: bool = False,
               limit: float = 1e6) -> tuple[float, float, float]:
    if not all(math.isfinite(x) for x in v) or max(abs(x) for x in v) > limit:
        raise ConfigError(f"{name}: expected 3 finite numbers within ±{limit:g}, got {','.join(f'{x:g}' for x in v)}")
    if nonzero and max(abs(x) for x in v) < 1e-9:
        raise ConfigError(f"{name}: expected a non-zero direction, got {','.join(f'{x:g}' for x in v)}")
    return v


#: Expression weights `ict --expr` accepts: ARKit blendshape weights, 0 (neutral) … 1 (full).
EXPR_RANGE = (0.0, 1.0)
#: Largest posture count of `synth --postures`: each is a whole synthetic face of about 10^5 vertices
#: (1.2 MB float32), so 500 are 0.6 GB.
MAX_POSTURES = 500
#: Largest range noise of `scan --noise-mm` and `synth --noise-mm` (mm).
MAX_NOISE_MM = 10.0


# --------------------------------------------------------------------------- commands
def cmd_lips(a) -> None:
    from .contours import load_contours
    from .fileio import check_output_file
    from .meshio import LIP_MESH_SUFFIXES, lip_mesh_arrays, write_lip_mesh
    from .model import LipConfig, LipModel

    out = check_output_file(a.output, arg="-o", suffixes=LIP_MESH_SUFFIXES)
    check_number("--depth-mm", a.depth_mm, 0.0, 100.0, lo_open=True)
    contours = load_contours(a.contours)
    model = LipModel(LipConfig(depth_mm=a.depth_mm, allow_any_depth=a.allow_any_depth))
    mesh = model(contours, a.stage)
    write_lip_mesh(out, lip_mesh_arrays(mesh))
    _summary(mesh, out)


def _summary(mesh, path) -> None:
    v = mesh.verts.detach()
    ext = v[mesh.region == 0]
    print(f"wrote {path}: {v.shape[-2]} vertices, {len(mesh.faces)} triangles, "
          f"{int(mesh.section.max()) + 1} sections; visible lip {int((mesh.region == 0).sum())} vertices, "
          f"extent {float(ext[:, 0].max() - ext[:, 0].min()):.1f} × {float(ext[:, 1].max() - ext[:, 1].min()):.1f} mm")


def cmd_synth(a) -> None:
    from .fileio import check_output_dir, check_output_file, output_folder
    from .synth import SpeakerParams, make_speaker, write_speaker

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
        from .synth import synth_postures
        postures = synth_postures(a.seed, a.postures)
    with output_folder(out):  # all files or none
        paths = write_speaker(speaker, out, noise_mm=a.noise_mm)
        if postures is not None:
            from .postures import save_postures
            save_postures(postures, out / "postures.npz")
            paths = {**paths, "postures": out / "postures.npz"}
    for k, p in paths.items():
        print(f"{k}: {p}")


#: Output formats of `scan -o`: a triangulated mesh, or the range image itself.
SCAN_SUFFIXES = (".ply", ".obj", ".stl", ".npz")


def cmd_scan(a) -> None:
    import numpy as np

    from .fileio import atomic_path, check_output_file
    from .scanio import read_mesh
    from .scanner import ScanSettings, virtual_scan

    out = check_output_file(a.output, arg="-o", suffixes=SCAN_SUFFIXES)
    check_vec3("--axis-origin", a.axis_origin)
    check_vec3("--axis-direction", a.axis_direction, nonzero=True)
    check_vec3("--front", a.front, nonzero=True)
    check_number("--dtheta-deg", a.dtheta_deg, 0.0, 90.0, lo_open=True)
    check_number("--dz-mm", a.dz_mm, 0.0, 1000.0, lo_open=True)
    check_number("--noise-mm", a.noise_mm, 0.0, MAX_NOISE_MM)
    check_seed("--seed", a.seed)
    mesh = read_mesh(a.mesh, "mesh")
    settings = ScanSettings(axis_origin=a.axis_origin, axis_direction=a.axis_direction, front=a.front,
                            dtheta_deg=a.dtheta_deg, dz_mm=a.dz_mm, noise_mm=a.noise_mm, seed=a.seed)
    t0 = time.perf_counter()
    image = virtual_scan(mesh, settings)
    if out.suffix.lower() == ".npz":
        image.save_npz(out)
    else:
        m = image.to_mesh()
        with atomic_path(out) as tmp:
            m.export(tmp, file_type=out.suffix.lower()[1:])
    hits = int((~np.isnan(image.r)).sum())
    print(f"wrote {out}: {image.r.shape[0]}×{image.r.shape[1]} rays, {hits} hits, {time.perf_counter() - t0:.2f} s")


def cmd_ict(a) -> None:
    from .fileio import check_output_dir, check_output_file, output_folder
    from .ict import ICTModel, write_ict

    if (a.npz is None) == (a.facekit is None):
        raise ConfigError("ict: expected exactly one of --npz PATH or --facekit DIR")
    out = check_output_dir(a.output, arg="-o")
    for name in ("face.ply", "gt.ply", "contours.json"):
        check_output_file(out / name, arg="-o")
    pack = check_output_file(a.pack, arg="--pack", suffixes=(".npz",)) if a.pack else None
    check_seed("--seed", a.seed)
    expressions = {}
    for name, w in a.expr or []:
        if not (math.isfinite(w) and EXPR_RANGE[0] <= w <= EXPR_RANGE[1]):
            raise ConfigError(f"--expr {name}: expected a weight in [{EXPR_RANGE[0]:g}, {EXPR_RANGE[1]:g}] "
                              f"(ARKit blendshape weights), got {w!r}")
        if name in expressions:
            raise ConfigError(f"--expr: expected each expression once, got {name!r} twice")
        expressions[name] = w
    model = ICTModel.from_npz(a.npz) if a.npz else ICTModel.from_facekit(a.facekit)
    with output_folder(out):  # all files or none
        paths = write_ict(model, out, seed=a.seed, expressions=expressions)
    if pack is not None:
        paths["pack"] = model.save_npz(pack)
    for k, p in paths.items():
        print(f"{k}: {p}")


def cmd_demo(a) -> None:
    from .demo import DemoSettings, run_demo
    from .fileio import check_output_dir, check_output_file

    out = check_output_file(a.output, arg="-o", suffixes=(".mp4", ".mov"))
    check_output_file(out.with_name(out.stem + "_profile" + out.suffix), arg="-o")
    check_output_file(out.with_name(out.stem + "_contact_sheet.png"), arg="-o")
    check_output_dir(out.parent / "demo", arg="-o")
    check_seed("--seed", a.seed)
    for line in run_demo(DemoSettings(output=out, seed=a.seed)):
        print(line)


# --------------------------------------------------------------------------- parser
class UsageError(LiptorchError):
    """A command line argparse refused (an unknown option, a missing or malformed argument)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``error: liptorch lips: argument --depth-mm: ...`` (exit 2)."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


def _on_signal(signum, frame):
    from .fileio import Terminated, note_signal

    note_signal(signum)
    raise KeyboardInterrupt if signum == signal.SIGINT else Terminated(signum)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="liptorch", description="Speaker-specific 3D lip models from range scans.")
    p.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    s = sub.add_parser("lips", help="build the lip mesh of a contour file")
    s.add_argument("--contours", required=True, help="liptorch-contours/1 JSON file")
    s.add_argument("--stage", choices=("basic", "thickness"), default="thickness")
    s.add_argument("--depth-mm", type=float, default=12.0, help="d_c of the depth model (8 < d_c < 20)")
    s.add_argument("--allow-any-depth", action="store_true", help="accept d_c outside (8, 20)")
    s.add_argument("-o", "--output", required=True, help="lips.ply (with labels) or lips.obj (with UVs)")
    s.set_defaults(func=cmd_lips)

    s = sub.add_parser("synth", help="write a synthetic speaker (scan, contours, texture, ground truth)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--noise-mm", type=float, default=0.1, help="range noise of the virtual scan")
    s.add_argument("--postures", type=int, default=0, help="also write N face postures (postures.npz)")
    s.add_argument("-o", "--output", required=True, help="output folder")
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("scan", help="virtual laser range scan of a mesh")
    s.add_argument("mesh")
    s.add_argument("-o", "--output", required=True,
                   help="scan.ply / .obj / .stl (triangulated) or scan.npz (range image)")
    s.add_argument("--axis-origin", type=_vec3, default=(0.0, 0.0, 0.0), metavar="X,Y,Z")
    s.add_argument("--axis-direction", type=_vec3, default=(0.0, 1.0, 0.0), metavar="X,Y,Z")
    s.add_argument("--front", type=_vec3, default=(0.0, 0.0, 1.0), metavar="X,Y,Z",
                   help="direction from the axis toward the face")
    s.add_argument("--dtheta-deg", type=float, default=0.7)
    s.add_argument("--dz-mm", type=float, default=0.6)
    s.add_argument("--noise-mm", type=float, default=0.1)
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(func=cmd_scan)

    s = sub.add_parser("ict", help="build an ICT Face Model face and its lip contours")
    s.add_argument("--npz", help="packed ict_face_dev.npz")
    s.add_argument("--facekit", help="ICT-FaceKit checkout (FaceXModel/*.obj)")
    s.add_argument("--seed", type=int, default=None, help="identity seed (0 or none: the neutral identity)")
    s.add_argument("--expr", type=_expr, nargs="*", metavar="NAME=W",
                   help="expression weights in [0, 1] (ARKit blendshapes), e.g. jawOpen=0.3")
    s.add_argument("--pack", metavar="NPZ",
                   help="also write the loaded model as a packed npz (load it later with --npz)")
    s.add_argument("-o", "--output", required=True, help="output folder")
    s.set_defaults(func=cmd_ict)

    s = sub.add_parser("demo", help="the built-in synthetic speaker end to end")
    s.add_argument("-o", "--output", default="renders/demo.mp4")
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(func=cmd_demo)

    from .commands import animate, export, fit, motion, postures, render, stimuli

    for mod in (fit, export, postures, motion, animate, render, stimuli):  # later pipeline stages
        mod.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run one command; return the exit status (0, 2 for an error, 130 for SIGINT, 143 for SIGTERM).

    SIGINT and SIGTERM unwind the command (every output is written through a temporary that is
    then removed, so nothing that looks finished is left; once a signal arrived no output is
    completed even if a library swallowed the exception) and print one line.
    """
    from .fileio import Terminated, note_signal, signalled

    note_signal(None)
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, _on_signal)
        except ValueError:  # not the main thread: leave signals alone
            pass
    code = 0
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
        logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
        with warnings.catch_warnings():
            if not args.verbose:  # numpy's overflow/invalid-value warnings on absurd input: the error says it
                warnings.simplefilter("ignore", RuntimeWarning)
            args.func(args)
    except LiptorchError as exc:
        if signalled() is None:
            print(f"error: {exc}", file=sys.stderr)
        code = 2
    except KeyboardInterrupt:
        if signalled() is None:
            note_signal(signal.SIGINT)
    except Terminated:
        if signalled() is None:
            note_signal(signal.SIGTERM)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    got = signalled()
    if got is not None:  # also when a library swallowed the exception and the command went on
        name = "SIGINT" if got == signal.SIGINT else "SIGTERM"
        print(f"error: interrupted ({name}); no output of the interrupted step was completed", file=sys.stderr)
        return 130 if got == signal.SIGINT else 143
    return code


if __name__ == "__main__":
    sys.exit(main())
