"""The offscreen OpenGL of a Ray worker (:mod:`liptorch.stimuli.ray`): its backend chosen once
per process and, on GPU nodes, the EGL device of its CUDA device.

Headless OpenGL on the workers
------------------------------
Each worker process selects its own offscreen backend once (:func:`select_backend`: EGL first,
then OSMesa).  With GPUs (``RaySettings.gpus_per_row`` > 0, so Ray sets
``CUDA_VISIBLE_DEVICES`` for the task) the worker maps its CUDA device to the EGL device
that drives it: EGL enumerates devices (``eglQueryDevicesEXT``) in its own order, not CUDA's,
so the worker asks each EGL device for ``EGL_CUDA_DEVICE_NV`` (``EGL_NV_device_cuda``) and
takes the one whose CUDA ordinal is the task's (ordinal 0 of its ``CUDA_VISIBLE_DEVICES``:
like CUDA, the attribute counts visible devices only) (:func:`egl_device_for_cuda`, a pure
function; pyrender opens ``$EGL_DEVICE_ID``).  This happens before any CUDA context exists in
the worker (liptorch renders on the CPU and never makes one itself).  The ``GL_RENDERER`` of
the context is recorded in index.csv (``gl_renderer``), so a silent fall-back to llvmpipe is
visible, and so is the node (``node``: host name and Ray node id).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os
from typing import Sequence

from ..errors import RenderError

log = logging.getLogger(__name__)

__all__ = ["EGL_CUDA_DEVICE_NV", "egl_device_for_cuda", "worker_renderer"]

EGL_CUDA_DEVICE_NV = 0x323A


def egl_device_for_cuda(cuda_device: int, egl_cuda_ordinals: Sequence[int | None]) -> int:
    """The index (in ``eglQueryDevicesEXT``'s order, as pyrender's ``EGL_DEVICE_ID`` counts)
    of the EGL device that drives CUDA device ``cuda_device``.

    ``egl_cuda_ordinals[i]``: what EGL device ``i`` answers for ``EGL_CUDA_DEVICE_NV`` (None
    where it has no CUDA device: Mesa's software device, another vendor's GPU).  RenderError
    when no EGL device, or more than one, answers ``cuda_device``.
    """
    hits = [i for i, c in enumerate(egl_cuda_ordinals) if c is not None and c == cuda_device]
    if len(hits) != 1:
        raise RenderError(f"EGL device: expected exactly one EGL device for CUDA device "
                          f"{cuda_device}, got {len(hits)} (EGL_CUDA_DEVICE_NV of the EGL "
                          f"devices in order: {list(egl_cuda_ordinals)})")
    return hits[0]


def _egl_cuda_ordinals() -> list[int | None]:
    """``EGL_CUDA_DEVICE_NV`` of every EGL device (None where it has none), through libEGL
    directly (not PyOpenGL, which binds its platform once per process)."""
    name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        egl = ctypes.CDLL(name)
    except OSError as exc:
        raise RenderError(f"EGL device: cannot load {name} ({exc})") from None
    egl.eglGetProcAddress.restype = ctypes.c_void_p
    egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    q_devices = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
    q_attrib = egl.eglGetProcAddress(b"eglQueryDeviceAttribEXT")
    if not q_devices or not q_attrib:
        raise RenderError("EGL device: this libEGL has no EGL_EXT_device_enumeration/"
                          "EGL_EXT_device_query, so it cannot map CUDA devices")
    query_devices = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_int, ctypes.c_void_p,
                                     ctypes.POINTER(ctypes.c_int))(q_devices)
    query_attrib = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_void_p, ctypes.c_int,
                                    ctypes.POINTER(ctypes.c_ssize_t))(q_attrib)
    n = ctypes.c_int(0)
    if not query_devices(0, None, ctypes.byref(n)) or n.value < 1:
        return []
    devices = (ctypes.c_void_p * n.value)()
    if not query_devices(n.value, devices, ctypes.byref(n)):
        return []
    out: list[int | None] = []
    for k in range(n.value):
        v = ctypes.c_ssize_t(-1)
        out.append(int(v.value) if query_attrib(devices[k], EGL_CUDA_DEVICE_NV, ctypes.byref(v))
                   else None)
    return out


_worker_gl: str | None = None  # this worker process's GL_RENDERER, once its backend is chosen


def worker_renderer(gpu: bool) -> str:
    """Select this worker process's offscreen backend (once): with a GPU, EGL on the EGL device
    of its CUDA device.  Returns ``GL_RENDERER``."""
    global _worker_gl
    if _worker_gl is None:
        from ..render.backend import backend_info, select_backend

        if gpu and backend_info() is None and "EGL_DEVICE_ID" not in os.environ:
            index = egl_device_for_cuda(0, _egl_cuda_ordinals())
            os.environ["EGL_DEVICE_ID"] = str(index)  # pyrender's EGL device
            log.info("CUDA device 0 (CUDA_VISIBLE_DEVICES=%s) is EGL device %d",
                     os.environ.get("CUDA_VISIBLE_DEVICES", ""), index)
        select_backend()
        _worker_gl = backend_info().renderer
    return _worker_gl
