"""Output files: checked before any work starts, written to a temporary name and renamed when complete.

Every command checks its output paths first (:func:`check_output_file`, :func:`check_output_dir`),
so that a directory where a file is expected, an unwritable folder, a name too long for the file
system or a wrong suffix is a one-line :class:`OutputPathError` before anything is computed or
written.  Files are then written through :func:`atomic_path`:

- the writer gets a path with the target's own name inside a fresh hidden folder beside the target
  (``.liptorch.tmp-<pid>-<random>/lips.ply``), so writers that pick a format by extension still
  work, while ``glob("*.ply")`` of the output folder never sees an unfinished file;
- on success the file is renamed onto the target (atomic on one file system) and the folder removed;
  on any exception both are removed and an existing target is left untouched;
- writers that append a suffix themselves (``np.savez`` adds ``.npz`` to a name without it) are
  handled: the file they actually wrote is the one renamed onto the target;
- a run that was killed (SIGKILL, power loss) leaves its hidden folder behind; the next run that
  writes into the same folder removes such folders whose process is gone, and the old-style
  ``.NAME.tmp-xxxxxxxx.SUFFIX`` temporaries of earlier versions, when they predate this process.
"""
from __future__ import annotations

import contextlib
import errno
import logging
import os
import re
import shutil
import tempfile
import time
from pathlib import Path
from typing import Iterable, Iterator

from ..errors import ConfigError

log = logging.getLogger(__name__)

TMP_PREFIX = ".liptorch.tmp-"
_TMP_DIR_RE = re.compile(r"^\.liptorch\.tmp-(\d+)-[A-Za-z0-9_]+$")
_OLD_TMP_RE = re.compile(r"^\..+\.tmp-[A-Za-z0-9_]{8}(\.[^.]*)?$")  # mkstemp temporaries of earlier versions
_PROCESS_START = time.time()
_swept: set[Path] = set()


class OutputPathError(ConfigError):
    """An output path cannot be written (a folder, unwritable, too long, a wrong suffix)."""


class Terminated(BaseException):
    """SIGTERM arrived (the CLI's handler raises it): unwinds like KeyboardInterrupt."""


_signalled: int | None = None


def note_signal(signum: int | None) -> None:
    """Record that SIGINT/SIGTERM arrived (None: clear).  Once recorded, no :func:`atomic_path`
    completes: a library that swallows the KeyboardInterrupt/Terminated the handler raised (a bare
    ``except:`` around an optional import) cannot make an interrupted run look finished."""
    global _signalled
    _signalled = signum


def signalled() -> int | None:
    return _signalled


def raise_if_signalled() -> None:
    import signal

    if _signalled is not None:
        raise KeyboardInterrupt if _signalled == signal.SIGINT else Terminated(_signalled)


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def name_max(folder: Path) -> int:
    """The longest file name (bytes) the file system of ``folder`` takes (255 when it does not say)."""
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _existing_ancestor(path: Path, arg: str) -> Path:
    """The nearest existing ancestor of ``path``; every existing one on the way must be a folder.

    ``a/../b`` is walked as the OS will create it: ``a`` first (so a file ``b`` is found)."""
    p = Path(os.path.normpath(path)) if ".." in path.parts else path
    while True:
        p = p.parent
        try:
            p.stat()
        except FileNotFoundError:
            if p == p.parent:
                raise OutputPathError(f"{arg}: expected a path in an existing file system, got {path}") from None
            continue
        except NotADirectoryError:
            continue  # a file further up; reported when the walk reaches it
        except OSError as exc:
            raise OutputPathError(f"{arg}: cannot use {path}: {p}: {_reason(exc)}") from None
        if not os.path.isdir(p):
            raise OutputPathError(f"{arg}: expected {p} to be a folder, got an existing file (in {path})")
        return p


def _probe_writable(folder: Path, path: Path, arg: str) -> None:
    """Create and remove a temporary folder in ``folder``: the only check that root, read-only
    file systems and ACLs all answer truthfully."""
    with signals_deferred():  # SIGINT/SIGTERM between the two would leak the probe folder
        try:
            probe = tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{os.getpid()}-", dir=folder)
        except OSError as exc:
            raise OutputPathError(f"{arg}: expected a writable folder for {path}, got {folder} "
                                  f"({_reason(exc)})") from None
        os.rmdir(probe)


def _check_names(path: Path, arg: str) -> None:
    limit = name_max(_nearest_dir(path))
    for part in path.parts:
        if len(os.fsencode(part)) > limit:
            raise OutputPathError(f"{arg}: expected file and folder names of at most {limit} bytes, "
                                  f"got one of {len(os.fsencode(part))} bytes in {str(path)[:80]}...")
    if "\x00" in str(path):
        raise OutputPathError(f"{arg}: expected a path without NUL characters, got {path!r}")


def _nearest_dir(path: Path) -> Path:
    p = path.parent
    while not p.is_dir() and p != p.parent:
        p = p.parent
    return p


def check_output_file(path: str | os.PathLike, *, arg: str = "-o",
                      suffixes: Iterable[str] | None = None) -> Path:
    """Check that ``path`` can be written as a file, before any work is done; return it as a Path.

    Refused (one-line :class:`OutputPathError` naming ``arg``): an empty path, a suffix other than
    ``suffixes`` (case-insensitive; None: any), an existing folder, a name longer than the file
    system allows, a parent that is a file, and a folder that cannot be written.  Nothing is created.
    """
    text = os.fspath(path)
    if not str(text).strip():
        raise OutputPathError(f"{arg}: expected a file path, got an empty string")
    p = Path(text)
    _check_names(p, arg)
    if p.name in ("", ".", ".."):
        raise OutputPathError(f"{arg}: expected a file path, got {text!r}")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except NotADirectoryError:
        st = None  # a file further up, reported below
    except OSError as exc:
        raise OutputPathError(f"{arg}: cannot use {p}: {_reason(exc)}") from None
    if st is not None and os.path.isdir(p):
        raise OutputPathError(f"{arg}: expected a file path, got an existing folder {p}")
    if suffixes is not None:
        allowed = tuple(s.lower() for s in suffixes)
        if p.suffix.lower() not in allowed:
            raise OutputPathError(f"{arg}: expected a file name ending in {' or '.join(allowed)}, "
                                  f"got {p.name!r}")
    folder = _existing_ancestor(p, arg)
    _probe_writable(folder, p, arg)
    return p


def check_output_dir(path: str | os.PathLike, *, arg: str = "-o") -> Path:
    """Check that ``path`` is, or can be created as, a writable folder; return it as a Path.

    Refused like :func:`check_output_file`: an existing file, a file among its parents, a name too
    long, an unwritable folder.  Nothing is created.
    """
    text = os.fspath(path)
    if not str(text).strip():
        raise OutputPathError(f"{arg}: expected a folder path, got an empty string")
    p = Path(text)
    _check_names(p, arg)
    try:
        os.stat(p)
        exists = True
    except (FileNotFoundError, NotADirectoryError):
        exists = False
    except OSError as exc:
        raise OutputPathError(f"{arg}: cannot use {p}: {_reason(exc)}") from None
    if exists:
        if not os.path.isdir(p):
            raise OutputPathError(f"{arg}: expected a folder, got an existing file {p}")
        _probe_writable(p, p, arg)
    else:
        _probe_writable(_existing_ancestor(p, arg), p, arg)
    return p


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def sweep_stale(folder: str | os.PathLike) -> list[Path]:
    """Remove temporaries of killed runs in ``folder``; return what was removed.

    A ``.liptorch.tmp-<pid>-*`` folder is stale when it predates this process and its process is
    gone; an old-style ``.NAME.tmp-xxxxxxxx.SUFFIX`` file when it predates this process.
    """
    removed = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        try:
            m = _TMP_DIR_RE.match(e.name)
            if m:
                if (e.is_dir(follow_symlinks=False) and e.stat(follow_symlinks=False).st_mtime < _PROCESS_START
                        and not _pid_alive(int(m.group(1)))):
                    shutil.rmtree(e.path, ignore_errors=True)
                    removed.append(Path(e.path))
            elif _OLD_TMP_RE.match(e.name) and e.is_file(follow_symlinks=False):
                if e.stat(follow_symlinks=False).st_mtime < _PROCESS_START:
                    os.unlink(e.path)
                    removed.append(Path(e.path))
        except OSError:
            continue  # another process's business, or gone already
    if removed:
        log.info("removed %d temporaries of earlier, interrupted runs in %s", len(removed), folder)
    return removed


def _written(tmp: Path) -> Path:
    """The file the writer produced for ``tmp`` (``np.savez`` may have appended ``.npz``)."""
    try:
        alt = tmp.with_name(tmp.name + ".npz")
        if alt.is_file() and (not tmp.exists() or (tmp.is_file() and tmp.stat().st_size == 0)):
            return alt
    except OSError:  # a name at the file system's limit has no room for ".npz": nothing was appended
        pass
    return tmp


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path with the target's name in a hidden folder beside it; rename it onto
    ``path`` when the block completes.

    On any exception (KeyboardInterrupt included) the temporary is removed and an existing target
    is left untouched.  A block that wrote nothing is an error (the target is not created).
    OSErrors of creating, writing and renaming become one-line :class:`OutputPathError`.
    """
    path = Path(path)
    created = []  # folders this write creates: removed again if it fails
    p = path.parent
    while not p.exists() and p != p.parent:
        created.append(p)
        p = p.parent
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _remove_empty(created)
        raise OutputPathError(f"{path}: cannot create its folder {path.parent} ({_reason(exc)})") from None
    ok = False
    parent = path.parent.resolve()
    if parent not in _swept:
        _swept.add(parent)
        sweep_stale(parent)
    tmp_dir = None
    try:
        with signals_deferred():  # a signal between mkdtemp and the assignment would leak the folder
            try:
                tmp_dir = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{os.getpid()}-", dir=path.parent))
            except OSError as exc:
                raise OutputPathError(f"{path}: cannot write in {path.parent} ({_reason(exc)})") from None
        tmp_path = tmp_dir / path.name
        try:
            yield tmp_path
        except OSError as exc:
            if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM,
                             errno.EISDIR, errno.ENAMETOOLONG, errno.EFBIG):
                raise OutputPathError(f"{path}: could not write ({_reason(exc)})") from None
            raise
        raise_if_signalled()
        done = _written(tmp_path)
        if not done.is_file():
            raise OutputPathError(f"{path}: the writer produced no file")
        if _group is not None:  # renamed with the others when the group completes
            _group.append((done, path, tmp_dir, created))
            tmp_dir = None
        else:
            _replace(done, path)
        ok = True
    finally:
        with signals_deferred():  # not cut short half-way by SIGINT/SIGTERM
            if tmp_dir is not None:
                shutil.rmtree(tmp_dir, ignore_errors=True)
            if not ok:
                _remove_empty(created)


def _replace(done: Path, path: Path) -> None:
    """Rename the finished temporary onto the output (one-line OutputPathError on failure)."""
    try:
        os.replace(done, path)
    except OSError as exc:
        raise OutputPathError(f"{path}: could not replace it ({_reason(exc)})") from None


_group: list | None = None


@contextlib.contextmanager
def output_folder(path: str | os.PathLike) -> Iterator[Path]:
    """An output folder, and a transaction (:func:`output_group`) for the files written into it:
    if the block fails, the files are not written and the folder (with any parents) is removed
    again when this call created it (and it is empty)."""
    path = Path(path)
    created = []
    p = path
    while not p.exists() and p != p.parent:
        created.append(p)
        p = p.parent
    ok = False
    try:
        with output_group():
            yield path
        ok = True
    finally:
        if not ok:
            _remove_empty(created)


@contextlib.contextmanager
def output_group() -> Iterator[None]:
    """Make the :func:`atomic_path` writes inside the block one transaction: each file stays in its
    temporary until the block completes, then all are renamed onto their targets; if the block
    fails (an error, a signal) none is.  For commands that write several files (``synth``,
    ``ict``, ``fit``): an error in the last one must not leave the first ones written.  Files
    written inside cannot be read back inside (they are not there yet).  Nested groups join the
    outer one."""
    global _group
    if _group is not None:
        yield
        return
    _group = pending = []
    ok = False
    try:
        yield
        raise_if_signalled()
        with signals_deferred():
            for done, path, _, _ in pending:
                _replace(done, path)
        ok = True
    finally:
        _group = None
        with signals_deferred():
            for _, _, tmp_dir, created in reversed(pending):
                shutil.rmtree(tmp_dir, ignore_errors=True)
                if not ok:
                    _remove_empty(created)


def _remove_empty(folders: list[Path]) -> None:
    for f in folders:  # innermost first
        try:
            f.rmdir()
        except OSError:
            break


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Block SIGINT/SIGTERM in this thread for the block; one that arrives is delivered after it."""
    import signal

    mask = {signal.SIGINT, signal.SIGTERM}
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, mask)
    except (AttributeError, OSError, ValueError):  # no pthread_sigmask on this platform
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
