"""Reading input files the same way everywhere: one size cap checked before reading, one message
for a missing, unreadable or oversized file.

:func:`check_size` is the cap (a folder, a missing file or one larger than the limit: one line
naming it), :func:`read_bytes` reads at most that many bytes after it (a mesh, a contour file),
and :func:`read_text` decodes them (CSV sequences, manifests, indexes, contour files, viseme
tables): UTF-8 with or without a byte-order mark and UTF-16 / UTF-32 with a BOM (what
spreadsheet programs write as "Unicode text"); anything else is refused with one line.
"""
from __future__ import annotations

import codecs
import os
from pathlib import Path

from ..errors import FrameInputError, LiptorchError

__all__ = ["MAX_TEXT_BYTES", "check_size", "read_bytes", "read_text"]

#: Largest text input file (100 000 rows of 52 ARKit weights are about 40 MB).
MAX_TEXT_BYTES = 256 << 20

_BOMS = (  # longest first: the UTF-32 LE BOM starts with the UTF-16 LE one
    (codecs.BOM_UTF32_LE, "utf-32-le"), (codecs.BOM_UTF32_BE, "utf-32-be"),
    (codecs.BOM_UTF8, "utf-8"), (codecs.BOM_UTF16_LE, "utf-16-le"),
    (codecs.BOM_UTF16_BE, "utf-16-be"),
)


def _size_text(n: int) -> str:
    return f"{n / (1 << 20):.1f} MiB" if n >= 1 << 20 else f"{n} bytes"


def check_size(path: str | os.PathLike, label: str, error: type[LiptorchError] = FrameInputError,
               max_bytes: int = MAX_TEXT_BYTES, kind: str = "file") -> int:
    """The size of ``path`` in bytes when it is a readable file of at most ``max_bytes``; else one
    ``error`` line starting with ``label`` (``kind`` names what was expected, e.g. "mesh file")."""
    p = Path(path)
    try:
        if p.is_dir():
            raise error(f"{label}: expected a {kind}, got a directory")
        size = p.stat().st_size
    except FileNotFoundError:
        raise error(f"{label}: cannot be read (file not found)") from None
    except OSError as exc:
        raise error(f"{label}: cannot be read ({exc.strerror or type(exc).__name__})") from None
    if size > max_bytes:
        raise error(f"{label}: expected a {kind} of at most {_size_text(max_bytes)}, got "
                    f"{_size_text(size)}")
    return size


def read_bytes(path: str | os.PathLike, label: str, error: type[LiptorchError] = FrameInputError,
               max_bytes: int = MAX_TEXT_BYTES, kind: str = "file") -> bytes:
    """The bytes of ``path``, size-capped by :func:`check_size` (and never more than ``max_bytes``
    read, should the file grow meanwhile)."""
    check_size(path, label, error, max_bytes, kind)
    try:
        with open(path, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{label}: cannot be read ({exc.strerror or type(exc).__name__})") from None
    if len(raw) > max_bytes:
        raise error(f"{label}: expected a {kind} of at most {_size_text(max_bytes)}, got more")
    return raw


def read_text(path: str | os.PathLike, label: str,
              error: type[LiptorchError] = FrameInputError,
              max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The text of ``path`` (BOM removed), read by :func:`read_bytes`.  ``label`` starts every
    message (e.g. ``"coefficient file seq.csv"``); ``error`` is the error class raised."""
    raw = read_bytes(path, label, error, max_bytes, kind="text file")
    encoding = "utf-8"
    for bom, enc in _BOMS:
        if raw.startswith(bom):
            raw, encoding = raw[len(bom):], enc
            break
    try:
        text = raw.decode(encoding)
    except UnicodeDecodeError as exc:
        raise error(f"{label}: expected UTF-8 text (or UTF-16 with a byte-order mark), got "
                    f"undecodable bytes at offset {exc.start}") from None
    if "\x00" in text:
        raise error(f"{label}: expected text, got a NUL character at offset "
                    f"{text.index(chr(0))} (a binary file?)")
    return text
