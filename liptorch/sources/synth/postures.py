"""Synthetic speaker: articulated faces and random posture sets."""
from __future__ import annotations

import logging
import numbers
import time
from typing import Sequence

import numpy as np

from ...errors import ConfigError
from .mouth import MouthGeometry
from .params import Articulation, SpeakerParams, axis_array, check_articulation, check_params
from .topology import grid_vertices, contour_paths, grid_topology

log = logging.getLogger(__name__)

__all__ = ["synth_face", "articulation_faces", "synth_postures"]


# --------------------------------------------------------------------------- articulated faces
def synth_face(params: SpeakerParams,
               art: Articulation) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """The face of speaker ``params`` in articulation ``art``: ``(verts, faces, paths, axis)``.

    * ``verts: (V, 3) float64`` mm (the whole mesh: face, both lips with their inside, the cavity);
    * ``faces: (F, 3) int64`` triangles (normals toward the air);
    * ``paths: {outer_upper, outer_lower, inner_upper, inner_lower: (n,) int64}`` vertex paths:
      outer = vermilion border, inner = lip margin, each from the speaker's right corner (−x) to
      the left one, the outer pair sharing the mouth corners, the inner pair the inner corners;
    * ``axis: (3, 3) float64`` rows origin, direction, front of the scanner axis.

    ``faces`` and ``paths`` are the same for every articulation of a speaker (the same V, F and
    indices), and ``faces`` for every speaker; ``verts`` equals ``make_speaker(params, art).gt``'s.
    """
    params = check_params(params)
    art = check_articulation(art, "art")
    topo = grid_topology()
    m = MouthGeometry(params, art)
    verts = grid_vertices(m).reshape(-1, 3)[topo.used]
    return verts, topo.faces.copy(), contour_paths(m.k_inset), axis_array()


def articulation_faces(params: SpeakerParams, articulations: Sequence[Articulation]) -> np.ndarray:
    """``(T, V, 3) float32`` mm: :func:`synth_face` vertices of each of the T articulations."""
    params = check_params(params)
    arts = list(articulations) if not isinstance(articulations, Articulation) else None
    if arts is None:
        raise ConfigError("articulations: expected a sequence of Articulation, got a single Articulation")
    for i, a in enumerate(arts):
        check_articulation(a, f"articulations[{i}]")
    topo = grid_topology()
    out = np.empty((len(arts), len(topo.used), 3), dtype=np.float32)
    for i, a in enumerate(arts):
        out[i] = grid_vertices(MouthGeometry(params, a)).reshape(-1, 3)[topo.used]
    return out


#: Sampling of :func:`synth_postures` (besides posture 0, the speaker's own articulation).
POSTURE_PRESSED_SHARE = 0.25  #: share of the postures with pressed / touching lips, opening −2 … 0 mm


POSTURE_OPENING_MM = (-2.0, 15.0)


POSTURE_SPREAD = (-0.15, 0.15)


POSTURE_PROTRUSION_MM = (0.0, 4.0)


POSTURE_JAW_SHARE = (0.25, 0.75)  #: jaw = share · max(opening, 0) + uniform(0, 1) mm


def _random_articulation(rng: np.random.Generator) -> Articulation:
    lo, hi = POSTURE_OPENING_MM
    opening = float(rng.uniform(lo, 0.0)) if rng.random() < POSTURE_PRESSED_SHARE else float(rng.uniform(0.0, hi))
    spread = float(rng.uniform(*POSTURE_SPREAD))
    protrusion = float(rng.uniform(*POSTURE_PROTRUSION_MM))
    jaw = max(opening, 0.0) * float(rng.uniform(*POSTURE_JAW_SHARE)) + float(rng.uniform(0.0, 1.0))
    return Articulation(opening_mm=opening, spread=spread, protrusion_mm=protrusion, jaw_mm=jaw)


def synth_postures(seed: int, count: int, rng_seed: int | None = None):
    """``count`` postures of the synthetic speaker ``seed``, a :class:`~liptorch.motion.postures.PostureSet`.

    Posture 0 is the speaker's own articulation (:meth:`Articulation.from_params`, the face of
    :func:`make_speaker`); the others are random, deterministic from ``rng_seed`` (default:
    ``seed``): with probability 0.25 pressed / touching lips (opening uniform in −2 … 0 mm), else
    open (0 … 15 mm); spread uniform ±0.15, protrusion 0 … 4 mm, jaw = U(0.25, 0.75)·max(opening,
    0) + U(0, 1) mm.  ``expr_weights`` (P, 4) float32 holds each posture's articulation in
    :data:`ARTICULATION_NAMES` order (opening_mm, spread, protrusion_mm, jaw_mm); synthetic
    speakers have no ``neutral`` / ``expression_modes``.  ``verts`` (P, V, 3) float32 is the whole
    synthetic mesh (lips, their inside and the mouth cavity are interleaved with the face in the
    grid order), so ``face_region`` and ``regions["face"]`` are all vertices.
    """
    from ...io.postureset import PATH_KEYS, PostureSet, validate_postures

    params = SpeakerParams.from_seed(seed)
    if isinstance(count, bool) or not isinstance(count, numbers.Integral) or count < 1:
        raise ConfigError(f"count: expected an integer >= 1, got {count!r}")
    base = params.seed if rng_seed is None else rng_seed
    if isinstance(base, bool) or not isinstance(base, numbers.Integral) or base < 0:
        raise ConfigError(f"rng_seed: expected None or an integer >= 0, got {rng_seed!r}")
    rng = np.random.default_rng([int(base), 0x5A27])
    t0 = time.perf_counter()
    arts = [Articulation.from_params(params)] + [_random_articulation(rng) for _ in range(int(count) - 1)]
    verts = articulation_faces(params, arts)
    _, faces, paths, axis = synth_face(params, arts[0])
    n_v = verts.shape[1]
    ps = PostureSet(verts=verts, faces=faces.astype(np.int32), axis=axis,
                    **{k: paths[k].astype(np.int32) for k in PATH_KEYS},
                    expr_weights=np.stack([a.as_array() for a in arts]).astype(np.float32),
                    face_region=(0, n_v), regions={"face": (0, n_v)})
    log.info("synthetic postures: speaker seed %d, %d postures of %d vertices, %.2f s", params.seed, len(arts),
             n_v, time.perf_counter() - t0)
    return validate_postures(ps, "synthetic postures")
