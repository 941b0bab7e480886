"""Safe reading of ``.npz`` archives, and the generic array validators of liptorch's npz formats.

:func:`open_npz` never unpickles and checks what an archive *declares* before anything is
inflated or allocated:

* the file must be a zip archive of ``.npy`` members, stored or deflated (what
  :func:`numpy.savez` / :func:`numpy.savez_compressed` write), at most :data:`MAX_MEMBERS`;
* each member's ``.npy`` header (dtype, shape) is read first (a few hundred bytes): object
  arrays (pickles) are refused, and the bytes the header's shape needs must equal the member's
  declared uncompressed size (a header claiming 10^11 elements in a small file is refused);
* the declared uncompressed sizes together must not exceed ``max_bytes`` (default
  :data:`MAX_TOTAL_BYTES`, 4 GiB), and a deflated member larger than
  :data:`BOMB_MIN_BYTES` must not inflate by more than :data:`MAX_RATIO` (a zip bomb);
* truncated, CRC-bad or random-byte files (``BadZipFile``, ``EOFError``, ``ValueError``,
  ``OSError``, ``zlib.error``) are reported as one line naming the file.

Every error is one line of the ``error`` class given (default
:class:`~liptorch.errors.FrameInputError`), naming the file and, where it applies, the array.
"""
from __future__ import annotations

import os
import zipfile
import zlib
from pathlib import Path
from typing import Iterator, Mapping

import numpy as np

from ..errors import FrameInputError, LiptorchError

__all__ = [
    "MAX_TOTAL_BYTES", "MAX_MEMBERS", "MAX_RATIO", "BOMB_MIN_BYTES", "READ_ERRORS",
    "SafeNpz", "open_npz", "load_npz",
    "check_array", "check_index_range", "check_format", "check_keys", "shape_text",
]

#: Cap on the summed declared (uncompressed) size of an archive's arrays.
MAX_TOTAL_BYTES = 4 << 30
#: Cap on the number of members of an archive.
MAX_MEMBERS = 1024
#: Largest inflation ratio (uncompressed / compressed) of a deflated member above BOMB_MIN_BYTES.
MAX_RATIO = 200.0
BOMB_MIN_BYTES = 16 << 20
#: What reading a broken archive can raise.
READ_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, ValueError, OSError,
               zlib.error, NotImplementedError, KeyError)
_MAX_HEADER = 10000  # numpy's own default limit of an .npy header


def _gib(n: int) -> str:
    return f"{n / (1 << 30):.3g} GiB" if n >= 1 << 30 else f"{n / (1 << 20):.3g} MiB"


class SafeNpz(Mapping):
    """A read-only mapping ``key -> np.ndarray`` over a checked npz archive (see the module).

    ``files`` lists the keys (member names without ``.npy``); ``dtype(key)`` and ``shape(key)``
    give what the header declares without reading the data; ``data[key]`` reads one array.
    Use as a context manager (or call :meth:`close`).
    """

    def __init__(self, path: Path, zf: zipfile.ZipFile, members: dict, label: str, error):
        self.path, self._zf, self._members, self._label, self._error = path, zf, members, label, error
        self.files = list(members)

    # Mapping protocol
    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._members:
            raise KeyError(key)
        info, dtype, shape, _ = self._members[key]
        try:
            with self._zf.open(info) as f:
                arr = np.lib.format.read_array(f, allow_pickle=False,
                                               max_header_size=_MAX_HEADER)
                f.read()  # drain to the end: the CRC is checked there
        except READ_ERRORS as exc:
            raise self._error(f"{self._label}: array {key} could not be read "
                              f"({type(exc).__name__}: {exc})") from None
        if arr.shape != shape or arr.dtype != dtype:
            raise self._error(f"{self._label}: array {key} is not what its header declares")
        return arr

    def __iter__(self) -> Iterator[str]:
        return iter(self.files)

    def __len__(self) -> int:
        return len(self.files)

    def __contains__(self, key) -> bool:
        return key in self._members

    def dtype(self, key: str) -> np.dtype:
        return self._members[key][1]

    def shape(self, key: str) -> tuple:
        return self._members[key][2]

    def nbytes(self, key: str) -> int:
        return self._members[key][3]

    def close(self) -> None:
        self._zf.close()

    def __enter__(self) -> "SafeNpz":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _read_header(f, label: str, key: str, error):
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_1_0(f, max_header_size=_MAX_HEADER)
    elif version == (2, 0):
        shape, fortran, dtype = np.lib.format.read_array_header_2_0(f, max_header_size=_MAX_HEADER)
    else:
        raise error(f"{label}: array {key} has .npy format version {version}, expected 1.0 or 2.0")
    return shape, dtype


def open_npz(path: str | os.PathLike, what: str = "npz", *, max_bytes: int = MAX_TOTAL_BYTES,
             error: type[LiptorchError] = FrameInputError) -> SafeNpz:
    """Open and check an npz archive (module docstring); returns a :class:`SafeNpz`.

    ``what`` names the file in messages (``"motion"`` → ``motion file PATH: ...``);
    ``max_bytes`` caps the summed declared size of its arrays; ``error`` is the error class.
    """
    path = Path(path)
    label = f"{what} file {path}"
    if not path.exists():
        raise error(f"{label}: not found")
    if not path.is_file():
        raise error(f"{label}: expected a file, got a directory" if path.is_dir()
                    else f"{label}: expected a regular file")
    try:
        zf = zipfile.ZipFile(path)
    except READ_ERRORS as exc:
        raise error(f"{label}: not a readable npz archive ({type(exc).__name__}: {exc})") from None
    try:
        members = _check_members(zf, label, max_bytes, error)
    except BaseException:
        zf.close()
        raise
    return SafeNpz(path, zf, members, label, error)


def _check_members(zf: zipfile.ZipFile, label: str, max_bytes: int, error) -> dict:
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise error(f"{label}: expected at most {MAX_MEMBERS} arrays, got {len(infos)} members")
    total = sum(i.file_size for i in infos)
    if total > max_bytes:
        raise error(f"{label}: its arrays declare {_gib(total)} uncompressed, more than the "
                    f"limit of {_gib(max_bytes)}")
    members = {}
    for info in infos:
        name = info.filename
        if info.is_dir():
            continue
        if not name.endswith(".npy"):
            raise error(f"{label}: expected only .npy members, got {name!r}")
        key = name[:-4]
        if key in members:
            raise error(f"{label}: array {key} appears twice")
        if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
            raise error(f"{label}: array {key}: expected stored or deflated data, got zip "
                        f"compression method {info.compress_type}")
        if (info.compress_type == zipfile.ZIP_DEFLATED and info.file_size > BOMB_MIN_BYTES
                and info.file_size > MAX_RATIO * max(info.compress_size, 1)):
            raise error(f"{label}: array {key} would inflate {info.compress_size} bytes to "
                        f"{info.file_size} (ratio > {MAX_RATIO:g}): refused as a zip bomb")
        try:
            with zf.open(info) as f:
                shape, dtype = _read_header(f, label, key, error)
                offset = f.tell()
        except READ_ERRORS as exc:
            raise error(f"{label}: array {key}: unreadable .npy header "
                        f"({type(exc).__name__}: {exc})") from None
        if dtype.hasobject:
            raise error(f"{label}: array {key} has dtype {dtype} (Python objects, i.e. pickles), "
                        f"which is refused")
        count = 1
        for s in shape:
            count *= int(s)
        need = count * dtype.itemsize
        if need > max_bytes:
            raise error(f"{label}: array {key} declares shape {shape} of {dtype} "
                        f"({_gib(need)}), more than the limit of {_gib(max_bytes)}")
        if offset + need != info.file_size:
            raise error(f"{label}: array {key} declares shape {shape} of {dtype} ({need} bytes) "
                        f"but holds {info.file_size - offset} bytes (truncated or corrupt)")
        members[key] = (info, dtype, tuple(int(s) for s in shape), need)
    return members


def load_npz(path: str | os.PathLike, what: str = "npz", *, max_bytes: int = MAX_TOTAL_BYTES,
             error: type[LiptorchError] = FrameInputError) -> dict[str, np.ndarray]:
    """All arrays of a checked npz archive as a dict (:func:`open_npz`)."""
    with open_npz(path, what, max_bytes=max_bytes, error=error) as data:
        return {k: data[k] for k in data.files}


# --------------------------------------------------------------------------------------------
# generic validators of npz contents
# --------------------------------------------------------------------------------------------

def shape_text(shape) -> str:
    parts = ["*" if s is None else str(s) for s in shape]
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def check_array(source: str, name: str, arr, shape: tuple, kind: str = "float",
                finite: bool = True, error: type[LiptorchError] = FrameInputError) -> np.ndarray:
    """Check ``arr`` against ``shape`` (None = any size) and ``kind`` ("float", "int", "str",
    "bool"); "float" accepts integers and booleans are accepted only as "bool".

    Raises a one-line ``error`` naming ``source`` and ``name``.
    """
    a = np.asarray(arr)
    if a.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, a.shape)):
        raise error(f"{source}: {name} must have shape {shape_text(shape)}, got {a.shape}")
    is_int = np.issubdtype(a.dtype, np.integer)
    ok = {"float": np.issubdtype(a.dtype, np.floating) or is_int,
          "int": is_int,
          "str": np.issubdtype(a.dtype, np.str_),
          "bool": a.dtype == np.bool_}[kind]
    if not ok:
        raise error(f"{source}: {name} must have {kind} dtype, got {a.dtype}")
    if kind == "float" and finite and a.size and not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise error(f"{source}: {name} must be finite, got {a[tuple(bad)]} at "
                    f"index {tuple(int(i) for i in bad)}")
    return a


def check_index_range(source: str, name: str, idx: np.ndarray, n: int,
                      error: type[LiptorchError] = FrameInputError) -> None:
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise error(f"{source}: {name} must index vertices 0..{n - 1}, "
                    f"got {int(idx.min())}..{int(idx.max())}")


def check_format(source: str, data: Mapping, expected: str,
                 error: type[LiptorchError] = FrameInputError) -> None:
    if "format" not in data:
        raise error(f"{source}: format must be {expected!r}, got no format key")
    fmt = np.asarray(data["format"])
    got = str(fmt) if fmt.ndim == 0 else repr(fmt.tolist())
    if got != expected:
        raise error(f"{source}: format must be {expected!r}, got {got[:80]!r}")


def check_keys(source: str, files, required,
               error: type[LiptorchError] = FrameInputError) -> None:
    missing = [k for k in required if k not in files]
    if missing:
        raise error(f"{source}: missing keys {missing}, found {sorted(files)}")
