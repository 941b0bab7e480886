"""Reading text input files (CSV sequences, manifests, indexes) the same way everywhere.

:func:`read_text` accepts UTF-8 with or without a byte-order mark and UTF-16 / UTF-32 with a
BOM (what spreadsheet programs write as "Unicode text"), refuses anything else with one line
naming the file, and caps the size (:data:`MAX_TEXT_BYTES`) before reading.
"""
from __future__ import annotations

import codecs
import os
from pathlib import Path

from ..errors import FrameInputError, LiptorchError

__all__ = ["MAX_TEXT_BYTES", "read_text"]

#: Largest text input file (100 000 rows of 52 ARKit weights are about 40 MB).
MAX_TEXT_BYTES = 256 << 20

_BOMS = (  # longest first: the UTF-32 LE BOM starts with the UTF-16 LE one
    (codecs.BOM_UTF32_LE, "utf-32-le"), (codecs.BOM_UTF32_BE, "utf-32-be"),
    (codecs.BOM_UTF8, "utf-8"), (codecs.BOM_UTF16_LE, "utf-16-le"),
    (codecs.BOM_UTF16_BE, "utf-16-be"),
)


def read_text(path: str | os.PathLike, label: str,
              error: type[LiptorchError] = FrameInputError,
              max_bytes: int = MAX_TEXT_BYTES) -> str:
    """The text of ``path`` (BOM removed).  ``label`` starts every message (e.g.
    ``"coefficient file seq.csv"``); ``error`` is the error class raised."""
    p = Path(path)
    try:
        if p.is_dir():
            raise error(f"{label}: expected a text file, got a directory")
        size = p.stat().st_size
        if size > max_bytes:
            raise error(f"{label}: {size} bytes, more than the limit of {max_bytes} bytes for a "
                        f"text file")
        with open(p, "rb") as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{label}: cannot be read ({exc.strerror or exc})") from None
    if len(raw) > max_bytes:
        raise error(f"{label}: more than the limit of {max_bytes} bytes for a text file")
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
