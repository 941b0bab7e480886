"""The native animation kernel: ``csrc/lipanim.c``, built ahead of use and called as the PyTorch
operator ``liptorch::animate_frames`` (:func:`animate_frames`, a ctypes call inside).

:class:`liptorch.animation.animator.LipAnimator` runs its no-grad CPU forward in this kernel when it is
available (``backend="auto"``): the whole per-frame pipeline of the PyTorch reference, fused into
one pass per frame with the frame's data in the L1 cache, frames in parallel over
``torch.get_num_threads()`` OpenMP threads.  The PyTorch path stays the reference, and the one
used for autograd, CUDA, other dtypes and when no C compiler is found.

Building: :func:`load` compiles the source with the system C compiler (``$CC``, else ``cc``,
``gcc`` or ``clang``; about a second) into ``$LIPTORCH_CACHE_DIR`` (default
``~/.cache/liptorch``), named by a hash of the source, the flags and the CPU, written under a
temporary name and renamed, so parallel builds never load a half-written library.  It runs at
install (``python -m liptorch.animation.native``; ``make install`` does) and on the first import
of :mod:`liptorch.animation` when the cached build is missing (with a log line), never inside
a forward.  The ``Rig`` struct layout is checked against the C side when the library is
loaded.  Set ``LIPTORCH_NATIVE=0`` to switch it off.

The operator has a fake (meta) implementation giving its output shapes and dtypes, so it
traces under ``torch.compile`` / FakeTensor like any other op.
"""
from __future__ import annotations

import ctypes
import hashlib
import logging
import os
import platform
import shlex
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import torch

from ..errors import ConfigError

log = logging.getLogger(__name__)

SRC = Path(__file__).with_name("csrc") / "lipanim.c"
# tried in this order; the first that compiles is used
FLAG_SETS = (
    ["-O3", "-march=native", "-fopenmp", "-fno-math-errno"],
    ["-O3", "-fopenmp", "-fno-math-errno"],
    ["-O3", "-fno-math-errno"],  # no OpenMP: one thread
)


class _Rig(ctypes.Structure):
    """Mirror of ``Rig`` in lipanim.c (field order and types must match)."""

    _fields_ = [(n, ctypes.c_int32) for n in (
        "P", "n_ou", "n_ol", "n_iu", "n_il", "R", "n_upper", "n_lower", "M", "mv", "turn_iters",
        "smooth_passes", "contact", "contact_passes", "G")] + \
        [(n, ctypes.c_double) for n in ("depth_c", "blend_x", "max_shift", "tol")] + \
        [(n, ctypes.c_void_p) for n in ("mean", "comp", "origin", "up", "front", "x", "plane_ext", "ab_fit",
                                        "ab_meet", "meet_ext", "grp_upper", "grp_lower")]


def layout_mismatch(lib: ctypes.CDLL, struct: type[ctypes.Structure]) -> str | None:
    """Compare the C ``Rig`` layout the library reports (``lipanim_rig_size``, ``_fields``,
    ``_offsets``) with the ctypes mirror ``struct``: None if they agree, else a one-line reason
    (the first field that differs in name, offset or size, or the struct's size)."""
    try:
        size_fn, names_fn, offs_fn = lib.lipanim_rig_size, lib.lipanim_rig_fields, lib.lipanim_rig_offsets
    except AttributeError as exc:
        return f"the library does not describe its Rig layout ({exc})"
    size_fn.restype, size_fn.argtypes = ctypes.c_int64, []
    names_fn.restype, names_fn.argtypes = ctypes.c_char_p, []
    offs_fn.restype = ctypes.c_int
    offs_fn.argtypes = [ctypes.POINTER(ctypes.c_int64), ctypes.POINTER(ctypes.c_int64), ctypes.c_int]
    c_names = names_fn().decode().rstrip(",").split(",")
    n = len(c_names)
    offsets, sizes = (ctypes.c_int64 * n)(), (ctypes.c_int64 * n)()
    if offs_fn(offsets, sizes, n) != n:
        return f"Rig: the library reports {n} field names but a different number of offsets"
    py = [(name, getattr(struct, name).offset, getattr(struct, name).size) for name, _ in struct._fields_]
    for i, (cn, co, cs) in enumerate(zip(c_names, offsets, sizes)):
        if i >= len(py):
            return f"Rig field {i}: expected {cn} (offset {co}, {cs} bytes) in the ctypes mirror, got no field"
        name, off, sz = py[i]
        if (name, off, sz) != (cn, co, cs):
            return (f"Rig field {i}: expected {cn} at offset {co}, {cs} bytes (C), "
                    f"got {name} at offset {off}, {sz} bytes (ctypes)")
    if len(py) != n:
        return f"Rig: expected {n} fields (C), got {len(py)} in the ctypes mirror"
    if ctypes.sizeof(struct) != size_fn():
        return f"Rig: expected sizeof {size_fn()} bytes (C), got {ctypes.sizeof(struct)} (ctypes)"
    return None


@dataclass
class Kernel:
    lib: ctypes.CDLL
    path: Path
    flags: list[str]

    @property
    def threaded(self) -> bool:
        return "-fopenmp" in self.flags


class LayoutMismatch(OSError):
    """The built library's ``Rig`` struct differs from the ctypes mirror :class:`_Rig`."""


_state: dict = {}  # "kernel": Kernel, or "error": reason it is unavailable


def cache_dir() -> Path:
    d = os.environ.get("LIPTORCH_CACHE_DIR")
    if d:
        return Path(d)
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "liptorch"


def _compiler() -> list[str] | None:
    """The C compiler command: ``$CC`` (it may carry flags, e.g. ``gcc -m64``), else the first of
    cc, gcc, clang on the PATH."""
    cc = os.environ.get("CC", "").strip()
    if cc:
        cmd = shlex.split(cc)
        found = shutil.which(cmd[0])
        return [found, *cmd[1:]] if found else None
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return [found]
    return None


def _cpu_tag() -> str:
    """CPU features, so a cache shared between machines never loads another CPU's -march=native."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features")):
                return line
    except OSError:
        pass
    return platform.processor()


def _build(cc: list[str]) -> Kernel:
    src = SRC.read_bytes()
    out_dir = cache_dir()
    errors = []
    for flags in FLAG_SETS:
        key = hashlib.sha256(b"\0".join([src, " ".join(flags).encode(), " ".join(cc).encode(), platform.machine().encode(),
                                         _cpu_tag().encode()])).hexdigest()[:16]
        path = out_dir / f"lipanim-{key}.so"
        if not path.exists():
            log.info("building the native animation kernel (%s; no cached build in %s)", " ".join(flags), out_dir)
            out_dir.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".lipanim-", suffix=".so", dir=out_dir)
            os.close(fd)
            cmd = [*cc, *flags, "-fPIC", "-shared", "-o", tmp, str(SRC), "-lm"]
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
            except (OSError, subprocess.TimeoutExpired) as exc:
                proc = None
                errors.append(f"{' '.join(flags)}: {exc}")
            if proc is None or proc.returncode != 0:
                if proc is not None:
                    last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
                    errors.append(f"{' '.join(flags)}: {last}")
                Path(tmp).unlink(missing_ok=True)
                continue
            os.replace(tmp, path)
            log.info("built the native animation kernel: %s", path)
        try:
            lib = ctypes.CDLL(str(path))
        except OSError as exc:
            errors.append(f"loading {path}: {exc}")
            continue
        mismatch = layout_mismatch(lib, _Rig)
        if mismatch is not None:  # the same source under other flags has the same layout
            raise LayoutMismatch(f"{path}: {mismatch}")
        lib.lipanim_run.restype = ctypes.c_int
        lib.lipanim_run.argtypes = [ctypes.POINTER(_Rig), ctypes.c_void_p, ctypes.c_int, ctypes.c_int64,
                                    ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                                    ctypes.c_void_p, ctypes.c_void_p]
        return Kernel(lib, path, flags)
    raise OSError("; ".join(errors) or "no flag set compiled")


def load() -> Kernel | None:
    """The kernel, built if needed; None (with the reason in :func:`unavailable_reason`) if it
    cannot be had.  The outcome is remembered for the process (:func:`reset` forgets it)."""
    if "kernel" in _state:
        return _state["kernel"]
    if "error" in _state:
        return None
    if os.environ.get("LIPTORCH_NATIVE", "1").strip().lower() in ("0", "no", "off", "false"):
        _state["error"] = "switched off by LIPTORCH_NATIVE=0"
        return None
    cc = _compiler()
    if cc is None:
        env_cc = os.environ.get("CC", "").strip()
        _state["error"] = (f"no C compiler found (CC={env_cc!r} is not on the PATH)" if env_cc
                           else "no C compiler found (cc, gcc, clang)")
    else:
        try:
            _state["kernel"] = _build(cc)
            return _state["kernel"]
        except LayoutMismatch as exc:
            _state["error"] = f"the library's Rig layout does not match liptorch.animation.native._Rig ({exc})"
        except OSError as exc:
            _state["error"] = f"the build with {' '.join(cc)} failed ({exc})"
    log.warning("native animation kernel unavailable: %s; using the PyTorch path", _state["error"])
    return None


def unavailable_reason() -> str | None:
    return _state.get("error")


def reset() -> None:
    _state.clear()


_KERNELS: dict[int, Kernel] = {}  # kernel_id → a loaded library other than load()'s


def kernel_id(kernel: Kernel) -> int:
    """The ``kernel_id`` argument of :func:`animate_frames` that runs ``kernel`` (0: load()'s)."""
    if kernel is _state.get("kernel"):
        return 0
    _KERNELS[id(kernel)] = kernel  # kept alive: the id stays valid
    return id(kernel)


#: The rig's buffers, in the order :func:`animate_frames` takes them (the pointer fields of ``Rig``).
BUFFERS = ("mean", "comp", "origin", "up", "front", "x", "plane_ext", "ab_fit", "ab_meet", "meet_ext",
           "grp_upper", "grp_lower")
#: Its integer and float settings, in the order :func:`animate_frames` takes them.
DIMS = ("P", "n_ou", "n_ol", "n_iu", "n_il", "R", "n_upper", "n_lower", "M", "mv", "turn_iters",
        "smooth_passes", "contact_passes", "G")
PARAMS = ("depth_c", "blend_x", "max_shift", "tol")


# The operator is defined with torch.library's schema API rather than torch.library.custom_op:
# custom_op wraps every kernel in torch._disable_dynamo, which imports torch._dynamo (about a
# second) on the first call, so the first forward of every process would pay it.
_LIB = torch.library.Library("liptorch", "DEF")
_LIB.define("animate_frames(Tensor coeffs, Tensor[] buffers, int[] dims, float[] params, bool contact, "
            "int threads, int kernel_id=0) -> (Tensor, Tensor, Tensor, Tensor, Tensor)")


def animate_frames(coeffs: torch.Tensor, buffers: list[torch.Tensor], dims: list[int], params: list[float],
                   contact: bool, threads: int, kernel_id: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor,
                                                         torch.Tensor]:
    """The native kernel as one PyTorch operator (``torch.ops.liptorch.animate_frames``).

    coeffs: (T, P) float32/float64 CPU; buffers: the rig's tensors in :data:`BUFFERS` order
    (float64, group masks uint8, contiguous CPU, shapes as :class:`NativeRig` checks them); dims,
    params: the settings in :data:`DIMS` / :data:`PARAMS` order; contact: correct lip contact;
    threads: OpenMP threads; kernel_id: 0 for the built library (:func:`load`), else the
    :func:`kernel_id` of another loaded :class:`Kernel` (e.g. a sanitizer build).  → verts (T, S·M, 3), flagged (T, G, G) bool, corrected (T, S)
    bool, penetration before / after (T,), in the dtype of coeffs (S = n_upper + n_lower + 2).
    """
    kernel = _KERNELS.get(kernel_id) if kernel_id else load()
    if kernel is None:
        raise ConfigError(f"backend: expected the native kernel to be available, got: {unavailable_reason()}")
    r = _Rig()
    for name, v in zip(DIMS, dims):
        setattr(r, name, int(v))
    for name, v in zip(PARAMS, params):
        setattr(r, name, float(v))
    for name, t in zip(BUFFERS, buffers):
        setattr(r, name, t.data_ptr())
    r.contact = int(contact)
    c = coeffs.detach().contiguous()
    T, S, G = c.shape[0], r.n_upper + r.n_lower + 2, r.G
    verts = torch.empty(T, S * r.M, 3, dtype=c.dtype)
    flagged = torch.empty(T, G, G, dtype=torch.bool)
    corrected = torch.empty(T, S, dtype=torch.bool)
    pen_b, pen_a = torch.empty(T, dtype=c.dtype), torch.empty(T, dtype=c.dtype)
    rc = kernel.lib.lipanim_run(ctypes.byref(r), c.data_ptr(), int(c.dtype == torch.float64), T,
                                threads if kernel.threaded else 1, verts.data_ptr(), flagged.data_ptr(),
                                corrected.data_ptr(), pen_b.data_ptr(), pen_a.data_ptr())
    if rc != 0:
        raise MemoryError("native animation kernel: out of memory for its per-thread workspace")
    return verts, flagged, corrected, pen_b, pen_a


_LIB.impl("animate_frames", animate_frames, "CPU")


@torch.library.register_fake("liptorch::animate_frames")
def _animate_frames_fake(coeffs, buffers, dims, params, contact, threads, kernel_id=0):
    """Output shapes and dtypes of :func:`animate_frames` without running it."""
    d = dict(zip(DIMS, dims))
    T, S, G = coeffs.shape[0], d["n_upper"] + d["n_lower"] + 2, d["G"]
    return (coeffs.new_empty(T, S * d["M"], 3), coeffs.new_empty(T, G, G, dtype=torch.bool),
            coeffs.new_empty(T, S, dtype=torch.bool), coeffs.new_empty(T), coeffs.new_empty(T))


def build_if_missing() -> None:
    """Build (or load) the kernel now unless it is switched off: on the first import of
    :mod:`liptorch.animation`, so no forward pays for a compiler run.  Logs when it builds."""
    if os.environ.get("LIPTORCH_NATIVE", "1").strip().lower() in ("0", "no", "off", "false"):
        return
    load()


class NativeRig:
    """The fixed data of one animator, laid out for the kernel (float64 / uint8, contiguous, CPU).

    Keeps the tensors alive for as long as the ctypes struct points at them.
    """

    def __init__(self, an) -> None:
        c = an.config
        cpu = lambda t, dt=torch.float64: t.detach().to("cpu", dt).contiguous()  # noqa: E731
        self.keep = {
            "mean": cpu(an.contour_mean), "comp": cpu(an.contour_components),
            "origin": cpu(an.origin), "up": cpu(an.up), "front": cpu(an.front),
            "x": cpu(c.layout.x()), "plane_ext": cpu(an.plane_ext), "ab_fit": cpu(an.ab_fit),
            "ab_meet": cpu(an.ab_meet), "meet_ext": cpu(an.meet_extreme),
            "grp_upper": cpu(an.group_upper, torch.uint8), "grp_lower": cpu(an.group_lower, torch.uint8),
        }
        S, M, N, P, G = c.n_upper + c.n_lower + 2, c.samples, sum(an.sizes), an.n_components, an.group_upper.shape[1]
        want = {"mean": (3 * N,), "comp": (P, 3 * N), "origin": (3,), "up": (3,), "front": (3,), "x": (S,),
                "plane_ext": (S, 2), "ab_fit": (S, M, 2), "ab_meet": (S, M, 2), "meet_ext": (S, 2),
                "grp_upper": (c.n_upper + 2, G), "grp_lower": (c.n_lower + 2, G)}
        for name, shape in want.items():  # the kernel indexes by the config: never read past a buffer
            if tuple(self.keep[name].shape) != shape:
                raise ConfigError(f"config: expected the animator's {name} buffer to match its config, shape "
                                  f"{shape}, got {tuple(self.keep[name].shape)} (changed the layout after "
                                  f"building the LipAnimator? build a new one)")
        r = _Rig()
        r.P = an.n_components
        r.n_ou, r.n_ol, r.n_iu, r.n_il = an.sizes
        r.R, r.n_upper, r.n_lower = c.resample, c.n_upper, c.n_lower
        r.M, r.mv = c.samples, c.visible_samples
        r.turn_iters, r.smooth_passes = c.turn_iters, c.smooth_passes
        r.contact_passes, r.G = an.contact_passes, an.group_upper.shape[1]
        r.depth_c, r.blend_x, r.max_shift, r.tol = c.depth_mm, c.blend_x, c.smooth_max_shift_mm, an.contact_tol_mm
        self.struct = r
        self.buffers = [self.keep[name] for name in BUFFERS]
        self.dims = [int(getattr(r, name)) for name in DIMS]
        self.params = [float(getattr(r, name)) for name in PARAMS]

    def run(self, kernel: Kernel, coeffs: torch.Tensor, contact: bool, threads: int) -> tuple[torch.Tensor, ...]:
        """coeffs: (T, P) float32/float64 CPU → verts (T, V, 3), flagged (T, G, G) bool, corrected
        (T, S) bool, penetration before/after (T,), in the dtype of coeffs: one call of the
        operator ``liptorch::animate_frames`` (``kernel``, the loaded library, is the one it uses)."""
        return torch.ops.liptorch.animate_frames(coeffs.detach(), self.buffers, self.dims, self.params,
                                                 bool(contact), int(threads), kernel_id(kernel))


def main() -> None:
    """``python -m liptorch.animation.build``: build the kernel now; says where it is or why it is not."""
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    k = load()
    if k is None:
        log.warning("liptorch: native animation kernel not built (%s); the PyTorch path will be used",
                    unavailable_reason())
    else:
        log.info("liptorch: native animation kernel ready (%s, %s)", k.path, " ".join(k.flags))

