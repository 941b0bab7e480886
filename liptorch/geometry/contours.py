"""Lip contours: the ``liptorch-contours/1`` file, its validation, and arc-length resampling.

File format (JSON)::

    {"format": "liptorch-contours/1", "units": "mm",
     "axis": {"origin": [x, y, z], "direction": [0, 1, 0], "front": [0, 0, 1]},
     "outer_upper": [[x, y, z], ...], "outer_lower": [...],
     "inner_upper": [...], "inner_lower": [...],
     "texture": {"theta_range_deg": [lo, hi], "z_range_mm": [lo, hi]}}

``axis.front`` (optional) is the direction from the axis toward the face (θ = 0); without it the
direction toward the mouth centre is used.  ``texture`` (optional) says how the scan's cylindrical
texture image maps onto (θ, z).  Polylines run from one mouth corner to the other; both outer ones
share their corners (0.5 mm).  Canonical orientation inside liptorch: increasing θ (from the
speaker's right corner to the left one for a face looking along ``front`` with ``direction`` up);
reversed polylines are reversed back with a log message.
"""
from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from .cylinder import CylinderFrame
from .polyline import resample_polyline
from ..errors import ContourError
from ..io.outputs import write_text_atomic
from ..io.text import read_text

log = logging.getLogger(__name__)

FORMAT = "liptorch-contours/1"
UNITS = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
KEYS = ("outer_upper", "outer_lower", "inner_upper", "inner_lower")
CORNER_TOL_MM = 0.5
INSIDE_TOL_MM = 0.5
MIN_WIDTH_MM, MAX_WIDTH_MM = 10.0, 150.0
#: Largest |coordinate| (mm, after ``units``) of a contour point or the axis origin: 100 m.
MAX_COORD_MM = 1.0e5
#: Narrowest texture range (° for θ, mm for z): a narrower one maps the image onto nothing.
MIN_TEXTURE_SPAN = 1e-3
#: Largest contour file (bytes) and polyline (points).
MAX_FILE_BYTES = 16 << 20
MAX_POINTS = 100_000
#: Smallest mean distance (mm) of the outer contour from the axis.
MIN_RADIUS_MM = 5.0
#: Smallest lip height (mm): the largest distance between the outer contours in z (collinear lips).
MIN_LIP_HEIGHT_MM = 1.0
#: How far (mm, in r_ref·θ) an outer contour may run back toward the corner it came from.
MAX_BACKTRACK_MM = 3.0
#: How far (mm, median over the mouth) inner_upper may lie below inner_lower (pressed lips).
MAX_INNER_OVERLAP_MM = 3.0
#: Smallest θ extent of an inner contour, as a fraction of the mouth's (an inner contour of one point).
MIN_INNER_SPAN = 0.3


@dataclass
class TextureMap:
    """Cylindrical texture: u = (θ − θ_lo)/(θ_hi − θ_lo), v = (z − z_lo)/(z_hi − z_lo)."""

    theta_range: tuple[float, float] = (-math.pi / 2, math.pi / 2)  # radians
    z_range: tuple[float, float] = (-100.0, 100.0)  # mm, along the axis from its origin

    def to_json(self) -> dict:
        return {"theta_range_deg": [math.degrees(v) for v in self.theta_range], "z_range_mm": list(self.z_range)}


@dataclass
class Contours:
    """The four lip contours of one face (or a batch of frames), in mm, canonical orientation.

    outer_upper: (..., Nou, 3), outer_lower: (..., Nol, 3), inner_upper: (..., Niu, 3),
    inner_lower: (..., Nil, 3) float; ``frame`` the scanner's cylinder frame (tensors (3,) or
    (..., 3)); ``texture`` the texture mapping.
    """

    outer_upper: torch.Tensor
    outer_lower: torch.Tensor
    inner_upper: torch.Tensor
    inner_lower: torch.Tensor
    frame: CylinderFrame
    texture: TextureMap = field(default_factory=TextureMap)

    def tensors(self) -> tuple[torch.Tensor, ...]:
        return (self.outer_upper, self.outer_lower, self.inner_upper, self.inner_lower)

    def to(self, dtype: torch.dtype | None = None, device: torch.device | str | None = None) -> "Contours":
        conv = lambda t: t.to(dtype=dtype, device=device)  # noqa: E731
        return replace(self, outer_upper=conv(self.outer_upper), outer_lower=conv(self.outer_lower),
                       inner_upper=conv(self.inner_upper), inner_lower=conv(self.inner_lower),
                       frame=CylinderFrame(conv(self.frame.origin), conv(self.frame.up), conv(self.frame.front)))

    def with_polylines(self, ou, ol, iu, il) -> "Contours":
        return replace(self, outer_upper=ou, outer_lower=ol, inner_upper=iu, inner_lower=il)

    def to_json(self) -> dict:
        if self.outer_upper.dim() != 2:
            raise ContourError(f"contours: expected one face to save, got leading dims {tuple(self.outer_upper.shape[:-2])}")
        return {
            "format": FORMAT, "units": "mm",
            "axis": {"origin": self.frame.origin.tolist(), "direction": self.frame.up.tolist(),
                     "front": self.frame.front.tolist()},
            **{k: getattr(self, k).tolist() for k in KEYS},
            "texture": self.texture.to_json(),
        }


# --------------------------------------------------------------------------- resampling
def interp_monotone(xq: torch.Tensor, xs: torch.Tensor, ys: torch.Tensor) -> torch.Tensor:
    """Piecewise-linear interpolation of ys at xq; xs increasing along the last dim.

    xq: (..., Q), xs: (..., N), ys: (..., N, D) → (..., Q, D).  Clamped at the ends.
    """
    idx = torch.searchsorted(xs.detach().contiguous(), xq.detach().contiguous(), right=True) - 1
    idx = idx.clamp(0, xs.shape[-1] - 2)
    x0, x1 = torch.gather(xs, -1, idx), torch.gather(xs, -1, idx + 1)
    w = ((xq - x0) / (x1 - x0).clamp_min(1e-12)).clamp(0, 1).unsqueeze(-1)
    gi = idx.unsqueeze(-1).expand(*idx.shape, ys.shape[-1])
    return torch.gather(ys, -2, gi) * (1 - w) + torch.gather(ys, -2, gi + 1) * w


# --------------------------------------------------------------------------- loading
def _array(doc: dict, key: str, where: str) -> np.ndarray:
    if key not in doc:
        raise ContourError(f"{where}: missing key '{key}'")
    v = doc[key]
    if isinstance(v, list) and len(v) > MAX_POINTS:
        raise ContourError(f"{where}.{key}: expected at most {MAX_POINTS} points, got {len(v)}")
    if not isinstance(v, (list, int, float)) or isinstance(v, bool):
        raise ContourError(f"{where}.{key}: expected numbers, got {type(v).__name__}")
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ContourError(f"{where}.{key}: expected numbers, got {type(v).__name__} "
                           f"({' '.join(str(exc).split())[:80]})") from None
    return a


def _show(a) -> list:
    """At most 6 numbers of an array of any shape, for a message."""
    return np.asarray(a).ravel()[:6].tolist()


def _check_coords(name: str, a: np.ndarray) -> None:
    big = float(np.abs(a).max()) if a.size else 0.0
    if big > MAX_COORD_MM:
        raise ContourError(f"{name}: expected coordinates within ±{MAX_COORD_MM:g} mm, got {big:.3g} mm "
                           f"(wrong 'units'?)")


def _polyline(doc: dict, key: str) -> np.ndarray:
    a = _array(doc, key, "contours")
    if a.ndim != 2 or a.shape[1] != 3:
        raise ContourError(f"{key}: expected a list of [x, y, z] points, got an array of shape {a.shape}")
    if a.shape[0] < 3:
        raise ContourError(f"{key}: expected at least 3 points, got {a.shape[0]}")
    if not np.isfinite(a).all():
        bad = int(np.flatnonzero(~np.isfinite(a).all(1))[0])
        raise ContourError(f"{key}: expected finite coordinates, got NaN/inf at point {bad}")
    return a


def contours_from_dict(doc: dict, source: str = "contours") -> Contours:
    """Validate a parsed contour document and return canonical :class:`Contours` (float64, mm)."""
    if not isinstance(doc, dict):
        raise ContourError(f"{source}: expected a JSON object, got {type(doc).__name__}")
    fmt = doc.get("format")
    if fmt != FORMAT:
        raise ContourError(f"format: expected '{FORMAT}', got {fmt!r}")
    units = doc.get("units", "mm")
    if not isinstance(units, str) or units not in UNITS:
        raise ContourError(f"units: expected one of {sorted(UNITS)}, got {units!r}")
    scale = UNITS[units]
    axis = doc.get("axis")
    if not isinstance(axis, dict):
        raise ContourError(f"axis: expected an object with 'origin' and 'direction', got {axis!r}")
    origin = _array(axis, "origin", "axis") * scale
    direction = _array(axis, "direction", "axis")
    for name, v in (("axis.origin", origin), ("axis.direction", direction)):
        if v.shape != (3,) or not np.isfinite(v).all():
            raise ContourError(f"{name}: expected 3 finite numbers, got {_show(v)}")
    _check_coords("axis.origin", origin)
    if not np.abs(direction).max() > 1e-9:
        raise ContourError(f"axis.direction: expected a non-zero vector, got {_show(direction)}")
    _check_coords("axis.direction", direction)
    direction = direction / np.abs(direction).max()
    polys = {}
    for k in KEYS:
        polys[k] = _polyline(doc, k) * scale
        _check_coords(k, polys[k])
    front = None
    if "front" in axis:
        front = _array(axis, "front", "axis")
        if front.shape != (3,) or not np.isfinite(front).all():
            raise ContourError(f"axis.front: expected 3 finite numbers, got {_show(front)}")
        if not np.abs(front).max() > 1e-9:
            raise ContourError(f"axis.front: expected a non-zero vector, got {_show(front)}")
        _check_coords("axis.front", front)
        front = front / np.abs(front).max()
    if front is None:
        front = np.concatenate([polys["outer_upper"], polys["outer_lower"]]).mean(0) - origin
    t = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    frame = CylinderFrame.make(t(origin), t(direction), t(front))
    texture = TextureMap()
    if "texture" in doc:
        tex = doc["texture"]
        try:
            lo_deg, hi_deg = (float(v) for v in tex["theta_range_deg"])
            zlo, zhi = (float(v) * scale for v in tex["z_range_mm"])
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise ContourError(f"texture: expected theta_range_deg and z_range_mm pairs, got {str(tex)[:80]} "
                               f"({exc})") from None
        if not (all(math.isfinite(v) for v in (lo_deg, hi_deg, zlo, zhi)) and -360 <= lo_deg and hi_deg <= 360
                and max(abs(zlo), abs(zhi)) <= MAX_COORD_MM):
            raise ContourError(f"texture: expected θ within ±360° and z within ±{MAX_COORD_MM:g} mm, got "
                               f"θ {tex['theta_range_deg']}, z {tex['z_range_mm']}")
        lo, hi = math.radians(lo_deg), math.radians(hi_deg)
        if not (hi > lo and zhi > zlo):
            raise ContourError(f"texture: expected increasing ranges, got θ {tex['theta_range_deg']}, z {tex['z_range_mm']}")
        if hi_deg - lo_deg < MIN_TEXTURE_SPAN or zhi - zlo < MIN_TEXTURE_SPAN:  # 1e-300 wide: no image
            raise ContourError(f"texture: expected ranges at least {MIN_TEXTURE_SPAN:g}° and "
                               f"{MIN_TEXTURE_SPAN:g} mm wide, got θ {tex['theta_range_deg']}, "
                               f"z {tex['z_range_mm']}")
        texture = TextureMap((lo, hi), (zlo, zhi))
    else:
        zc = float(np.mean([frame.to_cyl(t(polys[k]))[:, 2].mean() for k in KEYS[:2]]))
        texture = TextureMap(z_range=(zc - 100.0, zc + 100.0))
    polys = canonical_orientation(polys, frame)
    validate(polys, frame)
    return Contours(*(t(polys[k]) for k in KEYS), frame=frame, texture=texture)


def load_contours(path: str | os.PathLike) -> Contours:
    """Read and validate a ``liptorch-contours/1`` JSON file (at most :data:`MAX_FILE_BYTES`, read
    by :func:`liptorch.io.text.read_text`)."""
    path = Path(path)
    text = read_text(path, f"contours {path}", ContourError, MAX_FILE_BYTES)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ContourError(f"contours: expected JSON in {path}, got a parse error ({exc})") from None
    except RecursionError:
        raise ContourError(f"contours: expected JSON in {path}, got nesting too deep to parse") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise ContourError(f"contours: expected JSON in {path}, got a value it refuses "
                           f"({' '.join(str(exc).split())[:100]})") from None
    return contours_from_dict(doc, source=str(path))


def save_contours(contours: Contours, path: str | os.PathLike) -> None:
    write_text_atomic(path, json.dumps(contours.to_json()))


# --------------------------------------------------------------------------- checks
def _cyl(frame: CylinderFrame, a: np.ndarray) -> np.ndarray:
    return frame.to_cyl(torch.as_tensor(a, dtype=torch.float64)).numpy()


def canonical_orientation(polys: dict, frame: CylinderFrame) -> dict:
    """Reverse polylines so that all four run toward increasing θ (logged, never an error)."""
    out = dict(polys)
    ou = out["outer_upper"]
    th = _cyl(frame, ou)[:, 1]
    if th[-1] < th[0]:
        log.info("outer_upper runs toward decreasing θ: reversed")
        out["outer_upper"] = ou = ou[::-1].copy()
    ol = out["outer_lower"]
    if np.linalg.norm(ol[0] - ou[0]) > np.linalg.norm(ol[-1] - ou[0]):
        log.info("outer_lower starts at the other corner: reversed")
        out["outer_lower"] = ol[::-1].copy()
    for k in ("inner_upper", "inner_lower"):
        th = _cyl(frame, out[k])[:, 1]
        if th[-1] < th[0]:
            log.info("%s runs toward decreasing θ: reversed", k)
            out[k] = out[k][::-1].copy()
    return out


def validate(polys: dict, frame: CylinderFrame) -> None:
    """Geometric checks of canonically oriented contours (mm); raises ContourError."""
    ou, ol = polys["outer_upper"], polys["outer_lower"]
    for end, (a, b) in (("first", (ou[0], ol[0])), ("last", (ou[-1], ol[-1]))):
        gap = float(np.linalg.norm(a - b))
        if gap > CORNER_TOL_MM:
            raise ContourError(f"outer_lower: expected its {end} point to meet outer_upper's (corner, "
                               f"within {CORNER_TOL_MM} mm), got {gap:.2f} mm apart")
    width = float(np.linalg.norm(ou[-1] - ou[0]))
    if not MIN_WIDTH_MM <= width <= MAX_WIDTH_MM:
        raise ContourError(f"outer_upper: expected a mouth width between {MIN_WIDTH_MM:g} and {MAX_WIDTH_MM:g} mm, "
                           f"got {width:.3g} mm (wrong 'units'?)")
    cu, cl = _cyl(frame, ou), _cyl(frame, ol)
    r_ref = float(np.concatenate([cu[:, 0], cl[:, 0]]).mean())
    if not r_ref >= MIN_RADIUS_MM:
        raise ContourError(f"outer_upper: expected the lips at least {MIN_RADIUS_MM:g} mm from the axis, got a mean "
                           f"radius of {r_ref:.3g} mm (wrong axis?)")
    th0, th1 = 0.5 * (cu[0, 1] + cl[0, 1]), 0.5 * (cu[-1, 1] + cl[-1, 1])
    if not (th1 - th0) * r_ref >= 0.5 * MIN_WIDTH_MM or not th1 - th0 < math.pi:
        raise ContourError(f"outer_upper: expected the mouth corners {0.5 * MIN_WIDTH_MM:g} mm or more apart about "
                           f"the axis and less than 180°, got {(th1 - th0) * r_ref:.3g} mm "
                           f"({math.degrees(th1 - th0):.3g}°; wrong axis?)")
    for k, c in (("outer_upper", cu), ("outer_lower", cl)):
        _check_outer_shape(k, c, r_ref)
    grid = np.linspace(th0, th1, 203)[1:-1]

    def z_at(c: np.ndarray) -> np.ndarray:
        th = np.maximum.accumulate(c[:, 1])
        return np.interp(grid, th, c[:, 2])

    zu, zl = z_at(cu), z_at(cl)
    core = slice(10, -10)  # the corners themselves may touch
    if (zu[core] - zl[core]).min() < 0:
        i = int(np.argmin(zu[core] - zl[core])) + 10
        raise ContourError(f"outer_upper: expected to lie above outer_lower, got the contours crossing at "
                           f"θ = {math.degrees(grid[i]):.1f}° ({zu[i] - zl[i]:.2f} mm)")
    height = float((zu - zl).max())
    if not height >= MIN_LIP_HEIGHT_MM:
        raise ContourError(f"outer_upper: expected the lips at least {MIN_LIP_HEIGHT_MM:g} mm high between the outer "
                           f"contours, got {height:.3g} mm (collinear or flat contours)")
    for k in ("inner_upper", "inner_lower"):
        c = _cyl(frame, polys[k])
        span = float(c[:, 1].max() - c[:, 1].min())
        if not span >= MIN_INNER_SPAN * (th1 - th0):
            raise ContourError(f"{k}: expected to run from near one mouth corner to the other (at least "
                               f"{MIN_INNER_SPAN:.0%} of the mouth's width), got {span * r_ref:.3g} mm of "
                               f"{(th1 - th0) * r_ref:.3g} mm")
        tol_th = INSIDE_TOL_MM / r_ref
        if c[:, 1].min() < th0 - tol_th or c[:, 1].max() > th1 + tol_th:
            raise ContourError(f"{k}: expected to lie between the mouth corners in θ, got it reaching outside "
                               f"the outer contour by {max(th0 - c[:, 1].min(), c[:, 1].max() - th1) * r_ref:.2f} mm")
        zu_i = np.interp(c[:, 1], np.maximum.accumulate(cu[:, 1]), cu[:, 2])
        zl_i = np.interp(c[:, 1], np.maximum.accumulate(cl[:, 1]), cl[:, 2])
        out = np.maximum(c[:, 2] - zu_i, zl_i - c[:, 2])
        if out.max() > INSIDE_TOL_MM:
            i = int(np.argmax(out))
            raise ContourError(f"{k}: expected to lie inside the outer contour in (θ, z), got point {i} "
                               f"{out[i]:.2f} mm outside")
        lip = float((zu_i - c[:, 2]).max() if k == "inner_upper" else (c[:, 2] - zl_i).max())
        if not lip >= MIN_LIP_HEIGHT_MM:
            raise ContourError(f"{k}: expected the visible lip at least {MIN_LIP_HEIGHT_MM:g} mm high between it and "
                               f"the outer contour, got at most {lip:.3g} mm (the inner contour on the outer one?)")
    ciu, cil = _cyl(frame, polys["inner_upper"]), _cyl(frame, polys["inner_lower"])
    gap = float(np.median(z_at(ciu)[core] - z_at(cil)[core]))
    if gap < -MAX_INNER_OVERLAP_MM:
        raise ContourError(f"inner_upper: expected to lie above inner_lower (they may overlap by at most "
                           f"{MAX_INNER_OVERLAP_MM:g} mm), got it {-gap:.3g} mm below (inner contours swapped?)")


def _segments_cross(q: np.ndarray) -> tuple[int, int] | None:
    """First pair (i, j), j > i + 1, of segments of the polyline q (N, 2) that properly cross."""
    a, b = q[:-1], q[1:]
    n = len(a)
    i, j = np.triu_indices(n, 2)
    if len(i) == 0:
        return None

    def orient(p, r, s):
        return np.sign((r[..., 0] - p[..., 0]) * (s[..., 1] - p[..., 1]) - (r[..., 1] - p[..., 1]) * (s[..., 0] - p[..., 0]))

    o1, o2 = orient(a[i], b[i], a[j]), orient(a[i], b[i], b[j])
    o3, o4 = orient(a[j], b[j], a[i]), orient(a[j], b[j], b[i])
    hit = (o1 * o2 < 0) & (o3 * o4 < 0)
    if not hit.any():
        return None
    k = int(np.flatnonzero(hit)[0])
    return int(i[k]), int(j[k])


def _check_outer_shape(key: str, c: np.ndarray, r_ref: float) -> None:
    """An outer contour (cylindrical (N, 3), canonical orientation) must run from corner to corner
    without turning back or crossing itself in the (r_ref·θ, z) plane (a shuffled or folded one)."""
    q = np.stack([c[:, 1] * r_ref, c[:, 2]], 1)
    if len(q) > 512:  # the crossing test is quadratic: dense contours are judged at 512 points
        q = resample_polyline(torch.as_tensor(np.concatenate([q, np.zeros((len(q), 1))], 1)), 512).numpy()[:, :2]
    back = float((np.maximum.accumulate(q[:, 0]) - q[:, 0]).max())
    if back > MAX_BACKTRACK_MM:
        raise ContourError(f"{key}: expected to run from one mouth corner to the other, got it turning back "
                           f"{back:.3g} mm toward the first corner (points out of order?)")
    pair = _segments_cross(q)
    if pair is not None:
        raise ContourError(f"{key}: expected a contour that does not cross itself, got segments near "
                           f"{100 * pair[0] / 63:.0f}% and {100 * pair[1] / 63:.0f}% of its length crossing")
