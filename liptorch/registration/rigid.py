"""Similarity pose of the model in the scan: coarse search, then trimmed point-to-plane ICP.

A pose maps model points ``x`` (mm, the model's frame: y up, looking along +z) into the scan's
frame (mm): ``p = s·R·x + t``.  The search runs over yaw and pitch of a roughly frontal face
(the scan's own y up and +z toward the viewer, as a scanner's frame is); for each rotation the
model's nose tip goes on the scan's most forward point, and the candidates are ranked by a
truncated closest-point cost; the best few are refined by ICP with trimmed correspondences
(:func:`correspondences`: far, on the scan's boundary, or with disagreeing normals are dropped).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from .scan import ScanCloud

log = logging.getLogger(__name__)

#: nose-tip candidates per rotation of the coarse search, and their least spacing (mm)
ANCHORS = 3
ANCHOR_SPACING_MM = 25.0

__all__ = ["Pose", "rotation", "angles_deg", "umeyama", "correspondences", "coarse_poses", "icp"]


@dataclass
class Pose:
    """``p = scale · R · x + t``: ``R (3, 3)`` rotation, ``t (3,)`` mm, ``scale`` > 0."""

    R: np.ndarray
    t: np.ndarray
    scale: float = 1.0

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Model points ``(..., 3)`` → scan frame."""
        return self.scale * (np.asarray(x) @ self.R.T) + self.t

    def invert(self, p: np.ndarray) -> np.ndarray:
        """Scan points ``(..., 3)`` → model frame."""
        return ((np.asarray(p) - self.t) @ self.R) / self.scale

    def rotate(self, n: np.ndarray) -> np.ndarray:
        """Model directions ``(..., 3)`` → scan frame."""
        return np.asarray(n) @ self.R.T

    def to_json(self) -> dict:
        yaw, pitch, roll = angles_deg(self.R)
        return {"rotation": self.R.tolist(), "translation_mm": self.t.tolist(),
                "scale": float(self.scale), "yaw_deg": yaw, "pitch_deg": pitch, "roll_deg": roll}


def rotation(yaw_deg: float, pitch_deg: float, roll_deg: float = 0.0) -> np.ndarray:
    """``R = R_y(yaw) · R_x(pitch) · R_z(roll)`` (yaw about y up, pitch about x: positive looks
    down, roll about z)."""
    a, b, c = (math.radians(v) for v in (yaw_deg, pitch_deg, roll_deg))
    ry = np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])
    rx = np.array([[1, 0, 0], [0, math.cos(b), -math.sin(b)], [0, math.sin(b), math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return ry @ rx @ rz


def angles_deg(R: np.ndarray) -> tuple[float, float, float]:
    """(yaw, pitch, roll) degrees of :func:`rotation`'s convention."""
    pitch = math.degrees(math.asin(float(np.clip(-R[1, 2], -1, 1))))
    yaw = math.degrees(math.atan2(float(R[0, 2]), float(R[2, 2])))
    roll = math.degrees(math.atan2(float(R[1, 0]), float(R[1, 1])))
    return yaw, pitch, roll


def umeyama(x: np.ndarray, y: np.ndarray, w: np.ndarray, scale_range=(0.75, 1.33)) -> Pose:
    """Weighted least-squares similarity ``y ≈ s·R·x + t`` of ``x, y (M, 3)``, weights ``(M,)``;
    the scale is clamped to ``scale_range``."""
    w = np.asarray(w, dtype=np.float64) / max(float(np.sum(w)), 1e-300)
    mx, my = w @ x, w @ y
    xc, yc = x - mx, y - my
    cov = (yc * w[:, None]).T @ xc
    u, d, vt = np.linalg.svd(cov)
    sgn = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sgn[2] = -1
    R = u @ np.diag(sgn) @ vt
    var = float(w @ (xc ** 2).sum(1))
    s = float(np.clip((d * sgn).sum() / max(var, 1e-300), *scale_range))
    return Pose(R=R, t=my - s * (R @ mx), scale=s)


def correspondences(scan: ScanCloud, x: np.ndarray, nx: np.ndarray, max_dist: float,
                    min_cos: float = 0.5):
    """Closest-point targets of model points ``x (M, 3)`` with normals ``nx (M, 3)`` (both in the
    scan's frame): ``(ok (M,) bool, target (M, 3), dist (M,), index (M,))``.  ``target`` is ``x`` projected on
    the tangent plane of its closest scan vertex (point-to-plane); a pair is dropped when the
    vertex is farther than ``max_dist`` mm, on the scan's boundary, or its normal is more than
    ``acos(min_cos)`` from the model's."""
    d, i = scan.closest(x)
    p, n = scan.points[i], scan.normals[i]
    cos = np.einsum("ij,ij->i", n, nx)
    ok = (d <= max_dist) & ~scan.boundary[i] & (cos >= min_cos)
    target = x + n * np.einsum("ij,ij->i", p - x, n)[:, None]
    return ok, target, d, i


def _cost(scan: ScanCloud, x: np.ndarray, nx: np.ndarray, trunc: float) -> float:
    d, i = scan.closest(x)
    cos = np.einsum("ij,ij->i", scan.normals[i], nx)
    d = np.where((cos < 0.3) | scan.boundary[i], trunc, np.minimum(d, trunc))
    return float(np.mean(d ** 2))


def coarse_poses(scan: ScanCloud, x: np.ndarray, nx: np.ndarray, nose: np.ndarray,
                 yaw_deg=(-30, 30), pitch_deg=(-15, 15), step_deg: float = 7.5,
                 keep: int = 4) -> list[tuple[float, Pose]]:
    """The ``keep`` best poses of a grid over yaw and pitch (``step_deg``), each with the model's
    ``nose (3,)`` tip on the scan's most forward vertex in that direction; ``(cost, pose)``."""
    out = []
    yaws = np.arange(yaw_deg[0] - step_deg, yaw_deg[1] + step_deg + 1e-9, step_deg)
    pitches = np.arange(pitch_deg[0] - step_deg, pitch_deg[1] + step_deg + 1e-9, step_deg)
    for yaw in yaws:
        for pitch in pitches:
            R = rotation(yaw, pitch)
            fwd = R[:, 2]
            facing = scan.normals @ fwd > 0.5
            if not facing.any():
                continue
            cand = np.flatnonzero(facing & ~scan.boundary)
            if not len(cand):
                continue
            # the nose tip is the most forward point, unless a pursed mouth or a chin is: the
            # most forward points at least ANCHOR_SPACING_MM apart are all tried
            pts = scan.points[cand]
            depth = pts @ fwd
            for _ in range(ANCHORS):
                if not len(pts):
                    break
                tip = pts[np.argmax(depth)]
                pose = Pose(R=R, t=tip - R @ nose, scale=1.0)
                c = _cost(scan, pose.apply(x), pose.rotate(nx), trunc=8.0)
                out.append((c, pose))
                far = np.linalg.norm(pts - tip, axis=1) > ANCHOR_SPACING_MM
                pts, depth = pts[far], depth[far]
    out.sort(key=lambda cp: cp[0])
    return out[:keep]


def icp(scan: ScanCloud, x: np.ndarray, nx: np.ndarray, weights: np.ndarray, pose: Pose,
        iterations: int = 25, dist_schedule=(12.0, 3.0), tol_mm: float = 1e-3,
        scale_range=(1.0, 1.0)) -> tuple[Pose, int]:
    """Trimmed similarity ICP of model points ``x (M, 3)`` (normals ``nx``, ``weights (M,)``) from
    ``pose``; the rejection distance shrinks geometrically along ``dist_schedule`` (mm).
    Returns the pose and the iterations run."""
    hi, lo = dist_schedule
    it = 0
    for it in range(1, iterations + 1):
        tau = max(lo, hi * (lo / hi) ** ((it - 1) / max(iterations // 2, 1)))
        xs = pose.apply(x)
        ok, target, _, _ = correspondences(scan, xs, pose.rotate(nx), tau)
        if ok.sum() < 30:
            break
        new = umeyama(x[ok], target[ok], weights[ok], scale_range)
        move = float(np.abs(new.apply(x) - xs).max())
        pose = new
        if move < tol_mm and tau <= lo:
            break
    return pose, it
