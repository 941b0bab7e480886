"""ICT posture sampling: random mixes of the ICT mouth and jaw expressions of one speaker.

The posture set itself (:class:`~liptorch.io.postureset.PostureSet`, the ``liptorch-postures/1``
file, its validators) is in :mod:`liptorch.io.postureset`.
"""
from __future__ import annotations

import logging
import numbers

import numpy as np

from ..errors import ConfigError
from ..io.postureset import MAX_POSTURES_BYTES, PATH_KEYS, PostureSet

log = logging.getLogger(__name__)

__all__ = ["MOUTH_EXPRESSIONS", "posture_weights", "ict_postures"]

#: The ICT mouth and jaw expressions mixed by :func:`ict_postures`, with the largest weight of
#: each.  ``mouthClose`` is not in the list: it is a corrective of ``jawOpen`` (it closes the
#: lips of an open jaw) and is only added together with it, never above its weight.
MOUTH_EXPRESSIONS: dict[str, float] = {
    "jawOpen": 0.6, "mouthFunnel": 1.0, "mouthPucker": 1.0,
    "mouthSmile_L": 1.0, "mouthSmile_R": 1.0, "mouthStretch_L": 1.0, "mouthStretch_R": 1.0,
    "mouthPress_L": 1.0, "mouthPress_R": 1.0, "mouthRollUpper": 1.0, "mouthRollLower": 1.0,
    "mouthLowerDown_L": 1.0, "mouthLowerDown_R": 1.0, "mouthUpperUp_L": 1.0, "mouthUpperUp_R": 1.0,
    "mouthShrugUpper": 1.0, "mouthShrugLower": 1.0, "mouthLeft": 1.0, "mouthRight": 1.0,
    "jawForward": 1.0,
}
#: Pairs that pull against each other; a posture activates at most one of each.
_EXCLUSIVE = (("mouthLeft", "mouthRight"),)
_MOUTH_CLOSE_P = 0.4  # chance that a posture with jawOpen also gets mouthClose


# --------------------------------------------------------------------------------------------
# generation from the ICT model
# --------------------------------------------------------------------------------------------

def _posture_rng(seed: int | None, rng_seed: int | None) -> np.random.Generator:
    """The generator of the posture weights: ``rng_seed`` if given, else the identity seed.

    The identity seed is mixed with a constant so that the posture draws are not the numbers
    that :meth:`ICTModel.identity_weights` drew for the identity.
    """
    base = rng_seed if rng_seed is not None else (0 if seed is None else seed)
    if isinstance(base, bool) or not isinstance(base, numbers.Integral) or base < 0:
        name = "rng_seed" if rng_seed is not None else "seed"
        raise ConfigError(f"{name}: expected None or an integer >= 0, got {base!r}")
    return np.random.default_rng([int(base), 0x706F7374])  # "post"


def posture_weights(expression_names, count: int, rng: np.random.Generator) -> np.ndarray:
    """Expression weights ``(count, E) float64`` of :func:`ict_postures`.

    Row 0 is zero (the neutral face).  Every other row activates 2-4 names of
    :data:`MOUTH_EXPRESSIONS` (at most one of mouthLeft / mouthRight), each with a weight drawn
    uniformly from [0, its maximum] (jawOpen up to 0.6, the others up to 1); a row with jawOpen
    gets mouthClose too with probability 0.4, weight uniform in [0, jawOpen] (it replaces one of
    the others when 4 are already active, so a row never activates more than 4).
    """
    names = list(expression_names)
    index = {n: i for i, n in enumerate(names)}
    missing = [n for n in (*MOUTH_EXPRESSIONS, "mouthClose") if n not in index]
    if missing:
        raise ConfigError(f"model.expression_names: expected the ICT mouth expressions, "
                          f"missing {missing}")
    pool = list(MOUTH_EXPRESSIONS)
    out = np.zeros((count, len(names)))
    for p in range(1, count):
        k = int(rng.integers(2, 5))
        while True:
            chosen = [pool[i] for i in rng.choice(len(pool), size=k, replace=False)]
            if not any(a in chosen and b in chosen for a, b in _EXCLUSIVE):
                break
        w = {n: float(rng.uniform(0.0, MOUTH_EXPRESSIONS[n])) for n in chosen}
        if "jawOpen" in w and rng.random() < _MOUTH_CLOSE_P:
            if len(w) == 4:
                drop = next(n for n in reversed(chosen) if n != "jawOpen")
                del w[drop]
            w["mouthClose"] = float(rng.uniform(0.0, w["jawOpen"]))
        for n, v in w.items():
            out[p, index[n]] = v
    return out


def ict_postures(model, seed: int | None, count: int, rng_seed: int | None = None,
                 chunk: int = 32, progress=None, smoothing=None, identity_weights=None,
                 offsets_mm=None) -> PostureSet:
    """``count`` postures of one ICT speaker.

    ``model``: a :class:`liptorch.sources.ict.ICTModel`; ``seed``: the identity, as for
    ``liptorch ict --seed N`` (:meth:`ICTModel.identity_weights`); ``count >= 1`` postures:
    posture 0 is the neutral face, the others random mixes of the mouth and jaw expressions
    (:func:`posture_weights`), deterministic from ``rng_seed`` (default: from ``seed``).
    ``axis`` is :func:`liptorch.sources.ict.scanner_axis` of the neutral face.  The faces are posed
    ``chunk`` at a time; ``progress(n)`` (optional) is called after each chunk with its size.

    ``smoothing``: a :class:`~liptorch.geometry.contour_smoothing.ContourSmoothing` (default:
    on).  When on, the smooth outer contour points of :mod:`liptorch.sources.ict.smoothpaths`
    are appended after the model's vertices of every posture (and of ``neutral`` and
    ``expression_modes``) and the outer paths index them, so the motion model, the animator and
    the composition all use the smooth contour; off, the paths are the edge paths.

    ``identity_weights: (I,)`` (optional) replaces the seed's identity and ``offsets_mm: (V, 3)``
    (optional) is added to the neutral face: a registered talker
    (:func:`liptorch.registration.files.read_identity`).
    """
    from ..geometry.contour_smoothing import ContourSmoothing

    if smoothing is None:
        smoothing = ContourSmoothing()
    if not isinstance(smoothing, ContourSmoothing):
        raise ConfigError(f"smoothing: expected a ContourSmoothing, got {type(smoothing).__name__}")
    from ..sources.ict import scanner_axis

    if isinstance(count, bool) or not isinstance(count, numbers.Integral) or count < 1:
        raise ConfigError(f"count: expected an integer >= 1, got {count!r}")
    if count * model.n_vertices * 12 > MAX_POSTURES_BYTES:
        raise ConfigError(f"count: expected at most {MAX_POSTURES_BYTES // (12 * model.n_vertices)} "
                          f"postures of the {model.n_vertices}-vertex face (the "
                          f"{MAX_POSTURES_BYTES >> 30} GiB limit of a posture set), got {count}")
    if isinstance(chunk, bool) or not isinstance(chunk, numbers.Integral) or chunk < 1:
        raise ConfigError(f"chunk: expected an integer >= 1, got {chunk!r}")
    count = int(count)
    identity = model.identity_weights(seed) if identity_weights is None else identity_weights
    weights = posture_weights(model.expression_names, count, _posture_rng(seed, rng_seed))
    n_v = model.n_vertices
    # posed exactly like ICTModel.faces_from_weights (neutral + identity + expressions, float64,
    # cm -> mm), with the identity offset computed once instead of once per chunk
    neutral = model.face(identity)  # (V, 3) float64 mm
    if offsets_mm is not None:
        neutral = neutral + np.asarray(offsets_mm, dtype=np.float64).reshape(n_v, 3)
    modes_mm = model.expression_modes.reshape(model.n_expressions, -1).astype(np.float64) * 10.0
    verts = np.empty((count, n_v, 3), dtype=np.float32)
    for start in range(0, count, chunk):
        stop = min(start + chunk, count)
        verts[start:stop] = (weights[start:stop] @ modes_mm).reshape(-1, n_v, 3) + neutral
        if progress is not None:
            progress(stop - start)
    ax = scanner_axis(model, neutral)
    paths = model.lip_paths()
    modes = model.expression_modes * np.float32(10.0)
    if smoothing.enabled:
        from ..sources.ict.smoothpaths import contour_points

        cp = contour_points(model, smoothing)
        verts, neutral, modes = cp.extend(verts), cp.extend(neutral), cp.extend(modes)
        paths = cp.paths
    ps = PostureSet(
        verts=verts,
        faces=model.faces.astype(np.int32),
        axis=np.array([ax["origin"], ax["direction"], ax["front"]], dtype=np.float64),
        **{k: paths[k].astype(np.int32) for k in PATH_KEYS},
        expr_weights=weights.astype(np.float32),
        face_region=tuple(int(x) for x in model.regions["face"]),
        regions={k: (int(a), int(b)) for k, (a, b) in model.regions.items()},
        neutral=neutral.astype(np.float32),
        expression_modes=modes.astype(np.float32),
        expression_names=list(model.expression_names),
    )
    log.info("ICT postures: identity seed %s, %d postures, %d vertices (%s contours)", seed, count,
             ps.n_vertices, "smooth" if smoothing.enabled else "edge-path")
    return ps
