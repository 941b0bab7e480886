"""Field checks shared by the settings dataclasses' ``__post_init__``.

Each check raises a one-line :class:`~liptorch.errors.ConfigError` naming the field, what was
expected and what was found, and returns the value normalised (``int`` / ``float`` / ``tuple``),
so a setting read back from a file (numpy scalars, lists) compares and hashes like a default.
Booleans are not numbers here, NaN and inf are refused, counts must be integers.
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Iterable

from .errors import ConfigError


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _range_text(lo, hi, lo_open: bool, hi_open: bool) -> str:
    if hi is None:
        return f"{'>' if lo_open else '≥'} {_fmt(lo)}"
    if lo is None:
        return f"{'<' if hi_open else '≤'} {_fmt(hi)}"
    return f"in {'(' if lo_open else '['}{_fmt(lo)}, {_fmt(hi)}{')' if hi_open else ']'}"


def check_int(name: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """An integer (not a bool, not a float) within [lo, hi]."""
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if ok:
        v = int(value)
        ok = (lo is None or v >= lo) and (hi is None or v <= hi)
    if not ok:
        raise ConfigError(f"{name}: expected an integer {_range_text(lo, hi, False, False)}, got {value!r}")
    return v


def check_float(name: str, value, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                hi_open: bool = False, unit: str = "") -> float:
    """A finite real number (not a bool) within the range (open or closed at either end)."""
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    if ok:
        v = float(value)
        ok = math.isfinite(v) and (lo is None or (v > lo if lo_open else v >= lo)) \
            and (hi is None or (v < hi if hi_open else v <= hi))
    if not ok:
        what = "a finite number" + (f" of {unit}" if unit else "")
        raise ConfigError(f"{name}: expected {what} {_range_text(lo, hi, lo_open, hi_open)}, got {value!r}")
    return v


def check_optional_float(name: str, value, lo: float | None = None, hi: float | None = None, **kw) -> float | None:
    return None if value is None else check_float(name, value, lo, hi, **kw)


def check_bool(name: str, value) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{name}: expected True or False, got {value!r}")
    return value


def check_choice(name: str, value, choices: Iterable[str]) -> str:
    choices = tuple(choices)
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(f"{name}: expected one of {', '.join(choices)}, got {value!r}")
    return value


def check_floats(name: str, value, n: int, lo: float | None = None, hi: float | None = None, *,
                 lo_open: bool = False, hi_open: bool = False) -> tuple[float, ...]:
    """``n`` finite numbers, each within the range, as a tuple."""
    bad = isinstance(value, (str, bytes)) or not isinstance(value, Iterable)
    if not bad:
        items = list(value)
        bad = len(items) != n
    if bad:
        raise ConfigError(f"{name}: expected {n} numbers, got {value!r}")
    try:
        return tuple(check_float(name, v, lo, hi, lo_open=lo_open, hi_open=hi_open) for v in items)
    except ConfigError:
        raise ConfigError(f"{name}: expected {n} finite numbers, each {_range_text(lo, hi, lo_open, hi_open)}, "
                          f"got {value!r}") from None
