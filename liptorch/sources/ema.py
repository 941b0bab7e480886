"""Articulography in: a talker's lip sensors (electromagnetic articulography, EMA) and their alignment.

Two inputs (:func:`read_ema` picks by suffix):

**MVIEW ``.mat``** (the Haskins IEEE rate-comparison layout, as a public EMA viewer ships its
examples; read with ``scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)``): one
struct array (any name; the first non-``__`` variable) with one element per channel, each with
``NAME``, ``SRATE`` and ``SIGNAL``:

* ``AUDIO``: ``SIGNAL (N,)`` at ``SRATE`` Hz (44 100 in the database; float in [−1, 1] or
  integer PCM), with ``SENTENCE`` (text), ``WORDS`` and ``PHONES`` (each element ``LABEL`` and
  ``OFFS`` = [start, end] s: a forced alignment in ARPAbet with stress digits, ``sp`` = silence);
* sensor channels (``TR TB TT UL LL ML JAW JAWL`` in the database): ``SIGNAL (T, 6)`` = x, y, z
  mm and two orientation angles at ``SRATE`` Hz (100).  Only x, y, z are kept.

**CSV of sensor tracks** (a talker from any other system), UTF-8, comma separated, ``#`` lines
are comments, one header row, then one row per sample:

=================  ========================================================================
column             meaning
=================  ========================================================================
``time_s``         the sample's time, s (first column; strictly increasing, uniform: every
                   step within 1 % of the median step, which gives the sampling rate)
``<NAME>_x``,      sensor NAME's position, mm (any sensors, any order; ``UL`` and ``LL`` are
``_y``, ``_z``     needed for the lip aperture); an empty cell or ``NaN`` is a dropout
=================  ========================================================================

A CSV carries no alignment and no audio: give the talker's TextGrid beside it (``liptorch
kinematics --textgrid``).

**Dropouts.**  Sensors drop out (NaN samples) when a coil leaves the field or its wire moves.
A run of NaN samples of at most ``max_dropout_s`` (default :data:`MAX_DROPOUT_S` = 50 ms, 5
samples at 100 Hz: shorter than any lip closure or opening movement, Löfqvist & Gracco 1997
measure 100–200 ms movements, so a straight line across it loses no gesture) is filled by
linear interpolation between its neighbours (held at the ends of the recording); a longer run
in a ``required`` sensor is refused with a one-line :class:`ArticulographyError` naming the
sensor, where the run starts and how long it is.  Longer runs in other sensors stay NaN.

Lip aperture (:meth:`EMAToken.aperture_mm`): ``|UL − LL|`` over x, y, z.  It stays well above 0
when the lips touch: the sensors sit on the lips' outer surface (vermilion border).

Shapes: T sensor samples, N audio samples.
"""
from __future__ import annotations

import csv
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LiptorchError

log = logging.getLogger(__name__)

#: the longest NaN run (s) filled by interpolation; longer ones are refused in required sensors
MAX_DROPOUT_S = 0.05
#: the sensors the lip aperture needs
LIP_SENSORS = ("UL", "LL")
#: phone/word labels that are silence (written as empty intervals)
SILENCE_LABELS = frozenset({"", "sp", "sil", "spn", "<sil>", "pau"})
#: largest file read
MAX_FILE_BYTES = 512 << 20
#: CSV: uniform sampling tolerance (fraction of the median step)
UNIFORM_TOLERANCE = 0.01


class ArticulographyError(LiptorchError, ValueError):
    """An articulography file is unusable (missing channel, long dropout, bad layout)."""


@dataclass(frozen=True)
class Segment:
    """One aligned stretch: ``label`` (as in the file; ``""`` for silence), ``start_s`` < ``end_s``."""

    label: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class EMASettings:
    """``max_dropout_s``: the longest NaN run interpolated; ``required``: the sensors that must be
    present and whole (longer dropouts refused)."""

    max_dropout_s: float = MAX_DROPOUT_S
    required: tuple[str, ...] = LIP_SENSORS

    def __post_init__(self):
        v = self.max_dropout_s
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0:
            raise ArticulographyError(f"EMASettings.max_dropout_s: expected a number of seconds "
                                      f"≥ 0, found {v!r}")
        if not all(isinstance(s, str) and s for s in self.required):
            raise ArticulographyError(f"EMASettings.required: expected sensor names, found "
                                      f"{self.required!r}")


@dataclass(frozen=True)
class EMAToken:
    """One token: ``sensors {name: (T, 3) float64 mm}`` at ``rate`` Hz (sample k at k / rate),
    ``audio (N,) float32`` in [−1, 1] at ``audio_rate`` Hz (None for a CSV), ``sentence``,
    ``words`` and ``phones`` (:class:`Segment`; empty for a CSV), ``interpolated {name: samples
    filled}``, ``source`` (the file)."""

    sensors: dict[str, np.ndarray]
    rate: float
    audio: np.ndarray | None = None
    audio_rate: int | None = None
    sentence: str = ""
    words: tuple[Segment, ...] = ()
    phones: tuple[Segment, ...] = ()
    interpolated: dict[str, int] = field(default_factory=dict)
    source: str = "<ema>"

    @property
    def n_samples(self) -> int:
        return len(next(iter(self.sensors.values())))

    @property
    def time(self) -> np.ndarray:
        """(T,) float64 s."""
        return np.arange(self.n_samples) / self.rate

    @property
    def duration_s(self) -> float:
        """The longest of the sensor tracks, the audio and the alignment."""
        ends = [self.n_samples / self.rate]
        if self.audio is not None:
            ends.append(len(self.audio) / self.audio_rate)
        ends += [s.end_s for s in self.phones + self.words]
        return float(max(ends))

    def sensor(self, name: str) -> np.ndarray:
        if name not in self.sensors:
            raise ArticulographyError(f"{self.source}: expected a sensor channel {name!r}, found "
                                      f"{', '.join(self.sensors) or 'none'}")
        return self.sensors[name]

    def aperture_mm(self) -> np.ndarray:
        """(T,) the lip aperture |UL − LL|, mm."""
        return np.linalg.norm(self.sensor("UL") - self.sensor("LL"), axis=1)

    def tiers(self) -> dict[str, list[tuple[float, float, str]]]:
        """``{"words": [...], "phones": [...]}`` of ``(start, end, label)`` without the
        silences (a TextGrid writer fills them as empty intervals)."""
        return {name: [(s.start_s, s.end_s, s.label) for s in segs if s.label]
                for name, segs in (("words", self.words), ("phones", self.phones))}

    def write_wav(self, path: str | os.PathLike) -> Path:
        """The audio as a 16-bit PCM WAV, written atomically."""
        from ..io.wav import write_wav

        if self.audio is None:
            raise ArticulographyError(f"{self.source}: expected an AUDIO channel to write a WAV, "
                                      f"found none")
        return write_wav(path, self.audio, int(self.audio_rate))


# --------------------------------------------------------------------------- dropouts

def nan_runs(bad: np.ndarray) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of the runs of True in ``bad (T,)``."""
    d = np.diff(np.concatenate([[0], bad.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def repair_dropouts(xyz: np.ndarray, name: str, rate: float, max_dropout_s: float,
                    required: bool, source: str) -> tuple[np.ndarray, int]:
    """``(xyz (T, 3) with short NaN runs filled, samples filled)``; a sample is a dropout when
    any coordinate is NaN.  A run longer than ``max_dropout_s`` is refused when ``required``,
    else left NaN."""
    out = np.array(xyz, dtype=np.float64)
    bad = ~np.isfinite(out).all(axis=1)
    if not bad.any():
        return out, 0
    if bad.all():
        if required:
            raise ArticulographyError(f"{source}: sensor {name}: expected positions, found NaN "
                                      f"in all {len(out)} samples")
        return out, 0
    longest = int(math.floor(max_dropout_s * rate + 1e-9))
    good = np.flatnonzero(~bad)
    filled = 0
    for a, b in nan_runs(bad):
        if b - a > longest:
            if required:
                raise ArticulographyError(
                    f"{source}: sensor {name}: a dropout of {b - a} samples ({(b - a) / rate:.3f}"
                    f" s) from {a / rate:.3f} s, longer than the {max_dropout_s:g} s "
                    f"interpolated (max_dropout_s)")
            log.warning("%s: sensor %s: %d-sample dropout from %.3f s left as NaN", source,
                        name, b - a, a / rate)
            continue
        k = np.arange(a, b)
        for c in range(3):
            out[k, c] = np.interp(k, good, out[good, c])
        filled += b - a
    if filled:
        log.info("%s: sensor %s: %d dropout samples interpolated", source, name, filled)
    return out, filled


def _finish(raw: dict[str, np.ndarray], rate: float, settings: EMASettings, source: str,
            **rest) -> EMAToken:
    missing = [s for s in settings.required if s not in raw]
    if missing:
        raise ArticulographyError(f"{source}: expected sensor channels {', '.join(missing)}, "
                                  f"found {', '.join(raw) or 'none'}")
    sensors, filled = {}, {}
    for name, xyz in raw.items():
        sensors[name], n = repair_dropouts(xyz, name, rate, settings.max_dropout_s,
                                           name in settings.required, source)
        if n:
            filled[name] = n
    return EMAToken(sensors, float(rate), interpolated=filled, source=source, **rest)


# --------------------------------------------------------------------------- MVIEW .mat

def _segments(items, what: str, source: str) -> tuple[Segment, ...]:
    out = []
    if items is None:
        return ()
    for i, it in enumerate(np.atleast_1d(items)):
        try:
            label = str(it.LABEL).strip()
            start, end = (float(v) for v in np.asarray(it.OFFS, dtype=np.float64).reshape(2))
        except (AttributeError, TypeError, ValueError):
            raise ArticulographyError(f"{source}: AUDIO.{what}[{i}]: expected LABEL and OFFS "
                                      f"[start, end], found {it!r}"[:300]) from None
        if not (math.isfinite(start) and math.isfinite(end) and 0 <= start < end):
            raise ArticulographyError(f"{source}: AUDIO.{what}[{i}] {label!r}: expected 0 ≤ "
                                      f"start < end, found [{start}, {end}]")
        out.append(Segment("" if label.lower() in SILENCE_LABELS else label, start, end))
    return tuple(out)


def _audio(ch, source: str) -> tuple[np.ndarray, int]:
    x = np.asarray(ch.SIGNAL)
    if x.ndim == 2 and 1 in x.shape:
        x = x.reshape(-1)
    if x.ndim != 1 or len(x) == 0:
        raise ArticulographyError(f"{source}: AUDIO.SIGNAL: expected (N,) samples, found shape "
                                  f"{x.shape}")
    if np.issubdtype(x.dtype, np.integer):
        x = x / float(np.iinfo(x.dtype).max)
    x = np.nan_to_num(np.asarray(x, dtype=np.float32))
    return x, int(round(float(ch.SRATE)))


def read_mat(path: str | os.PathLike, settings: EMASettings | None = None) -> EMAToken:
    """An MVIEW ``.mat`` token (see the module docstring)."""
    import scipy.io

    settings = settings or EMASettings()
    source = str(path)
    try:
        doc = scipy.io.loadmat(str(path), squeeze_me=True, struct_as_record=False)
    except (ValueError, TypeError, OSError, NotImplementedError) as exc:
        raise ArticulographyError(f"{source}: expected an MVIEW .mat file (MATLAB v5), "
                                  f"found: {exc}") from None
    names = [k for k in doc if not k.startswith("__")]
    if not names:
        raise ArticulographyError(f"{source}: expected a struct array of channels, found no "
                                  f"variables")
    channels = np.atleast_1d(doc[names[0]])
    raw, audio, rate = {}, None, None
    for i, ch in enumerate(channels):
        if not all(hasattr(ch, f) for f in ("NAME", "SRATE", "SIGNAL")):
            raise ArticulographyError(f"{source}: {names[0]}[{i}]: expected a channel with NAME,"
                                      f" SRATE and SIGNAL, found {type(ch).__name__}")
        name = str(ch.NAME).strip()
        if name.upper() == "AUDIO":
            audio = ch
            continue
        sig = np.asarray(ch.SIGNAL, dtype=np.float64)
        if sig.ndim != 2 or sig.shape[1] < 3:
            raise ArticulographyError(f"{source}: {name}.SIGNAL: expected (T, 6) positions and "
                                      f"angles, found shape {sig.shape}")
        r = float(ch.SRATE)
        if rate is not None and r != rate:
            raise ArticulographyError(f"{source}: {name}.SRATE: expected every sensor at "
                                      f"{rate:g} Hz, found {r:g}")
        rate = r
        raw[name] = sig[:, :3]
    if audio is None:
        raise ArticulographyError(f"{source}: expected an AUDIO channel (with SENTENCE, WORDS, "
                                  f"PHONES), found {', '.join(raw) or 'none'}")
    if rate is None or not (math.isfinite(rate) and rate > 0):
        raise ArticulographyError(f"{source}: expected sensor channels with SRATE > 0, found "
                                  f"{rate!r}")
    lengths = {len(v) for v in raw.values()}
    if len(lengths) != 1:
        raise ArticulographyError(f"{source}: expected sensor tracks of one length, found "
                                  f"{sorted(lengths)}")
    samples, audio_rate = _audio(audio, source)
    phones = _segments(getattr(audio, "PHONES", None), "PHONES", source)
    if not phones:
        raise ArticulographyError(f"{source}: AUDIO.PHONES: expected the token's phone "
                                  f"alignment, found none")
    return _finish(raw, rate, settings, source, audio=samples, audio_rate=audio_rate,
                   sentence=str(getattr(audio, "SENTENCE", "")).strip(),
                   words=_segments(getattr(audio, "WORDS", None), "WORDS", source),
                   phones=phones)


# --------------------------------------------------------------------------- CSV

def _csv_rows(path: Path, source: str) -> tuple[list[str], np.ndarray]:
    with open(path, encoding="utf-8-sig", newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    if len(rows) < 3:
        raise ArticulographyError(f"{source}: expected a header row and at least 2 samples, "
                                  f"found {len(rows)} rows")
    header = [h.strip() for h in rows[0]]
    data = np.full((len(rows) - 1, len(header)), np.nan)
    for i, r in enumerate(rows[1:]):
        if len(r) != len(header):
            raise ArticulographyError(f"{source}: row {i + 2}: expected {len(header)} cells like "
                                      f"the header, found {len(r)}")
        for j, cell in enumerate(r):
            cell = cell.strip()
            if cell and cell.lower() != "nan":
                try:
                    data[i, j] = float(cell)
                except ValueError:
                    raise ArticulographyError(f"{source}: row {i + 2}, column {header[j]!r}: "
                                              f"expected a number, found {cell!r}") from None
    return header, data


def read_csv(path: str | os.PathLike, settings: EMASettings | None = None) -> EMAToken:
    """A CSV of sensor tracks (see the module docstring)."""
    settings = settings or EMASettings()
    source = str(path)
    header, data = _csv_rows(Path(path), source)
    if header[0] != "time_s":
        raise ArticulographyError(f"{source}: expected the first column time_s, found "
                                  f"{header[0]!r}")
    t = data[:, 0]
    step = np.diff(t)
    if not np.isfinite(t).all() or (step <= 0).any():
        raise ArticulographyError(f"{source}: time_s: expected strictly increasing times, found "
                                  f"a NaN or a step ≤ 0")
    med = float(np.median(step))
    worst = float(np.max(np.abs(step - med)))
    if worst > UNIFORM_TOLERANCE * med:
        raise ArticulographyError(f"{source}: time_s: expected uniform sampling (steps within "
                                  f"1 % of {med:g} s), found a step {worst:g} s off")
    if abs(t[0]) > 0.5 * med:
        log.info("%s: time_s starts at %.4f s; samples are taken as k / rate from 0", source,
                 t[0])
    cols: dict[str, dict[str, int]] = {}
    for j, h in enumerate(header[1:], start=1):
        base, _, axis = h.rpartition("_")
        if not base or axis not in ("x", "y", "z"):
            raise ArticulographyError(f"{source}: column {h!r}: expected <SENSOR>_x, _y or _z")
        if axis in cols.setdefault(base, {}):
            raise ArticulographyError(f"{source}: column {h!r}: found twice")
        cols[base][axis] = j
    raw = {}
    for name, axes in cols.items():
        if set(axes) != {"x", "y", "z"}:
            raise ArticulographyError(f"{source}: sensor {name}: expected columns {name}_x, "
                                      f"{name}_y, {name}_z, found {', '.join(sorted(axes))}")
        raw[name] = data[:, [axes["x"], axes["y"], axes["z"]]]
    return _finish(raw, 1.0 / med, settings, source)


def read_ema(path: str | os.PathLike, settings: EMASettings | None = None) -> EMAToken:
    """Read ``.mat`` (MVIEW) or ``.csv`` (sensor tracks) by the file's suffix."""
    p = Path(path)
    if not p.is_file():
        raise ArticulographyError(f"{path}: expected an existing .mat or .csv file, found none")
    if p.stat().st_size > MAX_FILE_BYTES:
        raise ArticulographyError(f"{path}: expected at most {MAX_FILE_BYTES >> 20} MiB, found "
                                  f"{p.stat().st_size >> 20} MiB")
    suffix = p.suffix.lower()
    if suffix == ".mat":
        return read_mat(p, settings)
    if suffix == ".csv":
        return read_csv(p, settings)
    raise ArticulographyError(f"{path}: expected a .mat (MVIEW) or .csv (sensor tracks) file, "
                              f"found suffix {p.suffix or 'none'!r}")


__all__ = ["ArticulographyError", "EMASettings", "EMAToken", "LIP_SENSORS", "MAX_DROPOUT_S",
           "Segment", "nan_runs", "read_csv", "read_ema", "read_mat", "repair_dropouts"]
