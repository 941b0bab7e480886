"""Cylindrical coordinates about the scanner axis.

A laser range scanner (Cyberware-style) measures r(θ, z) about a vertical axis.  liptorch keeps
that frame: ``up`` is the axis direction, ``front`` the unit direction (perpendicular to the axis)
from the axis toward the face, ``side = up × front``.  Then

    z = (p − origin) · up,   θ = atan2((p − origin) · side, (p − origin) · front),   r = |p⊥|.

θ = 0 faces the scanner's front, so the mouth never straddles the ±π cut.  Distances "in the
(θ, z) plane" use ``q = (r_ref · θ, z)`` in millimetres, where ``r_ref`` is the mean radius of the
outer lip contour: this is the metric the ATR method's "nearest point in the (θ, z) plane" needs.
All functions broadcast over leading dims and are differentiable.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from ..errors import ContourError


@dataclass
class CylinderFrame:
    """origin: (..., 3), up: (..., 3) unit, front: (..., 3) unit and ⟂ up."""

    origin: torch.Tensor
    up: torch.Tensor
    front: torch.Tensor

    @property
    def side(self) -> torch.Tensor:
        return torch.linalg.cross(self.up, self.front, dim=-1)

    @staticmethod
    def make(origin: torch.Tensor, direction: torch.Tensor, toward: torch.Tensor) -> "CylinderFrame":
        """Frame from an axis and a point (or direction) the face is toward.

        origin, direction: (..., 3); toward: (..., 3) a vector from the axis toward the face
        (its component along the axis is ignored).
        """
        n = torch.linalg.vector_norm(direction, dim=-1, keepdim=True)
        if bool((n <= 1e-12).any()):
            raise ContourError("axis.direction: expected a non-zero vector, got length 0")
        up = direction / n
        f = toward - (toward * up).sum(-1, keepdim=True) * up
        fn = torch.linalg.vector_norm(f, dim=-1, keepdim=True)
        if bool((fn <= 1e-9).any()):
            raise ContourError("axis.front: expected a direction not parallel to the axis, got a parallel one")
        return CylinderFrame(origin, up, f / fn)

    def to(self, ref: torch.Tensor) -> "CylinderFrame":
        return CylinderFrame(*(t.to(ref) for t in (self.origin, self.up, self.front)))

    def to_cyl(self, p: torch.Tensor) -> torch.Tensor:
        """p: (..., N, 3) world → (..., N, 3) as (r, θ, z); frame tensors broadcast as (..., 1, 3)."""
        basis = torch.stack([self.front, self.side, self.up], -1)  # (..., 3, 3) columns
        local = torch.matmul(p - self.origin.unsqueeze(-2), basis)  # (..., N, 3) = (x, y, z)
        x, y, z = local.unbind(-1)
        r = torch.sqrt(x * x + y * y + 1e-30)
        return torch.stack([r, torch.atan2(y, x), z], -1)

    def from_cyl(self, c: torch.Tensor) -> torch.Tensor:
        """c: (..., N, 3) as (r, θ, z) → (..., N, 3) world."""
        o, up, fr, sd = (t.unsqueeze(-2) for t in (self.origin, self.up, self.front, self.side))
        r, th, z = c.unbind(-1)
        return o + r[..., None] * (torch.cos(th)[..., None] * fr + torch.sin(th)[..., None] * sd) + z[..., None] * up

    def radial(self, p: torch.Tensor) -> torch.Tensor:
        """p: (..., N, 3) → (..., N, 3) unit vectors ⟂ axis, pointing away from it."""
        o, up = self.origin.unsqueeze(-2), self.up.unsqueeze(-2)
        d = p - o
        d = d - (d * up).sum(-1, keepdim=True) * up
        return d / torch.sqrt((d * d).sum(-1, keepdim=True) + 1e-30)
