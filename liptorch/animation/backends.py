"""Where the animator's frames run: the native C kernel or the PyTorch reference.

:class:`LipBackends` is the backend half of :class:`~.animator.LipAnimator` (a mixin): it
chooses the backend (``backend="auto"``, ``"native"``, ``"torch"``), builds and caches the
native rig, streams a sequence chunk by chunk, and runs a chunk with requested closures on both
(sealed frames on the PyTorch path, the others in the kernel).

Shapes: T frames, P motion components.
"""
from __future__ import annotations

import logging

import torch

from . import native
from ..errors import ConfigError
from .result import FIELDS, AnimationResult

log = logging.getLogger("liptorch.animation.animator")


class LipBackends:
    """Backend dispatch of :class:`~.animator.LipAnimator` (module docstring)."""

    BACKENDS = ("auto", "native", "torch")

    def native_reason(self, coeffs: torch.Tensor) -> str | None:
        """Why ``coeffs`` cannot go to the native kernel (None: it can)."""
        if coeffs.device.type != "cpu":
            return f"input on {coeffs.device}, the kernel runs on the CPU"
        if coeffs.dtype not in (torch.float32, torch.float64):
            return f"dtype {coeffs.dtype}, the kernel takes float32 or float64"
        if torch.is_grad_enabled() and coeffs.requires_grad:
            return "coeffs require grad (autograd runs on the PyTorch path)"
        if native.load() is None:
            return native.unavailable_reason()
        return None

    def resolved_backend(self, coeffs: torch.Tensor) -> str:
        """``"native"`` or ``"torch"``: where :meth:`stream` runs ``coeffs`` (an error if
        ``backend="native"`` and the kernel does not apply)."""
        if self.backend == "torch":
            return "torch"
        why = self.native_reason(coeffs)
        if why is not None and self.backend == "native":
            raise ConfigError(f"backend: expected the native kernel to apply, got: {why}")
        return "torch" if why else "native"

    def _native_key(self) -> tuple:
        """Everything the native rig is built from: every config field, the contact settings, and
        each buffer's identity, in-place version, dtype, device and shape (so a changed
        ``config.smooth_passes``, a ``load_state_dict`` or ``.to()`` rebuilds it)."""
        from dataclasses import fields

        cfg = tuple((f.name, getattr(self.config, f.name)) for f in fields(self.config))
        bufs = tuple((n, b.data_ptr(), b._version, b.dtype, b.device, tuple(b.shape)) for n, b in self.named_buffers())
        return (id(self.config), cfg, self.contact_passes, self.contact_tol_mm, tuple(self.sizes), bufs)

    def _chunk_native(self, coeffs: torch.Tensor) -> AnimationResult:
        key = self._native_key()
        if self._native_rig is None or self._native_rig[0] != key:
            self._native_rig = (key, native.NativeRig(self))
        if not self.contact:
            return AnimationResult(*self._native_rig[1].run(native.load(), coeffs, False,
                                                            torch.get_num_threads()))
        # the kernel computes in float64 whatever the input; the separation runs on its float64
        # output too, so a float32 result is the float64 one rounded (as on the PyTorch path)
        out = self._separate(AnimationResult(*self._native_rig[1].run(
            native.load(), coeffs.double(), True, torch.get_num_threads())))
        dt = coeffs.dtype
        return AnimationResult(out.verts.to(dt), out.flagged, out.corrected,
                               out.penetration_before.to(dt), out.penetration_after.to(dt))

    def stream(self, coeffs: torch.Tensor, seal: torch.Tensor | None = None):
        """Yield :class:`AnimationResult` chunk by chunk (memory flat in T).

        seal: (T,) bool or None — frames whose lips must meet (requested closures; they need
        ``contact=True``).  The sealed frames run on the PyTorch path (the native kernel has no
        requested closures), the others where ``backend`` says (:meth:`_chunk_mixed`);
        ``backend="native"`` refuses seals."""
        if coeffs.dim() != 2 or coeffs.shape[1] != self.n_components:
            raise ConfigError(f"coeffs: expected (T, {self.n_components}), got {tuple(coeffs.shape)}")
        if not coeffs.is_floating_point():
            raise ConfigError(f"coeffs: expected a float tensor, got {coeffs.dtype}")
        if not bool(torch.isfinite(coeffs).all()):
            bad = int((~torch.isfinite(coeffs)).any(1).nonzero()[0])
            raise ConfigError(f"coeffs: expected finite values, got NaN/inf in frame {bad}")
        if coeffs.device != self.contour_mean.device:  # the device follows the input
            log.info("moving the animator to %s", coeffs.device)
            self.to(coeffs.device)
        seal = self.check_seal(seal, coeffs)
        if seal is None:
            step = self._chunk_native if self.resolved_backend(coeffs) == "native" else self._chunk
            for start in range(0, coeffs.shape[0], self.chunk):
                yield step(coeffs[start:start + self.chunk])
            return
        mixed = self.resolved_backend(coeffs) == "native"
        for start in range(0, coeffs.shape[0], self.chunk):
            c, sl = coeffs[start:start + self.chunk], seal[start:start + self.chunk]
            yield self._chunk_mixed(c, sl) if mixed else self._chunk(c, sl)

    def _chunk_mixed(self, coeffs: torch.Tensor, seal: torch.Tensor) -> AnimationResult:
        """A chunk with requested closures on the CPU: the sealed frames on the PyTorch path,
        the others in the native kernel (the two agree to float64 rounding), in frame order."""
        shut = seal.nonzero().squeeze(1)
        free = (~seal).nonzero().squeeze(1)
        if len(free) == 0:
            return self._chunk(coeffs, seal)
        a = self._chunk_native(coeffs[free])
        if len(shut) == 0:
            return a
        b = self._chunk(coeffs[shut], seal[shut])
        out = []
        for name in FIELDS:
            x, y = getattr(a, name), getattr(b, name).to(getattr(a, name).dtype)
            z = x.new_empty((coeffs.shape[0], *x.shape[1:]))
            z[free], z[shut] = x, y
            out.append(z)
        return AnimationResult(*out)

    def sealed_backend(self, coeffs: torch.Tensor) -> str:
        """Where a sequence with requested closures runs: ``"native+torch"`` (sealed frames on
        the PyTorch path, the others in the native kernel) or ``"torch"``."""
        return "native+torch" if self.resolved_backend(coeffs) == "native" else "torch"



__all__ = ["LipBackends"]
