"""Shared helpers of the command modules: argument types, range checks and limits."""
from __future__ import annotations

import argparse
import math

from ..errors import ConfigError


def parse_vec3(text: str) -> tuple[float, float, float]:
    """argparse type: ``X,Y,Z`` -> three floats."""
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y,Z numbers, got {text!r}") from None
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"expected 3 comma-separated numbers, got {text!r}")
    return vals


def parse_expr(text: str) -> tuple[str, float]:
    """argparse type: ``NAME=WEIGHT`` (or ``NAME``, weight 1) -> (name, weight)."""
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


def print_mesh_summary(mesh, path) -> None:
    """The one line a command prints after writing a lip mesh: vertices, triangles, extent."""
    v = mesh.verts.detach()
    ext = v[mesh.region == 0]
    print(f"wrote {path}: {v.shape[-2]} vertices, {len(mesh.faces)} triangles, "
          f"{int(mesh.section.max()) + 1} sections; visible lip {int((mesh.region == 0).sum())} vertices, "
          f"extent {float(ext[:, 0].max() - ext[:, 0].min()):.1f} × {float(ext[:, 1].max() - ext[:, 1].min()):.1f} mm")
