"""The Ray engine of :func:`liptorch.media.stimuli.make_stimuli` (``liptorch stimuli --engine
ray``): a manifest's rows rendered as Ray tasks, on a cluster (``ray start --head`` elsewhere,
``RaySettings.address``) or on a local Ray runtime, with the serial engine's videos, index.csv
and resume.

Ray is an optional extra (``pip install liptorch[ray]``); it is imported only when this engine
runs, and without it the run fails with one ConfigError naming the extra.

What runs where
---------------
The **driver** (the process that calls :func:`run_ray`) does all the bookkeeping the serial
engine does, with the same code (:class:`liptorch.media.stimuli._Run`): it checks every row,
computes its inputs checksum, skips the rows that are done, and writes index.csv.  Each row to
make becomes one task.  Its inputs (frames file, speaker, motion model, coeffs, transcript and
blend partner, the WAV or dub track, a viseme table file) travel through Ray's **object
store**: the driver reads each distinct input file once per run and ``ray.put`` s its bytes
once, however many rows use it, and passes the references.  A **worker** writes the bytes into
a private temporary folder (``liptorch-ray-<pid>-<row>-*`` in its temp dir, removed when the
task ends), renders the row there with the serial engine's step (:func:`_render_row`: the same
animation, camera, conditions and encoder settings) and returns the finished video's bytes.
No filesystem is shared: a worker never opens a path of the driver.  The driver writes each
returned video atomically (:func:`liptorch.io.outputs.write_bytes_atomic`), hashes it and
rewrites index.csv after every row, exactly as the serial engine does, so the content hashes
and the resume semantics are the same: a Ray run followed by a serial run (or the other way
round) skips every row.  The video's sha256 equals the serial engine's on machines with the
same encoder build and CPU count (x264 is deterministic for a given thread count); resume does
not depend on it (it compares the file with the recorded sha256 and the inputs checksum).

Rows are made in parallel, ``workers`` at a time (default: every CPU of the runtime), and
finish in any order; ``on_row`` is called as each finishes, and a row's progress (its frames)
is reported once, when it is done.  A transcript row's animation is made on the worker that
renders the row (the serial engine's sharing of one animation between the rows that show it
is per process; each task animates its own).

Faults
------
* A worker process that dies mid-row (SIGKILL, out of memory, a lost node) has its task
  retried by Ray, ``max_retries`` times; when the retries are exhausted the row fails alone
  with the reason (``worker died (3 attempts): WorkerCrashedError ...``) in the index.
* A row that fails on bad input (a LiptorchError or OSError in the row: a malformed TextGrid,
  an unreadable frames file) is not retried: the worker returns the one-line reason and the row
  fails alone as in the serial engine.  Other exceptions are bugs: they stop the run, as in the
  serial engine.
* Ctrl-C (KeyboardInterrupt, or :class:`liptorch.io.outputs.Terminated`) in the driver cancels
  the remaining tasks (``ray.cancel(force=True)``: a running row's worker process is killed, since
  an interrupt inside a worker can land in the middle of an import and leave that process broken
  for the rows it would take next; its temporary folder goes with the next task on its node), leaves
  index.csv consistent with the folder (a video written but not yet indexed is removed) and
  re-raises.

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
import hashlib
import logging
import os
import shutil
import socket
import tempfile
import time
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Sequence

from ..errors import ConfigError, LiptorchError, RenderError
from ..io.outputs import write_bytes_atomic
from .stimuli import _Job, _Run, _RowCache, _exc_text, _render_row

log = logging.getLogger(__name__)

__all__ = ["EGL_CUDA_DEVICE_NV", "RaySettings", "RayStats", "egl_device_for_cuda", "run_ray"]

EGL_CUDA_DEVICE_NV = 0x323A
_INSTALL = "pip install liptorch[ray]"
#: how long Ctrl-C waits for the cancelled rows' workers to be gone (returns as soon as they are)
_CANCEL_WAIT_S = 15.0
#: the fields of a row's plan that name input files (each travels through the object store)
_FILE_FIELDS = ("frames", "speaker", "motion", "coeffs", "audio", "transcript", "blend")


@dataclass
class RaySettings:
    """How the Ray engine runs.

    address: ``HOST:PORT`` of a running cluster's head (``ray start --head --port PORT``), or
    ``auto``; None starts a local Ray runtime for the run (and stops it afterwards).  A Ray
    runtime already initialised in this process (``ray.init`` by the caller) is used as it is.
    workers: rows rendered at once (the local runtime gets as many CPUs); None: the local
    runtime gets every CPU, on a cluster every row is submitted and Ray schedules them.
    max_retries: how often a row whose worker died is tried again (then it fails alone).
    gpus_per_row: the GPUs a row's task asks Ray for (0: CPU-only; on GPU nodes e.g. 0.25, so
    four rows share a GPU, each mapped to its EGL device).
    """

    address: str | None = None
    workers: int | None = None
    max_retries: int = 2
    gpus_per_row: float = 0.0

    def __post_init__(self) -> None:
        if self.address is not None:
            a = self.address
            host, sep, port = a.rpartition(":") if isinstance(a, str) else ("", "", "")
            ok = isinstance(a, str) and (a == "auto" or a.startswith("ray://") or (
                sep and host and port.isdigit() and 0 < int(port) < 65536))
            if not ok:
                raise ConfigError(f"address: expected HOST:PORT of a Ray head (or auto, or "
                                  f"ray://HOST:PORT), got {a!r}")
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(
                self.workers, int) or self.workers < 1):
            raise ConfigError(f"workers: expected a whole number >= 1 (or None), got "
                              f"{self.workers!r}")
        if (isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int)
                or self.max_retries < 0):
            raise ConfigError(f"max_retries: expected a whole number >= 0, got "
                              f"{self.max_retries!r}")
        g = self.gpus_per_row
        if isinstance(g, bool) or not isinstance(g, (int, float)) or not 0 <= g <= 64:
            raise ConfigError(f"gpus_per_row: expected a number of GPUs in [0, 64], got {g!r}")


@dataclass
class RayStats:
    """What a Ray run moved: ``put_bytes`` (inputs into the object store, each file once),
    ``put_files``, ``video_bytes`` (finished videos back to the driver), ``tasks`` submitted,
    and ``driver_s``: the driver's own time per finished row, summed (fetching the result,
    writing and hashing the video, rewriting index.csv: what bounds the rows/s one driver can
    take in)."""

    put_bytes: int = 0
    put_files: int = 0
    video_bytes: int = 0
    tasks: int = 0
    driver_s: float = 0.0


def _import_ray():
    try:
        import ray
    except ImportError as exc:
        raise ConfigError(f"engine: ray is not installed (install the extra: {_INSTALL}), "
                          f"got ImportError: {exc}") from None
    return ray


# --------------------------------------------------------------------------------------------
# GPU workers: the CUDA device's EGL device
# --------------------------------------------------------------------------------------------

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


def _worker_renderer(gpu: bool) -> str:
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


def _node() -> str:
    try:
        import ray

        node = ray.get_runtime_context().get_node_id() if ray.is_initialized() else ""
    except ImportError:
        node = ""
    host = socket.gethostname()
    return f"{host}/{node[:12]}" if node else host


# --------------------------------------------------------------------------------------------
# one row on a worker
# --------------------------------------------------------------------------------------------

def task_spec(job: _Job, settings) -> tuple[dict, list[Path]]:
    """What a row's task needs: a picklable spec (no driver path in it) and the input files
    whose bytes go with it, in the order the task receives them."""
    plan = job.plan
    files: list[Path] = []
    slots: dict[str, int] = {}
    for f in _FILE_FIELDS:
        p = getattr(plan, f)
        if p is not None:
            slots[f] = len(files)
            files.append(p)
    speak = settings.speak
    visemes = None
    if isinstance(getattr(speak, "visemes", None), (str, os.PathLike)):
        visemes = len(files)
        files.append(Path(speak.visemes))
        speak = replace(speak, visemes=None)
    names = [p.name for p in files]
    bare = replace(plan, **{f: None for f in _FILE_FIELDS}, inputs=[])
    spec = {"name": job.row.name, "plan": bare, "slots": slots, "names": names,
            "video": settings.video, "speak": speak, "visemes": visemes}
    return spec, files




def _sweep_dead_workers() -> None:
    """Remove the temporary folders of workers on this node that died mid-row (SIGKILL, out of
    memory, a cancelled row: they could not clean up).  Run at the start of every task (a glob
    of the temp dir): a worker process takes many rows, and a folder left while it lived must
    go with the next one.  A zombie (killed, not yet reaped) counts as dead."""
    root = Path(tempfile.gettempdir())
    for p in root.glob("liptorch-ray-*-*"):
        pid = p.name.split("-")[2]
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            pass
        except PermissionError:
            continue  # another user's
        else:
            if not _is_zombie(int(pid)):
                continue  # alive
        shutil.rmtree(p, ignore_errors=True)
        log.info("removed %s of a worker that died", p)


def _is_zombie(pid: int) -> bool:
    """Whether process ``pid`` has exited but is not reaped yet (Linux /proc; False elsewhere)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rfind(")") + 2:stat.rfind(")") + 3] == "Z"


def render_task(spec: dict, *blobs: bytes, gpu: bool = False) -> dict:
    """The body of a row's Ray task (a plain function: callable without Ray): write the input
    ``blobs`` into a private temporary folder, render the row there, return the video's bytes
    and what the index records.  A LiptorchError or OSError of the row comes back as
    ``{"status": "error", "error": ...}`` (not retried), the k-th input's local path in it as
    ``"\\x00k\\x00"`` (the driver puts its own path back); a dead worker is Ray's to retry."""
    name = spec["name"]
    _sweep_dead_workers()
    tmp = Path(tempfile.mkdtemp(prefix=f"liptorch-ray-{os.getpid()}-{name}-"))
    try:
        local: list[Path] = []
        try:
            renderer = _worker_renderer(gpu)
            for k, (fname, data) in enumerate(zip(spec["names"], blobs)):
                p = tmp / f"in{k}" / fname
                p.parent.mkdir()
                p.write_bytes(data)
                local.append(p)
            plan = replace(spec["plan"], **{f: local[i] for f, i in spec["slots"].items()})
            speak = spec["speak"]
            if spec["visemes"] is not None:
                speak.visemes = str(local[spec["visemes"]])
            target = tmp / "out" / f"{name}.mp4"
            res = _render_row(plan, _RowCache(speak, {}), spec["video"], target, name)
            video = target.read_bytes()
        except (LiptorchError, OSError) as exc:  # the row's reason, with the driver's paths
            text = _exc_text(exc)
            for k, p in enumerate(local):
                text = text.replace(str(p), f"\x00{k}\x00")
            return {"status": "error", "error": text, "node": _node()}
        res = replace(res, path=None, png_paths=[])
        return {"status": "ok", "video": video, "result": res, "gl_renderer": renderer,
                "node": _node()}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# --------------------------------------------------------------------------------------------
# the driver
# --------------------------------------------------------------------------------------------

def _worker_died(ray) -> tuple[type[BaseException], ...]:
    """Ray's errors that mean the task's worker (or node) was lost, not that the row is bad."""
    e = ray.exceptions
    return (e.WorkerCrashedError, e.NodeDiedError, e.OutOfMemoryError, e.ObjectLostError,
            e.OwnerDiedError, e.LocalRayletDiedError)


def run_ray(run: _Run, settings: RaySettings | None,
            on_row: Callable[[Any, str], None] | None = None,
            progress_factory: Callable[[str, int], Any] | None = None,
            stats: RayStats | None = None) -> None:
    """Make ``run``'s rows as Ray tasks (the module docstring); ``stats`` (optional) is filled
    with the object-store traffic."""
    rs = settings if settings is not None else RaySettings()
    if not isinstance(rs, RaySettings):
        raise ConfigError(f"ray: expected a RaySettings, got {type(rs).__name__}")
    stats = stats if stats is not None else RayStats()
    ray = _import_ray()

    jobs: list[_Job] = []
    busy: set[str] = set()
    for row in run.rows:  # checks, checksums and skips here; the rest becomes tasks
        try:
            job = run.prepare(row)
        except (LiptorchError, OSError) as exc:
            entry = run.failed_entry(row, _exc_text(exc), remove_stale=row.name not in busy)
            run.record(row, entry, "error")
            if on_row is not None:
                on_row(entry, "error")
            continue
        if job.skip is not None:
            run.record(row, job.skip, "skipped")
            if on_row is not None:
                on_row(job.skip, "skipped")
        else:
            jobs.append(job)
            busy.add(row.name)
    if not jobs:
        return

    started = False
    if not ray.is_initialized():
        kw: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING,
                              "log_to_driver": False}
        if rs.address is None:
            kw["num_cpus"] = rs.workers or os.cpu_count() or 1
        ray.init(address=rs.address, **kw)
        started = True
    try:
        _drive(ray, run, jobs, rs, on_row, progress_factory, stats)
    finally:
        if started:
            ray.shutdown()


def _drive(ray, run: _Run, jobs: list[_Job], rs: RaySettings, on_row, progress_factory,
           stats: RayStats) -> None:
    gpu = rs.gpus_per_row > 0
    task = ray.remote(render_task).options(
        num_cpus=1, num_gpus=rs.gpus_per_row, max_retries=rs.max_retries, retry_exceptions=False,
        name="liptorch-stimulus")
    refs: dict[str, Any] = {}  # input file -> its object in the store (one put per file)

    def submit(job: _Job):
        spec, files = task_spec(job, run.s)
        args = []
        for p in files:
            key = str(p.resolve())
            if key not in refs:
                data = p.read_bytes()
                refs[key] = ray.put(data)
                stats.put_bytes += len(data)
                stats.put_files += 1
            args.append(refs[key])
        stats.tasks += 1
        return task.remote(spec, *args, gpu=gpu), files

    queue = deque(jobs)
    limit = rs.workers or len(jobs)
    pending: dict[Any, _Job] = {}
    inputs: dict[Any, list[Path]] = {}  # a pending task's input files (driver paths)
    attempts = rs.max_retries + 1
    died = _worker_died(ray)
    finished = False
    current: str | None = None
    try:
        while queue or pending:
            while queue and len(pending) < limit:
                job = queue.popleft()
                try:
                    ref, files = submit(job)
                    pending[ref] = job
                    inputs[ref] = files
                except (LiptorchError, OSError) as exc:  # an input that vanished since its check
                    entry = run.failed_entry(job.row, _exc_text(exc))
                    run.record(job.row, entry, "error")
                    if on_row is not None:
                        on_row(entry, "error")
            if not pending:
                continue
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ref)
            current = job.row.name
            t0 = time.perf_counter()
            entry, what, frames = _collect(ray, run, job, ref, inputs.pop(ref), died, attempts,
                                           stats)
            run.record(job.row, entry, what)
            stats.driver_s += time.perf_counter() - t0
            current = None
            if frames and progress_factory is not None:
                bar = progress_factory(job.row.name, frames)
                bar(frames)
                if hasattr(bar, "close"):
                    bar.close()
            if on_row is not None:
                on_row(entry, what)
        finished = True
    finally:
        if not finished:  # Ctrl-C, SIGTERM, a bug: stop the rest, the index and folder agree
            for ref in pending:
                ray.cancel(ref, force=True)
            log.info("cancelled %d running and %d waiting rows", len(pending), len(queue))
            try:  # a moment for the cancelled workers to be killed
                if pending:
                    ray.wait(list(pending), num_returns=len(pending), timeout=_CANCEL_WAIT_S)
            except KeyboardInterrupt:  # a second Ctrl-C: stop waiting
                pass
            run.interrupted(current)


def _collect(ray, run: _Run, job: _Job, ref, files: list[Path], died, attempts: int,
             stats: RayStats) -> tuple[Any, str, int]:
    """A finished task's row: (index row, what, frames)."""
    try:
        out = ray.get(ref)
    except died as exc:
        why = " ".join(str(exc).split())[:200]
        reason = (f"worker died ({attempts} attempt{'s' if attempts != 1 else ''}): "
                  f"{type(exc).__name__}: {why}")
        return run.failed_entry(job.row, reason), "error", 0
    if out["status"] != "ok":
        text = out["error"]
        for k, p in enumerate(files):
            text = text.replace(f"\x00{k}\x00", str(p))
        return run.failed_entry(job.row, text, node=out["node"]), "error", 0
    data = out["video"]
    stats.video_bytes += len(data)
    try:
        write_bytes_atomic(job.target, data)
    except (LiptorchError, OSError) as exc:
        return run.failed_entry(job.row, _exc_text(exc)), "error", 0
    res = out["result"]
    entry = run.made_entry(job, res, hashlib.sha256(data).hexdigest(), out["gl_renderer"],
                           out["node"])
    return entry, "made", res.frames

