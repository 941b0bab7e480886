"""The result of animating a chunk of frames (:class:`AnimationResult`).

Shapes: T frames, G contact groups per lip, S sections, V lip vertices.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

#: the result's tensors, in order
FIELDS = ("verts", "flagged", "corrected", "penetration_before", "penetration_after")


@dataclass
class AnimationResult:
    """verts: (T, V, 3) mm; flagged: (T, G, G) bool group pairs (upper g, lower g') whose boxes
    overlap; corrected: (T, S) bool sections rebuilt; penetration_before/after: (T,) mm, the most
    the upper lip's margin lies below the lower lip's at any θ (0 where the lips do not overlap)."""

    verts: torch.Tensor
    flagged: torch.Tensor
    corrected: torch.Tensor
    penetration_before: torch.Tensor
    penetration_after: torch.Tensor



    @classmethod
    def concat(cls, parts) -> "AnimationResult":
        """The results of consecutive chunks as one."""
        return cls(*(torch.cat([getattr(p, f) for p in parts]) for f in FIELDS))


__all__ = ["FIELDS", "AnimationResult"]
