"""Viseme tables: the lip posture of every viseme class, as ICT weights or synthetic articulations.

Every class of :data:`~.phonesets.VISEMES` has a target posture.  For ICT speakers (and every
motion model with ICT expression modes) a target is a set of ICT/ARKit expression weights
(:data:`DEFAULT_TABLE`); for the built-in synthetic speaker, which has no expression modes, an
articulation of its own parameter set (:data:`SYNTH_TABLE`, :class:`liptorch.sources.synth.Articulation`).
Silence uses the ``rest`` target (the coarticulation keeps its own dominance for silence).

**The default ICT table** (:data:`DEFAULT_TABLE`; weights in [0, 1]; ``_L``/``_R`` pairs set
alike).  Chosen here on the ICT Face Model's blendshapes, by the visible lip posture each class
needs, and checked on the test fixture's identities 0, 3 and 4242
(``tests/test_speech_visemes.py`` pins the properties below):

=============  ==========================================================  ==================
class          weights                                                     what it does
=============  ==========================================================  ==================
bilabial       jawOpen 0.10, mouthClose 0.10, mouthPress 0.20              lips sealed
labiodental    jawOpen 0.08, mouthRollLower 0.60, mouthUpperUp 0.25        lower lip tucked
                                                                           under the upper
                                                                           incisors
rounded        jawOpen 0.08, mouthFunnel 0.30, mouthPucker 0.60            narrow, protruded
open           jawOpen 0.42                                                wide jaw opening
mid            jawOpen 0.20                                                half open
spread         jawOpen 0.08, mouthStretch 0.30, mouthSmile 0.30            wide, thin lips
dental         jawOpen 0.10, mouthUpperUp 0.10, mouthLowerDown 0.15        lips apart, teeth
                                                                           visible (tongue tip)
alveolar       jawOpen 0.12, mouthStretch 0.10                             slightly open
postalveolar   jawOpen 0.08, mouthFunnel 0.30, mouthPucker 0.15            slightly rounded and
                                                                           protruded (ʃ ʒ)
velar          jawOpen 0.15                                                open, lips neutral
rest           (none)                                                      the neutral face
=============  ==========================================================  ==================

Why these (numbers measured on the fixture's identities 0 and 3 with
:mod:`.measure`'s gap over the middle third of the mouth): ARKit defines ``mouthClose`` as
closing the lips against ``jawOpen`` (lips sealed when mouthClose ≈ jawOpen), so the bilabial is
a small jaw opening fully cancelled at the lips plus a little ``mouthPress`` for the compressed
lips of /p b m/: the inner contours overlap by 0.8 / 1.0 mm at the middle, which the contact
correction turns into a seal (0.2 / 0.4 mm without the press); identities whose rest mouth is
open keep a gap (4242, 1.75 mm open at rest: +0.44 mm), the residual the seal mechanism closes.
The labiodental rolls the lower lip in and lifts the upper lip a little, which puts the front
of the lower lip 4.6 / 5.2 mm behind the front of the upper incisors (at rest it is 4.6 / 3.9
mm in front of them).  Rounded vowels and /w/ narrow the mouth to 0.88 / 0.86 of the open
vowel's width (the acceptance asks ≤ 0.92) and protrude the lips ~10 mm; the open vowel opens
13 mm at the middle, the mid vowel 6.5 mm, the tongue consonants 4-5 mm.

**The synthetic table** (:data:`SYNTH_TABLE`, :class:`~liptorch.sources.synth.Articulation` fields;
``rest`` is the speaker's own scanned articulation): bilabial pressed lips (opening −1.2 mm, jaw
0: the /b/ of :func:`liptorch.sources.synth.syllable_track`), open = its /a/, rounded = its /u/, spread =
its /i/, mid = its /e/ with less opening; labiodental nearly closed with a lowered lip line
(the synthetic speaker has no teeth to tuck under); postalveolar slightly protruded and
narrowed; dental, alveolar and velar slightly open.

**User tables** (:func:`viseme_table`, :func:`load_viseme_table`; JSON)::

    {"format": "liptorch-visemes/1",                       (optional)
     "classes": {"rounded": {"jawOpen": 0.1, "mouthPucker": 0.7}},
     "phones": {"W": "rounded", "UW1": {"class": "rounded", "weights": {"mouthPucker": 0.9}},
                "tʃʼ": "postalveolar"},
     "synthetic": {"open": {"opening_mm": 12, "jaw_mm": 6}}}

A ``classes`` entry replaces that class's weights (it is not merged with the default); a
``phones`` entry maps a phone label (as written in the transcript) to a class, which also makes
an otherwise unknown symbol known, and may give the phone its own weights (its class still
decides its dominance and closure requests).  Refused with a one-line :class:`TranscriptError`:
an unknown key, class or expression name, a weight that is not a number in [0, 1], an
articulation outside its range.

The faces and motion-model coefficients of these targets: :mod:`.viseme_targets`.
"""
from __future__ import annotations

import json
import math
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

from .errors import TranscriptError
from .phonesets import CLASSES, VISEMES

TABLE_FORMAT = "liptorch-visemes/1"
#: largest viseme table file read
MAX_TABLE_BYTES = 1 << 20
#: the key of a phone's own target (a phone with its own ``weights`` in a user table)
PHONE_KEY_PREFIX = "phone:"


def _w(**weights: float) -> dict[str, float]:
    return dict(weights)


#: class -> ICT expression weights (a name without _L/_R sets both sides); see the module docstring.
DEFAULT_TABLE: dict[str, dict[str, float]] = {
    "bilabial": _w(jawOpen=0.10, mouthClose=0.10, mouthPress=0.20),
    "labiodental": _w(jawOpen=0.08, mouthRollLower=0.60, mouthUpperUp=0.25),
    "rounded": _w(jawOpen=0.08, mouthFunnel=0.30, mouthPucker=0.60),
    "open": _w(jawOpen=0.42),
    "mid": _w(jawOpen=0.20),
    "spread": _w(jawOpen=0.08, mouthStretch=0.30, mouthSmile=0.30),
    "dental": _w(jawOpen=0.10, mouthUpperUp=0.10, mouthLowerDown=0.15),
    "alveolar": _w(jawOpen=0.12, mouthStretch=0.10),
    "postalveolar": _w(jawOpen=0.08, mouthFunnel=0.30, mouthPucker=0.15),
    "velar": _w(jawOpen=0.15),
    "rest": _w(),
}

#: class -> synthetic speaker articulation (``liptorch.sources.synth.Articulation`` fields; missing = 0);
#: ``rest`` absent: the speaker's own articulation.
SYNTH_TABLE: dict[str, dict[str, float]] = {
    "bilabial": _w(opening_mm=-1.2, jaw_mm=0.0),
    "labiodental": _w(opening_mm=0.5, jaw_mm=1.5, spread=0.02),
    "rounded": _w(opening_mm=3.0, spread=-0.12, protrusion_mm=3.5, jaw_mm=1.0),
    "open": _w(opening_mm=11.0, jaw_mm=5.5),
    "mid": _w(opening_mm=6.0, spread=0.03, jaw_mm=3.0),
    "spread": _w(opening_mm=4.0, spread=0.12, jaw_mm=1.5),
    "dental": _w(opening_mm=3.5, jaw_mm=1.8),
    "alveolar": _w(opening_mm=3.0, spread=0.03, jaw_mm=1.5),
    "postalveolar": _w(opening_mm=3.0, spread=-0.06, protrusion_mm=2.0, jaw_mm=1.5),
    "velar": _w(opening_mm=4.5, jaw_mm=2.2),
}


# --------------------------------------------------------------------------- the table

@dataclass(frozen=True)
class PhoneEntry:
    """A user table's phone: its class and, optionally, its own ICT weights."""

    viseme: str
    weights: Mapping[str, float] | None = None


@dataclass(frozen=True)
class VisemeTable:
    """A complete table: ``classes`` ICT weights of every class of :data:`VISEMES`;
    ``phones`` user phone entries; ``synthetic`` articulations per class (``rest`` may be
    absent: the speaker's own); ``source`` names it in messages."""

    classes: Mapping[str, Mapping[str, float]]
    phones: Mapping[str, PhoneEntry] = field(default_factory=dict)
    synthetic: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    source: str = "<default viseme table>"

    def mapping(self) -> dict[str, str]:
        """``{phone label: class}`` of the user phones (for :func:`~.phonesets.visemes`)."""
        return {label: e.viseme for label, e in self.phones.items()}

    def target_keys(self) -> list[str]:
        """Every target: the classes of :data:`VISEMES`, then ``phone:<label>`` for each phone
        with its own weights."""
        return list(VISEMES) + [PHONE_KEY_PREFIX + label for label, e in self.phones.items()
                                if e.weights is not None]

    def weights(self, key: str) -> Mapping[str, float]:
        """The ICT weights of a target key."""
        if key.startswith(PHONE_KEY_PREFIX):
            return self.phones[key[len(PHONE_KEY_PREFIX):]].weights
        return self.classes[key]

    def key_of(self, label: str, viseme: str) -> str:
        """The target key of a phone ``label`` of class ``viseme`` (silence → ``rest``)."""
        for lab in (label, label.strip()):
            e = self.phones.get(lab)
            if e is not None and e.weights is not None:
                return PHONE_KEY_PREFIX + lab
        return viseme if viseme in VISEMES else "rest"


def _expression_names() -> tuple[str, ...]:
    from ..sources.ict import ICT_EXPRESSION_NAMES
    return ICT_EXPRESSION_NAMES


def _check_weights(weights, where: str, names: tuple[str, ...]) -> dict[str, float]:
    if not isinstance(weights, Mapping):
        raise TranscriptError(f"{where}: expected an object {{expression: weight}}, found "
                              f"{type(weights).__name__}")
    bases = {n[:-2] for n in names if n.endswith(("_L", "_R"))
             and f"{n[:-2]}_L" in names and f"{n[:-2]}_R" in names}
    out: dict[str, float] = {}
    set_by: dict[str, str] = {}
    for name, value in weights.items():
        if not isinstance(name, str) or (name not in names and name not in bases):
            raise TranscriptError(f"{where}: expected ICT expression names (e.g. jawOpen, "
                                  f"mouthClose, mouthSmile or mouthSmile_L), found {name!r}")
        if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                or not math.isfinite(float(value)) or not 0.0 <= float(value) <= 1.0:
            raise TranscriptError(f"{where}[{name!r}]: expected a weight in [0, 1], found "
                                  f"{value!r}")
        for single in ([f"{name}_L", f"{name}_R"] if name in bases else [name]):
            if single in set_by:
                raise TranscriptError(f"{where}: {single} is set twice, by {set_by[single]!r} "
                                      f"and {name!r}")
            set_by[single] = name
        out[name] = float(value)
    return out


def _check_articulation(values, where: str) -> dict[str, float]:
    from ..errors import ConfigError
    from ..sources.synth import ARTICULATION_NAMES, Articulation

    if not isinstance(values, Mapping):
        raise TranscriptError(f"{where}: expected an object {{articulation field: value}}, found "
                              f"{type(values).__name__}")
    for k in values:
        if k not in ARTICULATION_NAMES:
            raise TranscriptError(f"{where}: expected fields among {', '.join(ARTICULATION_NAMES)}"
                                  f", found {k!r}")
    try:
        Articulation(**values)
    except ConfigError as exc:
        raise TranscriptError(f"{where}: {exc}") from None
    return {k: float(v) for k, v in values.items()}


def _check_class(name, where: str, allowed=VISEMES) -> str:
    if not isinstance(name, str) or name not in allowed:
        raise TranscriptError(f"{where}: expected a class among {', '.join(allowed)}, found "
                              f"{name!r}")
    return name


def default_table() -> VisemeTable:
    """The default table (:data:`DEFAULT_TABLE`, :data:`SYNTH_TABLE`)."""
    return VisemeTable({k: dict(v) for k, v in DEFAULT_TABLE.items()}, {},
                       {k: dict(v) for k, v in SYNTH_TABLE.items()})


def viseme_table(doc: Mapping | None = None, source: str = "viseme table") -> VisemeTable:
    """The default table with a user document's overrides (see the module docstring); ``doc``
    None is the default table."""
    table = default_table()
    if doc is None:
        return table
    if not isinstance(doc, Mapping):
        raise TranscriptError(f"{source}: expected a JSON object, found {type(doc).__name__}")
    allowed = ("format", "classes", "phones", "synthetic")
    for k in doc:
        if k not in allowed:
            raise TranscriptError(f"{source}: expected keys among {', '.join(allowed)}, found "
                                  f"{k!r}")
    if "format" in doc and doc["format"] != TABLE_FORMAT:
        raise TranscriptError(f"{source}: format: expected {TABLE_FORMAT!r}, found "
                              f"{doc['format']!r}")
    names = _expression_names()
    classes = dict(table.classes)
    for cls, weights in _section(doc, "classes", source).items():
        _check_class(cls, f"{source}: classes")
        classes[cls] = _check_weights(weights, f"{source}: classes[{cls!r}]", names)
    phones: dict[str, PhoneEntry] = {}
    for label, entry in _section(doc, "phones", source).items():
        where = f"{source}: phones[{label!r}]"
        if not isinstance(label, str) or not label.strip():
            raise TranscriptError(f"{source}: phones: expected non-empty phone labels, found "
                                  f"{label!r}")
        if isinstance(entry, str):
            phones[label] = PhoneEntry(_check_class(entry, where, CLASSES))
            continue
        if not isinstance(entry, Mapping):
            raise TranscriptError(f"{where}: expected a class name or an object {{\"class\": "
                                  f"..., \"weights\": {{...}}}}, found {type(entry).__name__}")
        for k in entry:
            if k not in ("class", "weights"):
                raise TranscriptError(f"{where}: expected keys class, weights, found {k!r}")
        if "class" not in entry:
            raise TranscriptError(f"{where}: expected a \"class\" (it decides the phone's "
                                  f"dominance and closures), found none")
        cls = _check_class(entry["class"], f"{where}: class", CLASSES)
        weights = None if "weights" not in entry else _check_weights(
            entry["weights"], f"{where}: weights", names)
        phones[label] = PhoneEntry(cls, weights)
    synthetic = dict(table.synthetic)
    for cls, values in _section(doc, "synthetic", source).items():
        _check_class(cls, f"{source}: synthetic")
        synthetic[cls] = _check_articulation(values, f"{source}: synthetic[{cls!r}]")
    return VisemeTable(classes, phones, synthetic, source)


def _section(doc: Mapping, key: str, source: str) -> Mapping:
    value = doc.get(key, {})
    if not isinstance(value, Mapping):
        raise TranscriptError(f"{source}: {key}: expected an object, found "
                              f"{type(value).__name__}")
    return value


def load_viseme_table(path: str | os.PathLike) -> VisemeTable:
    """Read a JSON viseme table (UTF-8, with or without a BOM; at most 1 MiB)."""
    from ..io.text import read_text

    p = Path(path)
    text = read_text(p, f"viseme table {p}", TranscriptError, MAX_TABLE_BYTES)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise TranscriptError(f"viseme table {p}: line {exc.lineno} column {exc.colno}: "
                              f"{exc.msg}") from None
    return viseme_table(doc, f"viseme table {p}")


def as_table(table) -> VisemeTable:
    """``table`` as a :class:`VisemeTable`: None → the default, a mapping → its overrides, a
    path → :func:`load_viseme_table`."""
    if table is None or isinstance(table, VisemeTable):
        return table or default_table()
    if isinstance(table, Mapping):
        return viseme_table(table)
    if isinstance(table, (str, os.PathLike)):
        return load_viseme_table(table)
    raise TranscriptError(f"table: expected None, a VisemeTable, a mapping or a JSON path, found "
                          f"{type(table).__name__}")


__all__ = ["DEFAULT_TABLE", "MAX_TABLE_BYTES", "PHONE_KEY_PREFIX", "PhoneEntry", "SYNTH_TABLE", "TABLE_FORMAT", "VisemeTable", "as_table", "default_table", "load_viseme_table", "viseme_table"]
