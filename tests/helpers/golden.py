"""Golden images: the comparison every rendering test uses, and ``LIPTORCH_UPDATE_GOLDEN=1`` to
regenerate them (tests/golden/<name>.png)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
UPDATE = os.environ.get("LIPTORCH_UPDATE_GOLDEN") == "1"

# The renders are bit-identical run to run (Mesa llvmpipe; the renderer lights the vertices in
# numpy).  A pixel "differs" when a channel is off by more than PIXEL_TOL levels (rounding drift in
# another Mesa's interpolation); an image matches its golden when at most MAX_DIFFERING pixels
# differ (an edge pixel's coverage flipping on another rasteriser) and none by more than MAX_ABS.
# The probes below (the sphere moved 2 mm along x, y or z, a colour inverted; a lip vertex moved
# 0.5 mm, a colour inverted in the composed face) must all fail this comparison from every camera,
# so the tolerance cannot silently loosen: the weakest probe, the sphere moved 2 mm along the
# profile camera's axis, changes 39 pixels by more than 2 levels; a lip vertex moved 0.5 mm
# toward the camera changes 15, along the axis 9.  The old mean ≤ 2 / p99 ≤ 30 test let the
# 2 mm moves pass (mean ≤ 1.25, p99 ≤ 20).
PIXEL_TOL = 2
MAX_DIFFERING = 4
MAX_ABS = 64


def image_mismatch(ref: np.ndarray, img: np.ndarray) -> str | None:
    """None if ``img`` matches the golden ``ref`` (both (H, W, 3) uint8), else why not."""
    if ref.shape != img.shape:
        return f"shape {img.shape}, golden {ref.shape}"
    diff = np.abs(ref.astype(np.int16) - img.astype(np.int16)).max(axis=2)
    n, worst = int((diff > PIXEL_TOL).sum()), int(diff.max())
    if n > MAX_DIFFERING or worst > MAX_ABS:
        return (f"{n} pixels differ by more than {PIXEL_TOL} levels (at most {MAX_DIFFERING} may), "
                f"the largest difference is {worst} (at most {MAX_ABS})")
    return None


def load_golden(name: str) -> np.ndarray:
    from PIL import Image

    path = GOLDEN / f"{name}.png"
    if not path.exists():
        pytest.fail(f"golden image {path} is missing; create it with LIPTORCH_UPDATE_GOLDEN=1")
    return np.asarray(Image.open(path).convert("RGB"))


def compare_golden(name: str, img: np.ndarray) -> None:
    from PIL import Image

    from liptorch.io.outputs import atomic_path

    if UPDATE:
        with atomic_path(GOLDEN / f"{name}.png") as tmp:
            Image.fromarray(img).save(tmp, format="PNG")
        return
    why = image_mismatch(load_golden(name), img)
    assert why is None, f"{name}: {why}"
