"""Offscreen OpenGL backend selection, judged by behaviour: a backend works when it makes a context
and that context answers ``GL_RENDERER`` / ``GL_VERSION``.

Why behaviour and not module names: PyOpenGL 3.1 had one platform module per API (``egl``,
``glx``, ``osmesa``), but PyOpenGL 4.0 serves GLX *and* EGL from one ``linux`` platform class
that picks the API at run time, so the name of the loaded platform no longer says whether EGL
works.  pyrender chooses its own context code (EGL or OSMesa) from ``$PYOPENGL_PLATFORM`` when an
``OffscreenRenderer`` is made, so that variable must name the backend for as long as we render.

PyOpenGL binds itself to one platform when it is first imported and cannot be imported afresh in
the same process (PyOpenGL 4 installs an import hook; purging and re-importing it recurses).  So
the *fallback* is probed in a child process: :func:`select_backend` with no preference tries
each candidate (egl, then osmesa) in a short-lived ``python -c`` child, takes the first that makes
a context, and only then initialises it here.  A backend named explicitly (argument or
``$PYOPENGL_PLATFORM``) is tried in this process directly, with no child and no fallback.

:func:`backend_info` says what was found: the backend, ``GL_RENDERER``, ``GL_VERSION``,
``GL_VENDOR`` and whether the renderer is a software rasteriser (llvmpipe, softpipe, swrast) or a
GPU, for the render reports.
"""
from __future__ import annotations

import logging
import os
import subprocess
import sys
from dataclasses import asdict, dataclass

from ..errors import ConfigError, RenderError

log = logging.getLogger(__name__)

__all__ = ["BACKENDS", "BackendInfo", "backend_info", "current_backend", "gl_errors", "select_backend"]

BACKENDS = ("egl", "osmesa")
_INSTALL_HINT = {
    "egl": "apt-get install libegl1 libgl1-mesa-dri (Mesa EGL with the llvmpipe/GPU drivers)",
    "osmesa": "apt-get install libosmesa6 (Mesa off-screen rendering)",
}
_SOFTWARE = ("llvmpipe", "softpipe", "swrast", "software rasterizer", "lavapipe")
_PROBE_TIMEOUT_S = 60.0

# The child's whole program: make a context under $PYOPENGL_PLATFORM, print its strings as JSON.
# A failure is its traceback on stderr; the parent reads the exception's line from there.
_PROBE = r"""
import json
import pyrender
from OpenGL import GL
r = pyrender.OffscreenRenderer(8, 8)
s = {k: GL.glGetString(getattr(GL, "GL_" + k.upper())) for k in ("renderer", "version", "vendor")}
r.delete()
import sys
sys.stdout.write(json.dumps({k: v.decode("utf-8", "replace") if isinstance(v, bytes) else v for k, v in s.items()}) + "\n")
"""


@dataclass(frozen=True)
class BackendInfo:
    """What the selected backend's context reported."""

    backend: str        # "egl" or "osmesa"
    renderer: str       # GL_RENDERER, e.g. "llvmpipe (LLVM 15.0.6, 256 bits)" or a GPU's name
    version: str        # GL_VERSION
    vendor: str         # GL_VENDOR
    software: bool      # True for a software rasteriser (llvmpipe & co.), False for a GPU

    @property
    def device(self) -> str:
        """``"llvmpipe (software)"``-style summary for reports and log lines."""
        return f"{self.renderer} ({'software' if self.software else 'GPU'})"

    def as_dict(self) -> dict:
        return {**asdict(self), "device": "software" if self.software else "gpu"}


_info: BackendInfo | None = None  # set once select_backend succeeded in this process


def _is_software(renderer: str) -> bool:
    low = renderer.lower()
    return any(s in low for s in _SOFTWARE)


def _gl_loaded() -> bool:
    return "OpenGL.platform" in sys.modules or "OpenGL.GL" in sys.modules


def gl_errors() -> tuple[type[BaseException], ...]:
    """Exception types that mean 'this OpenGL backend does not work here' (never a catch-all)."""
    errs: list[type[BaseException]] = [ImportError, OSError, RuntimeError, AssertionError,
                                       ValueError, AttributeError, TypeError, NameError,
                                       RecursionError]
    gl_error = getattr(sys.modules.get("OpenGL.error"), "Error", None)
    if gl_error is not None:
        errs.append(gl_error)
    return tuple(errs)


def _strings() -> dict[str, str]:
    from OpenGL import GL

    out = {}
    for key in ("renderer", "version", "vendor"):
        v = GL.glGetString(getattr(GL, "GL_" + key.upper()))
        if v is None:
            raise RuntimeError(f"glGetString(GL_{key.upper()}) returned nothing: no current context")
        out[key] = v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v)
    return out


def _init_here(name: str) -> BackendInfo:
    """Make a tiny context with backend ``name`` in this process and read its strings back."""
    os.environ["PYOPENGL_PLATFORM"] = name  # pyrender picks its context code from this
    import pyrender  # first OpenGL import happens here, under that platform

    probe = pyrender.OffscreenRenderer(8, 8)
    try:
        s = _strings()
    finally:
        probe.delete()
    return BackendInfo(name, s["renderer"], s["version"], s["vendor"], _is_software(s["renderer"]))


def _probe_child(name: str) -> str | None:
    """Try backend ``name`` in a child process: None if it made a context, else why not."""
    env = dict(os.environ, PYOPENGL_PLATFORM=name)
    try:
        res = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                             text=True, timeout=_PROBE_TIMEOUT_S, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return f"no answer within {_PROBE_TIMEOUT_S:g} s"
    except OSError as exc:
        return f"could not start {sys.executable}: {exc}"
    if res.returncode == 0 and res.stdout.strip().startswith("{"):
        return None
    lines = [ln.strip() for ln in (res.stderr or "").splitlines() if ln.strip()]
    # the traceback's last line is "ExceptionType: message"; skip logging noise after it
    errs = [ln for ln in lines if not ln.startswith(("File ", "Traceback", "^", "~"))]
    why = errs[-1] if errs else f"probe exited with status {res.returncode}"
    return why[:300]


def _candidates(name: str | None) -> tuple[list[str], bool]:
    """(backends to try in order, whether the choice was explicit)."""
    if name is not None:
        if name not in BACKENDS:
            raise ConfigError(f"backend: expected one of {BACKENDS}, got {name!r}")
        return [name], True
    env = os.environ.get("PYOPENGL_PLATFORM", "")
    if env == "":
        return list(BACKENDS), False
    if env not in BACKENDS:
        raise ConfigError(f"PYOPENGL_PLATFORM: expected one of {BACKENDS} for offscreen "
                          f"rendering (or unset, to try each), got {env!r}")
    return [env], True


def _fail(failures: list[tuple[str, str]], extra: str = "") -> RenderError:
    what = "; ".join(f"{c}: {why}" for c, why in failures)
    hints = " or ".join(_INSTALL_HINT[c] for c, _ in failures)
    return RenderError(f"backend: no working offscreen OpenGL backend (tried {what}){extra}; "
                       f"to fix: {hints}")


def select_backend(name: str | None = None) -> str:
    """Choose the offscreen OpenGL backend for this process and check that it makes a context.

    ``name``: ``"egl"`` or ``"osmesa"`` to insist on one, or None for the default:
    ``$PYOPENGL_PLATFORM`` when it names one (insisted on), else egl, then osmesa, each probed in
    a child process first (see the module docstring).  Calling it again is free; asking for
    another backend once one is initialised is a RenderError.  Returns the backend in use; its
    ``GL_RENDERER`` and ``GL_VERSION`` are logged and kept in :func:`backend_info`.  A backend
    that cannot start gives one RenderError with each candidate's own reason and what to install.
    """
    global _info
    cands, explicit = _candidates(name)
    if _info is not None:
        if name is not None and name != _info.backend:
            raise RenderError(f"backend: OpenGL is already initialised with {_info.backend!r} in "
                              f"this process, cannot switch to {name!r}; select it before "
                              f"rendering")
        return _info.backend

    failures: list[tuple[str, str]] = []
    if explicit or _gl_loaded():
        # One try, here.  Where OpenGL was imported before us (by the caller) we cannot switch
        # platforms any more; whether the backend works is still judged by making a context.
        chosen = cands[0] if explicit else None
        if chosen is None:
            env = os.environ.get("PYOPENGL_PLATFORM", "")
            chosen = env if env in BACKENDS else cands[0]
    else:
        chosen = None
        for cand in cands:
            why = _probe_child(cand)
            if why is None:
                chosen = cand
                break
            log.info("OpenGL backend %s unusable: %s", cand, why)
            failures.append((cand, why))
        if chosen is None:
            raise _fail(failures)
    try:
        info = _init_here(chosen)
    except gl_errors() as exc:
        failures.append((chosen, f"{type(exc).__name__}: {' '.join(str(exc).split())}"))
        extra = (" (OpenGL was imported before liptorch.render.renderer could select a backend; call "
                 "liptorch.render.renderer.select_backend() first or set PYOPENGL_PLATFORM)"
                 if _gl_loaded() and not explicit else "")
        raise _fail(failures, extra) from None
    _info = info
    log.info("OpenGL backend: %s, GL_RENDERER %s, GL_VERSION %s", info.backend, info.renderer,
             info.version)
    if info.software:
        log.info("rendering on a software rasteriser (%s), not a GPU", info.renderer)
    return info.backend


def current_backend() -> str | None:
    """The backend selected in this process, or None before :func:`select_backend` ran."""
    return None if _info is None else _info.backend


def backend_info() -> BackendInfo | None:
    """What the selected backend's context reported, or None before :func:`select_backend`."""
    return _info
