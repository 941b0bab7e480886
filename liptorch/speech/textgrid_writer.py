"""Writing Praat TextGrids as the Montreal Forced Aligner writes them.

An alignment (``liptorch align``) or an articulography token's own alignment
(:mod:`liptorch.sources.ema`) becomes a TextGrid that every reader of MFA output reads: interval
tiers (``words``, ``phones``) in Praat's long text format, UTF-8 without a BOM, each tier covering
``[xmin, xmax]`` without gaps, silences as empty intervals. Stretches a tier does not name are
filled with empty intervals, so a caller lists only what was said.
"""
from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from ..io.outputs import write_bytes_atomic
from .errors import TranscriptError

# two boundaries closer than this (s) are one boundary: a tier never gets an interval this short
BOUNDARY_TOLERANCE_S = 1e-9


@dataclass(frozen=True)
class Interval:
    """One labelled stretch of a tier: ``start`` < ``end`` in seconds, ``label`` ("" = silence)."""

    start: float
    end: float
    label: str = ""


def _as_interval(item, tier: str, index: int) -> Interval:
    if isinstance(item, Interval):
        return item
    try:
        start, end, label = item
    except (TypeError, ValueError):
        raise TranscriptError(
            f"tiers[{tier!r}][{index}]: expected an Interval or (start, end, label), "
            f"got {item!r}") from None
    return Interval(float(start), float(end), str(label))


def _filled(tier: str, items: Sequence, xmin: float, xmax: float) -> list[Interval]:
    """The tier's intervals in order, gaps filled with silence; refuses overlaps and bad times."""
    out: list[Interval] = []
    at = xmin
    for i, item in enumerate(items):
        iv = _as_interval(item, tier, i)
        if not (math.isfinite(iv.start) and math.isfinite(iv.end)):
            raise TranscriptError(
                f"tiers[{tier!r}][{i}]: expected finite times, got {iv.start!r}..{iv.end!r}")
        if iv.end - iv.start <= BOUNDARY_TOLERANCE_S:
            raise TranscriptError(
                f"tiers[{tier!r}][{i}] {iv.label!r}: expected start < end, got "
                f"{iv.start!r}..{iv.end!r}")
        if iv.start < at - BOUNDARY_TOLERANCE_S or iv.end > xmax + BOUNDARY_TOLERANCE_S:
            raise TranscriptError(
                f"tiers[{tier!r}][{i}] {iv.label!r}: expected an interval inside "
                f"{at!r}..{xmax!r} after the one before, got {iv.start!r}..{iv.end!r}")
        if "\n" in iv.label or "\r" in iv.label:
            raise TranscriptError(
                f"tiers[{tier!r}][{i}]: expected a label on one line, got {iv.label!r}")
        start = at if iv.start - at <= BOUNDARY_TOLERANCE_S else iv.start
        if start > at:
            out.append(Interval(at, start, ""))
        end = min(iv.end, xmax)
        if out and out[-1].label == "" and iv.label == "" and out[-1].end == start:
            out[-1] = Interval(out[-1].start, end, "")  # two silences in a row are one
        else:
            out.append(Interval(start, end, iv.label))
        at = end
    if xmax - at > BOUNDARY_TOLERANCE_S:
        if out and out[-1].label == "":
            out[-1] = Interval(out[-1].start, xmax, "")
        else:
            out.append(Interval(at, xmax, ""))
    elif out:
        out[-1] = Interval(out[-1].start, xmax, out[-1].label)
    if not out:
        out.append(Interval(xmin, xmax, ""))
    return out


def _quoted(text: str) -> str:
    return '"' + text.replace('"', '""') + '"'


def textgrid_text(tiers: Mapping[str, Sequence], xmax: float, xmin: float = 0.0) -> str:
    """The long-format TextGrid of ``tiers`` (name -> intervals, in tier order) over [xmin, xmax].

    Intervals are :class:`Interval` s or ``(start, end, label)`` tuples in time order, without
    overlaps; the gaps between them and the ends become empty (silent) intervals.
    """
    if not (math.isfinite(xmin) and math.isfinite(xmax) and xmax > xmin):
        raise TranscriptError(f"xmax: expected a finite time after xmin={xmin!r}, got {xmax!r}")
    if not tiers:
        raise TranscriptError("tiers: expected at least one tier, got none")
    lines = ['File type = "ooTextFile"', 'Object class = "TextGrid"', "",
             f"xmin = {xmin!r}", f"xmax = {xmax!r}", "tiers? <exists>", f"size = {len(tiers)}",
             "item []:"]
    for n, (name, items) in enumerate(tiers.items(), start=1):
        filled = _filled(name, items, xmin, xmax)
        lines += [f"    item [{n}]:", '        class = "IntervalTier"',
                  f"        name = {_quoted(name)}", f"        xmin = {xmin!r}",
                  f"        xmax = {xmax!r}", f"        intervals: size = {len(filled)}"]
        for k, iv in enumerate(filled, start=1):
            lines += [f"        intervals [{k}]:", f"            xmin = {iv.start!r}",
                      f"            xmax = {iv.end!r}", f"            text = {_quoted(iv.label)}"]
    return "\n".join(lines) + "\n"


def write_textgrid(path: str | os.PathLike, tiers: Mapping[str, Sequence], xmax: float,
                   xmin: float = 0.0) -> None:
    """Write :func:`textgrid_text` to ``path`` (under a temporary name, renamed when complete)."""
    write_bytes_atomic(path, textgrid_text(tiers, xmax, xmin).encode("utf-8"))


__all__ = ["BOUNDARY_TOLERANCE_S", "Interval", "textgrid_text", "write_textgrid"]
