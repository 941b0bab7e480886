"""A small random posture set and the one-line error check of the posture and motion tests."""
from __future__ import annotations

import numpy as np

from liptorch.io.postureset import PostureSet


def toy_postures(n=10, n_v=60, rank=None, seed=0, extras=True) -> PostureSet:
    """A small random posture set: a strip mesh, ``rank`` random modes (default n - 1)."""
    rng = np.random.default_rng(seed)
    rank = n - 1 if rank is None else rank
    base = rng.normal(size=(n_v, 3)) * 20
    modes = rng.normal(size=(rank, n_v, 3))
    w = rng.uniform(0, 1, size=(n, rank))
    w[0] = 0
    verts = base + np.einsum("pr,rvc->pvc", w, modes)
    faces = np.array([[i, i + 1, i + 2] for i in range(n_v - 2)], dtype=np.int32)
    kw = {}
    if extras:
        kw = dict(neutral=base.astype(np.float32), expression_modes=modes.astype(np.float32),
                  expression_names=[f"e{i}" for i in range(rank)])
    return PostureSet(
        verts=verts.astype(np.float32), faces=faces, axis=np.eye(3),
        outer_upper=np.array([0, 1, 2, 3, 4]), outer_lower=np.array([0, 5, 6, 4]),
        inner_upper=np.array([10, 11, 12]), inner_lower=np.array([10, 13, 12]),
        expr_weights=w.astype(np.float32) if extras else np.zeros((n, 0), np.float32),
        face_region=(0, n_v // 2), regions={"face": (0, n_v // 2), "rest": (n_v // 2, n_v)}, **kw)


def one_line_error(exc_info, *words):
    msg = str(exc_info.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, (w, msg)
    return msg
