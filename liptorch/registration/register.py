"""Registration of the ICT face model to a scan: pose, identity and expression, non-rigid lips.

:func:`register_scan` runs, on a scan mesh in mm:

1. **pose**: :func:`~.rigid.coarse_poses` (yaw ±30°, pitch ±15°, the model's nose tip on the
   scan's most forward point; or the landmarks' similarity when given), then trimmed ICP
   (:func:`~.rigid.icp`) of the best candidates; the lowest trimmed cost wins;
2. **identity and expression**: alternating bounded least squares of the coefficients on
   point-to-plane closest-point targets (Gaussian prior, lips weighted :attr:`lip_weight`) and
   ICP of the pose, the rejection distance shrinking;
3. **non-rigid**: per-vertex offsets of the face region under a Laplacian prior, stiffness
   decreasing (Amberg-style schedule), lips weighted most;
4. **checks**: the face's core (nose, eyes, mouth, chin) must be covered by the scan and close
   to it, and the pose within range, else a one-line :class:`ScanError`.

Correspondences run from the model to the scan, so hair, neck, shoulders or a scan's extra
parts never pull the face; far pairs, pairs on the scan's boundary (holes, cuts) and pairs whose
normals disagree are dropped.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ScanError
from ..settings import check_int
from .joint import joint_step
from .rigid import Pose, angles_deg, coarse_poses, correspondences, icp, umeyama
from .scan import ScanCloud
from .template import FaceTemplate

log = logging.getLogger(__name__)

__all__ = ["RegisterSettings", "Registration", "register_scan", "REGION_NAMES"]

REGION_NAMES = ("lips", "nose", "eyes", "rest")
#: expression prior relative to the identity prior
EXPRESSION_PRIOR = 30.0
#: data weight of a given landmark (point-to-point, per axis)
LANDMARK_WEIGHT = 2.0


@dataclass
class RegisterSettings:
    """lip_weight: data weight of the lip vertices (others 1); outer_iterations: alternations of
    coefficients and pose; stiffness: the non-rigid Laplacian weights, one solve each;
    max_dist_mm: final rejection distance; max_yaw_deg / max_pitch_deg / max_roll_deg: the pose
    range accepted; min_coverage: share of the face's core the scan must cover; max_core_rms_mm:
    largest RMS distance of the core to the scan; max_identity_sq: largest mean square of the
    identity weights (N(0, 1) for a face of the model: about 1); max_offset_rms_mm: largest RMS
    non-rigid offset (a face the model can reach needs little)."""

    lip_weight: float = 4.0
    outer_iterations: int = 8
    rigid_iterations: int = 6
    prior: tuple = (300.0, 1.0)
    stiffness: tuple = (20.0, 6.0, 2.0)
    max_dist_mm: float = 2.5
    max_yaw_deg: float = 40.0
    max_pitch_deg: float = 25.0
    max_roll_deg: float = 25.0
    min_coverage: float = 0.3
    max_core_rms_mm: float = 1.5
    max_identity_sq: float = 4.0
    max_offset_rms_mm: float = 1.5

    def __post_init__(self):
        self.outer_iterations = check_int("outer_iterations", self.outer_iterations, 1, 50)
        self.rigid_iterations = check_int("rigid_iterations", self.rigid_iterations, 1, 50)


@dataclass
class Registration:
    """The fit: ``pose`` (model mm → scan mm), ``coeffs (P,)`` identity then expression,
    ``offsets (F, 3)`` mm (model frame, face region), the ``template``, and the report."""

    template: FaceTemplate
    pose: Pose
    coeffs: np.ndarray
    offsets: np.ndarray
    report: dict = field(default_factory=dict)

    @property
    def identity(self) -> np.ndarray:
        return self.coeffs[:self.template.n_identity]

    @property
    def expression(self) -> np.ndarray:
        return self.coeffs[self.template.n_identity:]

    def face_model_frame(self) -> np.ndarray:
        """All model vertices ``(V, 3)`` mm in the model's frame."""
        return self.template.full_face(self.coeffs, self.offsets)

    def face_scan_frame(self) -> np.ndarray:
        """All model vertices ``(V, 3)`` mm in the scan's frame."""
        return self.pose.apply(self.face_model_frame())


def _region_labels(t: FaceTemplate) -> np.ndarray:
    """Per face-region vertex: 0 lips, 1 nose, 2 eyes, 3 rest; -1 outside the core."""
    x = t.neutral
    lm = t.model.landmarks68
    full = t.model.neutral.astype(np.float64) * 10.0
    lab = np.full(len(x), 3)
    d_nose = np.linalg.norm(x - full[lm[30]], axis=1)
    d_eyes = np.min([np.linalg.norm(x - full[lm[i]], axis=1) for i in range(36, 48)], axis=0)
    lab[d_eyes < 15.0] = 2
    lab[d_nose < 18.0] = 1
    lab[t.lips] = 0
    core = np.linalg.norm(x - full[lm[[30, 33, 51, 57, 8]]].mean(0), axis=1) < 65.0
    lab[~core] = -1
    return lab


def _mouth_area(t: FaceTemplate, radius_mm: float = 32.0) -> np.ndarray:
    """(F,) bool: face-region vertices within ``radius_mm`` of the mouth's centre or below it
    (lips, chin, jaw: what expressions move most)."""
    full = t.model.neutral.astype(np.float64) * 10.0
    centre = full[t.model.landmarks68[48:68]].mean(0)
    return (np.linalg.norm(t.neutral - centre, axis=1) < radius_mm) | (t.neutral[:, 1] < centre[1])


def _rigid_sample(t: FaceTemplate, labels: np.ndarray, step: int = 5) -> np.ndarray:
    """Local vertex ids for the pose: every ``step``-th core vertex and every lip vertex."""
    core = np.flatnonzero(labels >= 0)
    return np.unique(np.r_[core[::step], np.flatnonzero(t.lips)])


def _landmark_pose(t: FaceTemplate, coeffs: np.ndarray, landmarks: dict) -> Pose:
    """Similarity of the model's landmark vertices onto given landmark points (scan mm)."""
    full = t.full_face(coeffs)
    ids = sorted(landmarks)
    x = full[t.model.landmarks68[ids]]
    y = np.array([landmarks[i] for i in ids])
    return umeyama(x, y, np.ones(len(ids)))


def _pose_candidates(scan, t, sample, weights, landmarks, coeffs):
    x = t.shape(coeffs)
    nx = t.normals(x)
    coarse = sample[::3]
    cands = [p for _, p in coarse_poses(scan, x[coarse], nx[coarse], x[t.nose])]
    if landmarks:
        cands.insert(0, _landmark_pose(t, coeffs, landmarks))
    best = None
    for pose in cands:
        pose, _ = icp(scan, x[sample], nx[sample], weights[sample], pose, iterations=20,
                      scale_range=(0.85, 1.18))
        ok, target, d, _ = correspondences(scan, pose.apply(x[sample]), pose.rotate(nx[sample]), 4.0)
        w = weights[sample]
        cost = float(np.sum(w * np.where(ok, np.minimum(d, 4.0), 4.0) ** 2) / np.sum(w))
        if best is None or cost < best[0]:
            best = (cost, pose)
    return best[1]


def _landmark_pairs(t: FaceTemplate, landmarks: dict | None):
    """``(local ids, scan points, weights)`` of the given landmarks on the face region."""
    if not landmarks:
        return None
    ids = [i for i in sorted(landmarks) if t.landmarks[i] >= 0]
    return (t.landmarks[ids], np.array([landmarks[i] for i in ids]).reshape(-1, 3),
            np.full(len(ids), LANDMARK_WEIGHT))


def _fit_step(scan, t, pose, coeffs, weights, tau, pairs, prior):
    x = t.shape(coeffs)
    ok, _, _, idx = correspondences(scan, pose.apply(x), pose.rotate(t.normals(x)), tau)
    sel = np.flatnonzero(ok)
    pose, coeffs = joint_step(t, pose, coeffs, sel, scan.points[idx[sel]], scan.normals[idx[sel]],
                              weights[sel], prior, prior * EXPRESSION_PRIOR, extra=pairs)
    return pose, coeffs, int(len(sel))


def register_scan(scan: ScanCloud, template: FaceTemplate, settings: RegisterSettings | None = None,
                  landmarks: dict | None = None, progress=None) -> Registration:
    """Fit ``template`` to ``scan`` (see the module docstring).  ``landmarks``: optional
    ``{iBUG index: (3,) scan mm}``; ``progress(stage: str)`` is called after each stage."""
    s = settings or RegisterSettings()
    t0 = time.perf_counter()
    t = template
    labels = _region_labels(t)
    weights = np.where(t.lips, s.lip_weight, 1.0)
    sample = _rigid_sample(t, labels)
    sel_all = np.arange(len(t.ids))
    coeffs = np.zeros(t.n_coeffs)
    scan.orient_outward(np.array([0.0, 0.0, 1.0]))
    # the pose from the parts of the face that expressions barely move (forehead, eyes, nose,
    # cheeks), then the identity from them too; then everything, the lips weighted most
    upper = np.where(_mouth_area(t), 0.0, 1.0)
    pose = _pose_candidates(scan, t, sample, upper, landmarks, coeffs)
    if progress:
        progress("pose")
    pairs = _landmark_pairs(t, landmarks)
    n_pairs = 0
    for tau, prior in zip(np.geomspace(10.0, 3.0, s.rigid_iterations),
                          np.geomspace(s.prior[0], 10.0, s.rigid_iterations)):
        pose, coeffs, n_pairs = _fit_step(scan, t, pose, coeffs, upper, tau, pairs, prior)
    for tau, prior in zip(np.geomspace(5.0, s.max_dist_mm, s.outer_iterations),
                          np.geomspace(10.0, s.prior[1], s.outer_iterations)):
        pose, coeffs, n_pairs = _fit_step(scan, t, pose, coeffs, weights, tau, pairs, prior)
    if progress:
        progress("coefficients")
    _check_pose(pose, s)
    base = t.shape(coeffs)
    offsets = np.zeros_like(base)
    for k in s.stiffness:
        x = base + offsets
        ok, target, _, _ = correspondences(scan, pose.apply(x), pose.rotate(t.normals(x)), s.max_dist_mm)
        sel = np.flatnonzero(ok)
        offsets = t.solve_offsets(sel, pose.invert(target[sel]), weights[sel], base, k)
    if progress:
        progress("non-rigid")
    report = _report(scan, t, pose, base + offsets, labels, s)
    report.update({"iterations": {"outer": int(s.outer_iterations), "non_rigid": len(s.stiffness)},
                   "pairs_last_coefficient_solve": n_pairs,
                   "offset_max_mm": float(np.linalg.norm(offsets, axis=1).max() * pose.scale),
                   "offset_rms_mm": float(np.sqrt((offsets ** 2).sum(1).mean()) * pose.scale),
                   "identity_mean_square": float(np.mean(coeffs[:t.n_identity] ** 2))})
    _check_face(report, s)
    report["time_s"] = round(time.perf_counter() - t0, 3)
    return Registration(template=t, pose=pose, coeffs=coeffs, offsets=offsets, report=report)


def _report(scan, t, pose, x, labels, s) -> dict:
    """Per-region residual (RMS point-to-plane mm, scan frame) and coverage."""
    ok, target, _, _ = correspondences(scan, pose.apply(x), pose.rotate(t.normals(x)), s.max_dist_mm)
    res = np.linalg.norm(target - pose.apply(x), axis=1)
    regions = {}
    for k, name in enumerate(REGION_NAMES):
        m = labels == k
        hit = m & ok
        regions[name] = {"vertices": int(m.sum()), "coverage": float(hit.sum() / max(m.sum(), 1)),
                         "rms_mm": float(np.sqrt(np.mean(res[hit] ** 2))) if hit.any() else None}
    core = labels >= 0
    hit = core & ok
    return {"regions": regions, "core_coverage": float(hit.sum() / max(core.sum(), 1)),
            "core_rms_mm": float(np.sqrt(np.mean(res[hit] ** 2))) if hit.any() else float("inf"),
            "pose": pose.to_json()}


def _check_pose(pose: Pose, s: RegisterSettings) -> None:
    yaw, pitch, roll = angles_deg(pose.R)
    if abs(yaw) > s.max_yaw_deg or abs(pitch) > s.max_pitch_deg or abs(roll) > s.max_roll_deg:
        raise ScanError(f"scan: expected a roughly frontal face (yaw within ±{s.max_yaw_deg:g}°, "
                        f"pitch ±{s.max_pitch_deg:g}°, roll ±{s.max_roll_deg:g}° of the scan's "
                        f"+z view, y up), got yaw {yaw:.0f}°, pitch {pitch:.0f}°, roll {roll:.0f}°")


def _check_face(report: dict, s: RegisterSettings) -> None:
    cov, rms = report["core_coverage"], report["core_rms_mm"]
    w2, off = report["identity_mean_square"], report["offset_rms_mm"]
    if cov < s.min_coverage or rms > s.max_core_rms_mm or w2 > s.max_identity_sq \
            or off > s.max_offset_rms_mm:
        raise ScanError(f"scan: expected a face, got a surface the face model fits on "
                        f"{100 * cov:.0f}% of its core (at least {100 * s.min_coverage:.0f}%), RMS "
                        f"{rms:.2f} mm (at most {s.max_core_rms_mm:g}), with identity weights of mean "
                        f"square {w2:.1f} (at most {s.max_identity_sq:g}) and non-rigid offsets of "
                        f"RMS {off:.1f} mm (at most {s.max_offset_rms_mm:g}): not a face, the back "
                        f"of a head, or a pose out of range?")
