"""Command-line interface: ``liptorch <command> ...``.

Each command turns its arguments into the library's settings dataclasses and calls the library;
no argparse namespace travels further.  A :class:`~liptorch.errors.LiptorchError` is printed as
one line (``error: ...``) without a traceback and the exit status is 2.
"""
from __future__ import annotations

import argparse
import logging
import signal
import sys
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


# --------------------------------------------------------------------------- commands
def cmd_lips(a) -> None:
    from .contours import load_contours
    from .meshio import lip_mesh_arrays, write_lip_mesh
    from .model import LipConfig, LipModel

    contours = load_contours(a.contours)
    model = LipModel(LipConfig(depth_mm=a.depth_mm, allow_any_depth=a.allow_any_depth))
    mesh = model(contours, a.stage)
    write_lip_mesh(a.output, lip_mesh_arrays(mesh))
    _summary(mesh, a.output)


def _summary(mesh, path) -> None:
    v = mesh.verts.detach()
    ext = v[mesh.region == 0]
    print(f"wrote {path}: {v.shape[-2]} vertices, {len(mesh.faces)} triangles, "
          f"{int(mesh.section.max()) + 1} sections; visible lip {int((mesh.region == 0).sum())} vertices, "
          f"extent {float(ext[:, 0].max() - ext[:, 0].min()):.1f} × {float(ext[:, 1].max() - ext[:, 1].min()):.1f} mm")


def cmd_synth(a) -> None:
    from .synth import SpeakerParams, make_speaker, write_speaker

    speaker = make_speaker(SpeakerParams.from_seed(a.seed))
    paths = write_speaker(speaker, a.output, noise_mm=a.noise_mm)
    if a.postures:
        from .postures import save_postures
        from .synth import synth_postures
        save_postures(synth_postures(a.seed, a.postures), Path(a.output) / "postures.npz")
        paths = {**paths, "postures": Path(a.output) / "postures.npz"}
    for k, p in paths.items():
        print(f"{k}: {p}")


def cmd_scan(a) -> None:
    import trimesh

    from .errors import ScanError
    from .fileio import atomic_path
    from .scanner import ScanSettings, virtual_scan

    try:
        mesh = trimesh.load(a.mesh, force="mesh", process=False)
    except (ValueError, OSError) as exc:
        raise ScanError(f"mesh: could not read {a.mesh} ({exc})") from None
    settings = ScanSettings(axis_origin=a.axis_origin, axis_direction=a.axis_direction, front=a.front,
                            dtheta_deg=a.dtheta_deg, dz_mm=a.dz_mm, noise_mm=a.noise_mm, seed=a.seed)
    t0 = time.perf_counter()
    image = virtual_scan(mesh, settings)
    out = Path(a.output)
    if out.suffix == ".npz":
        image.save_npz(out)
    else:
        m = image.to_mesh()
        with atomic_path(out) as tmp:
            m.export(tmp)
    hits = int((~__import__("numpy").isnan(image.r)).sum())
    print(f"wrote {out}: {image.r.shape[0]}×{image.r.shape[1]} rays, {hits} hits, {time.perf_counter() - t0:.2f} s")


def cmd_ict(a) -> None:
    from .ict import ICTModel, write_ict

    if (a.npz is None) == (a.facekit is None):
        raise ConfigError("ict: expected exactly one of --npz PATH or --facekit DIR")
    model = ICTModel.from_npz(a.npz) if a.npz else ICTModel.from_facekit(a.facekit)
    paths = write_ict(model, a.output, seed=a.seed, expressions=dict(a.expr or []))
    for k, p in paths.items():
        print(f"{k}: {p}")


def cmd_demo(a) -> None:
    from .demo import DemoSettings, run_demo

    for line in run_demo(DemoSettings(output=Path(a.output), seed=a.seed)):
        print(line)


# --------------------------------------------------------------------------- parser
class UsageError(LiptorchError):
    """A command line argparse refused (an unknown option, a missing or malformed argument)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``error: liptorch lips: argument --depth-mm: ...`` (exit 2)."""

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


class Terminated(BaseException):
    """SIGTERM arrived: unwinds like KeyboardInterrupt, so temporaries are removed."""


def _on_sigterm(signum, frame):
    raise Terminated(signum)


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
    s.add_argument("-o", "--output", required=True, help="scan.ply (triangulated) or scan.npz (range image)")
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
    s.add_argument("--expr", type=_expr, nargs="*", metavar="NAME=W", help="expression weights, e.g. jawOpen=0.3")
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
    then removed, so nothing that looks finished is left) and print one line.
    """
    old_term = None
    try:
        old_term = signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave signals alone
        pass
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
        logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
        args.func(args)
    except LiptorchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted (SIGINT); no output was completed by the interrupted step", file=sys.stderr)
        return 130
    except Terminated:
        print("error: terminated (SIGTERM); no output was completed by the interrupted step", file=sys.stderr)
        return 143
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    return 0


if __name__ == "__main__":
    sys.exit(main())
