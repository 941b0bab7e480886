"""Output paths: checked before any work starts, and temporaries that never look finished.

* :func:`check_output` is called by every command for every output (``-o``, ``--report``,
  ``--png-dir``) before it reads or computes anything: a directory where a file is expected (or
  a file where a folder is), a wrong suffix, a parent that is a file, a folder that is not
  writable or a file name too long for its temporary is a one-line :class:`OutputError`, so a
  run never finishes its main output and then fails on the second one.
* :func:`locked_temp` makes the temporary of an output written by name by another library
  (PyAV's MP4 muxer, a PNG folder): ``.NAME.tmp-<random>`` beside the target, without the
  target's suffix (a ``glob('*.mp4')`` never picks it up), holding an exclusive ``flock`` for
  as long as this process writes it.
* :func:`remove_stale` deletes the temporaries ``.NAME.tmp-*`` of a target that no live process
  holds: those of earlier runs that were killed (SIGKILL leaves no chance to clean up).
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import glob
import logging
import os
import secrets
import shutil
from pathlib import Path
from typing import Iterator, Sequence

from .errors import ConfigError

log = logging.getLogger(__name__)

__all__ = ["OutputError", "MAX_NAME_BYTES", "check_output", "locked_temp", "remove_stale"]

#: Longest output file name (bytes): its temporary ``.NAME.tmp-xxxxxxxx.part`` must still fit
#: the 255-byte limit of common file systems.
MAX_NAME_BYTES = 200


class OutputError(ConfigError):
    """An output path cannot be written."""


def check_output(path, what: str, *, suffixes: Sequence[str] | None = None,
                 kind: str = "file") -> Path:
    """Check that ``path`` can be written as a ``kind`` ("file" or "dir") output named
    ``what`` (e.g. ``"-o/--output"``); returns it as a Path.  Creates nothing."""
    if path is None or str(path).strip() == "":
        raise OutputError(f"{what}: expected a path, got {path!r}")
    p = Path(path)
    name_len = len(os.fsencode(p.name))
    if name_len > MAX_NAME_BYTES:
        raise OutputError(f"{what}: expected a file name of at most {MAX_NAME_BYTES} bytes, got "
                          f"{name_len} bytes ({p.name[:40]}...)")
    try:
        if kind == "file":
            if p.is_dir():
                raise OutputError(f"{what}: expected a file name, got the directory {p}")
            if p.exists() and not p.is_file():
                raise OutputError(f"{what}: expected a regular file, got {p}")
            if suffixes and p.suffix.lower() not in suffixes:
                raise OutputError(f"{what}: expected a {' or '.join(suffixes)} file name, got "
                                  f"{p.name!r}")
            folder = p.parent
        else:
            if p.exists() and not p.is_dir():
                raise OutputError(f"{what}: expected a folder, got the file {p}")
            folder = p
        anc = folder if str(folder) else Path(".")
        while not anc.exists():
            if anc.is_symlink():
                raise OutputError(f"{what}: {anc} is a broken symbolic link")
            if anc.parent == anc:
                break
            anc = anc.parent
        if not anc.is_dir():
            raise OutputError(f"{what}: {anc} is not a folder (writing {p})")
        if not os.access(anc, os.W_OK | os.X_OK):
            raise OutputError(f"{what}: the folder {anc} is not writable (writing {p})")
    except OSError as exc:
        raise OutputError(f"{what}: cannot write {p} ({exc.strerror or exc})") from None
    return p


def _temp_glob(target: Path) -> str:
    return str(target.parent / (glob.escape(f".{target.name}.tmp-") + "*"))


def remove_stale(target: str | os.PathLike) -> list[Path]:
    """Remove the temporaries ``.NAME.tmp-*`` of ``target`` that no live process holds
    (their ``flock`` can be taken); returns what was removed."""
    target = Path(target)
    removed = []
    for name in glob.glob(_temp_glob(target)):
        p = Path(name)
        try:
            fd = os.open(p, os.O_RDONLY)
        except OSError:
            continue
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                    continue  # a live writer holds it
                raise
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                p.unlink(missing_ok=True)
            removed.append(p)
        except OSError as exc:
            log.debug("could not remove stale temporary %s: %s", p, exc)
        finally:
            os.close(fd)
    if removed:
        log.info("removed %d stale temporaries of %s from earlier runs", len(removed), target)
    return removed


@contextlib.contextmanager
def locked_temp(target: str | os.PathLike, directory: bool = False) -> Iterator[Path]:
    """Create ``.NAME.tmp-<random>`` (a file, or a folder with ``directory``) beside ``target``,
    locked for this process, after removing stale ones; yields it.  The caller renames it onto
    the target when complete; whatever is still there on exit (an error, a signal) is removed.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(target)
    tmp = target.parent / f".{target.name}.tmp-{secrets.token_hex(4)}"
    if directory:
        os.mkdir(tmp)
        fd = os.open(tmp, os.O_RDONLY)
    else:
        fd = os.open(tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        yield tmp
    finally:
        try:
            if tmp.is_dir() and not tmp.is_symlink():
                shutil.rmtree(tmp, ignore_errors=True)
            elif tmp.exists() or tmp.is_symlink():
                tmp.unlink()
        finally:
            os.close(fd)
