"""The worker side of the Ray engine (:mod:`liptorch.stimuli.ray`): what a row's task carries
(:func:`task_spec`) and the task's body (:func:`render_task`), which renders the row from the
bytes of its inputs in a private temporary folder, never from a path of the driver.
"""
from __future__ import annotations

import logging
import os
import shutil
import socket
import tempfile
from dataclasses import replace
from pathlib import Path

from ..errors import LiptorchError
from .cache import RowCache
from .egl import worker_renderer
from .run import Job, exc_text, render_row

log = logging.getLogger(__name__)

__all__ = ["FILE_FIELDS", "node_name", "render_task", "task_spec"]

#: the fields of a row's plan that name input files (each travels through the object store)
FILE_FIELDS = ("frames_path", "speaker", "motion", "coeffs", "audio", "transcript", "blend")


def node_name() -> str:
    try:
        import ray

        node = ray.get_runtime_context().get_node_id() if ray.is_initialized() else ""
    except ImportError:
        node = ""
    host = socket.gethostname()
    return f"{host}/{node[:12]}" if node else host


def task_spec(job: Job, settings) -> tuple[dict, list[Path]]:
    """What a row's task needs: a picklable spec (no driver path in it) and the input files
    whose bytes go with it, in the order the task receives them."""
    plan = job.plan
    files: list[Path] = []
    slots: dict[str, int] = {}
    for f in FILE_FIELDS:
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
    bare = replace(plan, **{f: None for f in FILE_FIELDS}, inputs=[])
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
            renderer = worker_renderer(gpu)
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
            res = render_row(plan, RowCache(speak, {}), spec["video"], target, name)
            video = target.read_bytes()
        except (LiptorchError, OSError) as exc:  # the row's reason, with the driver's paths
            text = exc_text(exc)
            for k, p in enumerate(local):
                text = text.replace(str(p), f"\x00{k}\x00")
            return {"status": "error", "error": text, "node": node_name()}
        res = replace(res, path=None, png_paths=[])
        return {"status": "ok", "video": video, "result": res, "gl_renderer": renderer,
                "node": node_name()}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
