"""Animation: the lip animator (:mod:`.animator`) and its native C kernel (:mod:`.native`,
``csrc/lipanim.c``), registered as the PyTorch operator ``liptorch::animate_frames``.

Importing this package builds the kernel when no cached build is there (a log line says so), so
that no forward pays for a compiler run; ``LIPTORCH_NATIVE=0`` skips it.
"""
from .native import build_if_missing

build_if_missing()

from ..exports import lazy_exports  # noqa: E402

_EXPORTS = {
    "AnimationResult": ".animator", "LipAnimator": ".animator", "run_animation": ".animator",
    "LabiodentalSettings": ".labiodental", "run_with_strength": ".strength",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
