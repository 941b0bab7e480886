"""The Praat TextGrid tokenizer and structure parser (long and short text formats)."""
from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass

from .errors import TranscriptError

log = logging.getLogger(__name__)

__all__ = ["TextGridInterval", "TextGridTier", "parse_textgrid_structure"]


# --------------------------------------------------------------------------- Praat tokenizer

_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


_WORD = re.compile(r"[A-Za-z_][A-Za-z_0-9]*")


# a line inside a quoted text that looks like a field of either format: the quote was not closed
_FIELD_LINE = re.compile(
    r"\n[ \t]*(?:(?:xmin|xmax|text|name|class|number|mark|size)[ \t]*=|(?:intervals|points|item)"
    r"[ \t]*\[|[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?[ \t]*\r?(?:\n|$))")


_NONFINITE = {"nan": math.nan, "inf": math.inf, "infinity": math.inf}


@dataclass(frozen=True)
class _Tok:
    kind: str  # "str" | "num" | "flag" | "bad" (a non-finite or undefined number) | "word"
    value: object
    line: int
    text: str


def _tokenize(text: str, name: str) -> list[_Tok]:
    toks: list[_Tok] = []
    i, n, line = 0, len(text), 1
    while i < n:
        ch = text[i]
        if ch == "\n":
            line += 1
            i += 1
        elif ch.isspace():
            i += 1
        elif ch == '"':
            start_line, j, parts = line, i + 1, []
            while True:
                k = text.find('"', j)
                if k < 0:
                    raise TranscriptError(
                        f"{name}: line {start_line}: unclosed quote: the text that starts here "
                        f"has no closing '\"' before the end of the file")
                parts.append(text[j:k])
                if k + 1 < n and text[k + 1] == '"':  # "" is an escaped quote
                    parts.append('"')
                    j = k + 2
                    continue
                break
            value = "".join(parts)
            field = _FIELD_LINE.search(value)
            if field:
                raise TranscriptError(
                    f"{name}: line {start_line}: unclosed quote: the text that starts here runs "
                    f"on to line {start_line + value.count(chr(10), 0, field.start() + 1)}, "
                    f"which looks like a field ({field.group().strip()!r})")
            line += text.count("\n", i, k + 1)
            toks.append(_Tok("str", value, start_line, text[i:k + 1]))
            i = k + 1
        elif ch == "!":  # Praat comment to the end of the line
            k = text.find("\n", i)
            i = n if k < 0 else k
        elif ch == "[":  # item [1]:, intervals [2]: (indices are not values)
            k = text.find("]", i)
            nl = text.find("\n", i)
            i = i + 1 if k < 0 or (0 <= nl < k) else k + 1
        elif ch == "<":
            k = text.find(">", i)
            nl = text.find("\n", i)
            if k < 0 or (0 <= nl < k):
                i += 1
                continue
            toks.append(_Tok("flag", text[i + 1:k], line, text[i:k + 1]))
            i = k + 1
        elif text.startswith("--undefined--", i):
            toks.append(_Tok("bad", math.nan, line, "--undefined--"))
            i += len("--undefined--")
        else:
            m = _NUMBER.match(text, i)
            if m and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
                toks.append(_Tok("num", float(m.group()), line, m.group()))
                i = m.end()
                continue
            sign = ch if ch in "+-" else ""
            w = _WORD.match(text, i + len(sign))
            if w:
                word = w.group()
                if word.casefold() in _NONFINITE:
                    v = _NONFINITE[word.casefold()]
                    toks.append(_Tok("bad", -v if sign == "-" else v, line, sign + word))
                elif _is_value_word(text, i, w.end()):
                    toks.append(_Tok("word", word, line, word))
                i = w.end()
            else:
                i += 1
    return toks


def _is_value_word(text: str, start: int, end: int) -> bool:
    """An unquoted word where a value stands (``xmax = abc``, or alone on its line), as
    opposed to a key (``xmin =``, ``tiers?``, ``item [``, ``File type``)."""
    before = text[text.rfind("\n", 0, start) + 1:start].rstrip(" \t")
    if before.endswith("="):
        return True
    nl = text.find("\n", end)
    after = text[end:len(text) if nl < 0 else nl].strip()
    return before == "" and after == ""


class _Cursor:
    def __init__(self, toks: list[_Tok], name: str):
        self.toks, self.name, self.i = toks, name, 0

    def _next(self, what: str) -> _Tok:
        if self.i >= len(self.toks):
            after = self.toks[-1].line if self.toks else 1
            raise TranscriptError(
                f"{self.name}: truncated: expected {what} after line {after}, found the end of "
                f"the file")
        tok = self.toks[self.i]
        self.i += 1
        return tok

    def string(self, what: str) -> _Tok:
        tok = self._next(what)
        if tok.kind != "str":
            raise TranscriptError(
                f"{self.name}: line {tok.line}: expected {what} (a quoted text), found "
                f"{tok.text!r}")
        return tok

    def number(self, what: str) -> _Tok:
        tok = self._next(what)
        if tok.kind == "bad":
            raise TranscriptError(
                f"{self.name}: line {tok.line}: expected {what} to be a finite number, found "
                f"{tok.text!r}")
        if tok.kind != "num":
            raise TranscriptError(
                f"{self.name}: line {tok.line}: expected {what} (a number), found {tok.text!r}")
        return tok

    def time(self, what: str) -> tuple[float, int]:
        tok = self.number(what)
        if tok.value < 0:
            raise TranscriptError(
                f"{self.name}: line {tok.line}: expected {what} ≥ 0 s, found {tok.text}")
        return float(tok.value) + 0.0, tok.line  # + 0.0: -0 (seen in files) becomes 0

    def count(self, what: str) -> tuple[int, int]:
        tok = self.number(what)
        if tok.value != int(tok.value) or tok.value < 0:
            raise TranscriptError(
                f"{self.name}: line {tok.line}: expected {what} (a whole number ≥ 0), found "
                f"{tok.text!r}")
        return int(tok.value), tok.line

    def flag(self, what: str) -> _Tok:
        tok = self._next(what)
        if tok.kind != "flag":
            raise TranscriptError(
                f"{self.name}: line {tok.line}: expected {what} (<exists> or <absent>), found "
                f"{tok.text!r}")
        return tok


@dataclass
class TextGridInterval:
    """One interval of an interval tier as written: times (s), label, and its line in the file."""

    start: float
    end: float
    label: str
    line: int


@dataclass
class TextGridTier:
    """One tier as written: class (``IntervalTier``/``TextTier``), name, extent (s), the line it
    starts on, and its intervals (empty for a point tier)."""

    cls: str
    name: str
    xmin: float
    xmax: float
    line: int
    intervals: list[TextGridInterval]


def parse_textgrid_structure(text: str, name: str) -> tuple[float, float, list[TextGridTier]]:
    """A TextGrid's (xmin, xmax, tiers) from its text (long or short text format), without
    checking what the tiers mean (a JSON or chronological file is refused); a malformed file is a
    TranscriptError naming ``name`` and the line."""
    head = text.lstrip()[:200]
    if head.startswith("{"):
        raise TranscriptError(f"{name}: expected a Praat text TextGrid, found JSON; save it from "
                              f"Praat as a text file")
    if "chronological" in head.split("\n", 1)[0]:
        raise TranscriptError(f"{name}: expected a long or short text TextGrid, found a Praat "
                              f"chronological TextGrid; save it as a text file")
    cur = _Cursor(_tokenize(text, name), name)
    ftype = cur.string('File type = "ooTextFile"')
    if ftype.value not in ("ooTextFile", "ooTextFile short"):  # the latter: old short files
        raise TranscriptError(f"{name}: line {ftype.line}: expected File type \"ooTextFile\", "
                              f"found {ftype.value!r}")
    oclass = cur.string('Object class = "TextGrid"')
    if oclass.value != "TextGrid":
        raise TranscriptError(f"{name}: line {oclass.line}: expected Object class \"TextGrid\", "
                              f"found {oclass.value!r}")
    xmin, _ = cur.time("the TextGrid's xmin")
    xmax, xline = cur.time("the TextGrid's xmax")
    if not xmax > xmin:
        raise TranscriptError(f"{name}: line {xline}: expected the TextGrid's xmax > xmin = "
                              f"{xmin:g} s, found {xmax:g} s")
    exists = cur.flag("tiers? <exists>")
    tiers: list[TextGridTier] = []
    if exists.value == "absent":
        return xmin, xmax, tiers
    if exists.value != "exists":
        raise TranscriptError(f"{name}: line {exists.line}: expected <exists> or <absent>, found "
                              f"{exists.text!r}")
    ntiers, _ = cur.count("the number of tiers")
    for t in range(ntiers):
        cls = cur.string(f"the class of tier {t + 1} of {ntiers}")
        if cls.value not in ("IntervalTier", "TextTier"):
            raise TranscriptError(f"{name}: line {cls.line}: expected tier class \"IntervalTier\" "
                                  f"or \"TextTier\", found {cls.value!r}")
        tname = cur.string(f"the name of tier {t + 1}")
        txmin, _ = cur.time(f"xmin of tier {tname.value!r}")
        txmax, txline = cur.time(f"xmax of tier {tname.value!r}")
        if not txmax > txmin:
            raise TranscriptError(f"{name}: line {txline}: expected tier {tname.value!r}'s xmax > "
                                  f"xmin = {txmin:g} s, found {txmax:g} s")
        size, _ = cur.count(f"the number of entries of tier {tname.value!r}")
        intervals: list[TextGridInterval] = []
        for k in range(size):
            where = f"{'interval' if cls.value == 'IntervalTier' else 'point'} {k + 1} of " \
                    f"{size} of tier {tname.value!r}"
            if cls.value == "IntervalTier":
                s, sline = cur.time(f"xmin of {where}")
                e, eline = cur.time(f"xmax of {where}")
                label = cur.string(f"the text of {where}")
                if e < s:
                    raise TranscriptError(f"{name}: line {eline}: {where}: expected xmax ≥ xmin "
                                          f"= {s:g} s, found xmax = {e:g} s")
                intervals.append(TextGridInterval(s, e, str(label.value).strip(), sline))
            else:
                cur.time(f"the time of {where}")
                cur.string(f"the mark of {where}")
        tiers.append(TextGridTier(cls.value, str(tname.value), txmin, txmax, cls.line, intervals))
    if cur.i < len(cur.toks):
        extra = cur.toks[cur.i]
        log.warning("%s: line %d: ignoring what follows the %d tiers the file declares",
                    name, extra.line, ntiers)
    return xmin, xmax, tiers
