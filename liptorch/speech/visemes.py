"""Viseme targets: a lip posture per viseme class, as a face and as motion-model coefficients.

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

Shapes: C targets, V vertices, P components, E expression modes.
"""
from __future__ import annotations

import json
import logging
import math
import numbers
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping

import numpy as np
import torch

from .errors import TranscriptError
from .phonesets import CLASSES, VISEMES

log = logging.getLogger(__name__)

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


# --------------------------------------------------------------------------- faces

def _resolve(weights: Mapping[str, float], names: list[str], where: str) -> np.ndarray:
    """``(E,) float64`` weights in ``names`` order (pairs expanded)."""
    index = {n: i for i, n in enumerate(names)}
    vec = np.zeros(len(names))
    for name, value in weights.items():
        singles = [name] if name in index else [f"{name}_L", f"{name}_R"]
        for s in singles:
            if s not in index:
                raise TranscriptError(f"{where}: expected expression names of the model "
                                      f"({', '.join(names)}), found {name!r}")
            vec[index[s]] = float(value)
    return vec


def expression_weights(table, names, keys=None) -> tuple[list[str], np.ndarray]:
    """``(keys, weights (C, E) float64)``: the ICT weights of each target key in the expression
    order ``names`` (a model's ``expression_names``); ``keys`` None: every target."""
    table = as_table(table)
    names = [str(n) for n in names]
    keys = table.target_keys() if keys is None else list(keys)
    rows = [_resolve(table.weights(k), names, f"{table.source}: {k}") for k in keys]
    return keys, np.stack(rows) if rows else np.zeros((0, len(names)))


def ict_target_faces(source, table=None) -> dict[str, np.ndarray]:
    """``{key: (V, 3) float64}`` mm target faces ``neutral + weights @ expression_modes`` of an
    object with ICT ``neutral (V, 3)``, ``expression_modes (E, V, 3)`` (mm) and
    ``expression_names``: a :class:`~liptorch.motion.pca.MotionModel` fitted to ICT postures, or an
    ICT :class:`~liptorch.io.postureset.PostureSet`."""
    if getattr(source, "expression_modes", None) is None or getattr(source, "neutral", None) \
            is None:
        raise TranscriptError("motion model: expected ICT expression modes (neutral, "
                              "expression_modes) for ICT viseme targets, found none; for the "
                              "synthetic speaker pass params= (its SpeakerParams)")
    neutral = _np(source.neutral)
    modes = _np(source.expression_modes)
    keys, w = expression_weights(table, source.expression_names)
    faces = neutral[None] + (w @ modes.reshape(len(modes), -1)).reshape(len(keys), -1, 3)
    return dict(zip(keys, faces))


def viseme_faces_ict(model, identity_weights=None, table=None) -> dict[str, np.ndarray]:
    """``{key: (V, 3) float64}`` mm: the targets posed on an ICT identity.

    ``model``: a :class:`~liptorch.sources.ict.ICTModel`; ``identity_weights``: (I,) or None (the
    neutral identity), as for ``ICTModel.face``.  The faces equal those of ``ict_postures``'
    posing of the same weights."""
    keys, w = expression_weights(table, model.expression_names)
    faces = model.faces_from_weights(w, identity_weights) if len(keys) else np.zeros(
        (0, model.n_vertices, 3))
    return dict(zip(keys, np.asarray(faces, dtype=np.float64)))


def synth_articulations(params, table=None) -> dict:
    """``{class: Articulation}`` of the synthetic speaker ``params`` (a
    :class:`~liptorch.sources.synth.SpeakerParams`); ``rest`` without an entry is its own articulation."""
    from ..sources.synth import Articulation, SpeakerParams

    if not isinstance(params, SpeakerParams):
        raise TranscriptError(f"params: expected a synthetic SpeakerParams, found "
                              f"{type(params).__name__}")
    table = as_table(table)
    out = {}
    for cls in VISEMES:
        values = table.synthetic.get(cls)
        out[cls] = Articulation.from_params(params) if values is None else Articulation(**values)
    return out


def viseme_faces_synth(params, table=None) -> dict[str, np.ndarray]:
    """``{class: (V, 3) float64}`` mm faces of the synthetic speaker ``params`` in each class's
    articulation (:data:`SYNTH_TABLE`, user ``synthetic`` overrides).  Phones with their own ICT
    weights use their class's articulation here."""
    from ..sources.synth import articulation_faces

    arts = synth_articulations(params, table)
    faces = articulation_faces(params, list(arts.values()))
    return {k: f.astype(np.float64) for k, f in zip(arts, faces)}


def _np(x) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().double().numpy()
    return np.asarray(x, dtype=np.float64)


# --------------------------------------------------------------------------- projection

@dataclass(frozen=True)
class VisemeCoefficients:
    """The targets projected onto a motion model.

    ``keys``: C target keys; ``coeffs (C, P)`` float64 least-squares coefficients (on the motion
    model's device); ``error_max_mm`` / ``error_mean_mm`` (C,) float64: the distance of the
    reconstructed lip-contour vertices (the four contour paths) from the target's, max and mean;
    ``error_rms_mm`` (C,): its RMS over the contour vertices, each vertex once (as the motion
    file's ``viseme_error_mm``); ``in_postures``: the keys that were postures of the motion
    model (its ``viseme_error_mm``).
    """

    keys: list[str]
    coeffs: torch.Tensor
    error_max_mm: np.ndarray
    error_mean_mm: np.ndarray
    error_rms_mm: np.ndarray | None = None
    in_postures: frozenset = frozenset()

    def row(self, key: str) -> int:
        return self.keys.index(key)

    def report(self) -> dict[str, dict[str, float]]:
        """``{key: {"max_mm", "mean_mm", "rms_mm", "in_postures"}}``: the projection error of
        each viseme, and whether the motion model was fitted with it among its postures."""
        rms = self.error_rms_mm if self.error_rms_mm is not None else [math.nan] * len(self.keys)
        return {k: {"max_mm": float(a), "mean_mm": float(b), "rms_mm": float(r),
                    "in_postures": k in self.in_postures}
                for k, a, b, r in zip(self.keys, self.error_max_mm, self.error_mean_mm, rms)}


def viseme_coefficients(motion, faces: Mapping[str, np.ndarray]) -> VisemeCoefficients:
    """Project target faces ``{key: (V, 3) mm}`` onto ``motion`` (a
    :class:`~liptorch.motion.pca.MotionModel`): ``coeffs (C, P)`` and the contour error per key."""
    keys = list(faces)
    if not keys:
        raise TranscriptError("faces: expected at least one target face, found none")
    V = motion.n_vertices
    arrs = []
    for k in keys:
        a = _np(faces[k])
        if a.shape != (V, 3):
            raise TranscriptError(f"faces[{k!r}]: expected shape ({V}, 3) like the motion "
                                  f"model's mean, found {a.shape}")
        if not np.isfinite(a).all():
            raise TranscriptError(f"faces[{k!r}]: expected finite coordinates, found NaN or inf")
        arrs.append(a)
    device = motion.mean.device
    f = torch.as_tensor(np.stack(arrs), dtype=torch.float64, device=device)
    coeffs = motion.project(f)
    rec = motion.contours_from_coeffs(coeffs)
    err = torch.cat([(rec[p] - f[:, idx.to(device)]).norm(dim=-1)
                     for p, idx in motion.paths.items()], dim=1)
    order = torch.cat([idx for idx in motion.paths.values()]).cpu().numpy()
    once = torch.from_numpy(np.unique(order, return_index=True)[1]).to(device)
    rms = err[:, once].square().mean(dim=1).sqrt()
    fitted = {n[len("viseme:"):] for n in getattr(motion, "viseme_error_mm", {})}
    return VisemeCoefficients(keys, coeffs, err.max(dim=1).values.cpu().numpy(),
                              err.mean(dim=1).cpu().numpy(), rms.cpu().numpy(),
                              frozenset(k for k in keys if k in fitted))


def target_faces(motion, table=None, params=None) -> dict[str, np.ndarray]:
    """The target faces for ``motion``: the synthetic speaker's (``params`` given), else ICT
    targets from the motion model's own neutral and expression modes."""
    if params is not None:
        return viseme_faces_synth(params, table)
    return ict_target_faces(motion, table)


def motion_viseme_coefficients(motion, table=None, params=None) -> VisemeCoefficients:
    """:func:`viseme_coefficients` of :func:`target_faces`."""
    return viseme_coefficients(motion, target_faces(motion, table, params))


# --------------------------------------------------------------------------- extra postures

@dataclass(frozen=True)
class VisemePostures:
    """Viseme targets as extra postures: ``names`` (C,) (``viseme:<key>``), ``verts (C, V, 3)``
    float32 mm, ``expr_weights (C, E)`` float32 (ICT: expression weights in the posture set's
    order; synthetic: the articulations in ``ARTICULATION_NAMES`` order)."""

    names: list[str]
    verts: np.ndarray
    expr_weights: np.ndarray


def viseme_postures(source, table=None, params=None) -> VisemePostures:
    """The viseme targets of a posture set's speaker (every key of the table except ``rest``,
    which is the neutral/own posture, usually posture 0 already).

    ``source``: an ICT :class:`~liptorch.io.postureset.PostureSet` (its own ``neutral`` and
    ``expression_modes``), or anything with them; with ``params`` (synthetic
    :class:`~liptorch.sources.synth.SpeakerParams`) the synthetic speaker's targets.
    """
    table = as_table(table)
    if params is not None:
        arts = synth_articulations(params, table)
        faces = viseme_faces_synth(params, table)
        keys = [k for k in faces if k != "rest"]
        verts = np.stack([faces[k] for k in keys]).astype(np.float32)
        weights = np.stack([arts[k].as_array() for k in keys]).astype(np.float32)
    else:
        faces = ict_target_faces(source, table)
        keys = [k for k in faces if k != "rest"]
        verts = np.stack([faces[k] for k in keys]).astype(np.float32)
        weights = expression_weights(table, source.expression_names, keys)[1].astype(np.float32)
    return VisemePostures([f"viseme:{k}" for k in keys], verts, weights)


def append_visemes(postures, visemes: VisemePostures, weight: float = 1.0):
    """A copy of ``postures`` (a :class:`~liptorch.io.postureset.PostureSet`) with the viseme
    postures appended (``verts``, and ``expr_weights`` when it has a column per weight), named
    (``posture_names``: ``""`` for the postures already there unless they had names) and of PCA
    weight ``weight`` (``posture_weights``; the others keep theirs, 1 if they had none)."""
    from ..io.postureset import MAX_POSTURE_WEIGHT

    n = postures.n_postures
    if visemes.verts.shape[1:] != postures.verts.shape[1:]:
        raise TranscriptError(f"visemes: expected postures of shape {postures.verts.shape[1:]} "
                              f"like the posture set's, found {visemes.verts.shape[1:]}")
    if isinstance(weight, bool) or not isinstance(weight, numbers.Real) \
            or not 0.0 < float(weight) <= MAX_POSTURE_WEIGHT:
        raise TranscriptError(f"weight: expected a viseme posture weight in (0, "
                              f"{MAX_POSTURE_WEIGHT:g}], found {weight!r}")
    clash = sorted(set(visemes.names) & set(postures.names))
    if clash:
        raise TranscriptError(f"visemes: expected postures not in the set yet, found "
                              f"{', '.join(clash)} there already")
    ew = postures.expr_weights
    if ew.shape[1] == visemes.expr_weights.shape[1]:
        ew = np.concatenate([ew, visemes.expr_weights.astype(ew.dtype)])
    else:
        ew = np.concatenate([ew, np.zeros((len(visemes.names), ew.shape[1]), ew.dtype)])
    weights = np.concatenate([postures.weights, np.full(len(visemes.names), float(weight))])
    log.info("posture set: %d viseme postures of weight %g appended to %d", len(visemes.names),
             float(weight), n)
    return replace(postures, verts=np.concatenate([postures.verts,
                                                   visemes.verts.astype(postures.verts.dtype)]),
                   expr_weights=ew, posture_names=postures.names + list(visemes.names),
                   posture_weights=weights)


__all__ = ["DEFAULT_TABLE", "PhoneEntry", "SYNTH_TABLE", "TABLE_FORMAT", "VisemeCoefficients",
           "VisemePostures", "VisemeTable", "append_visemes", "as_table", "default_table",
           "expression_weights", "ict_target_faces", "load_viseme_table",
           "motion_viseme_coefficients", "synth_articulations", "target_faces",
           "viseme_coefficients", "viseme_faces_ict", "viseme_faces_synth", "viseme_postures",
           "viseme_table"]
