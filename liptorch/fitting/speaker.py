"""The speaker file: a fitted lip model, saved with ``torch.save`` and loaded with
``torch.load(weights_only=True)``.

Contents (tensors and plain metadata only)::

    {"format": "liptorch-speaker", "version": 2, "units": "mm",
     "axis": {"origin": (3,), "direction": (3,), "front": (3,)},
     "contours": {"outer_upper": (N, 3), ...}, "texture": {"theta_range": [lo, hi], "z_range": [lo, hi]},
     "params": (S, 15) fitted, "start_params": (S, 15) thickness-corrected,
     "config": {LipConfig fields}, "report": {fit report},
     "texture_image": (H, W, 3) uint8 (optional: the scan's cylindrical texture)}

Version 2 holds the section curves of :mod:`liptorch.geometry.curves` (version 2: a margin knot
and a hidden half of their own, params (S, 15)); version 1 files (the seed's five-point curves,
params (S, 6)) are read too, their params mapped to the very same curves
(:func:`liptorch.geometry.curves.upgrade`).
"""
from __future__ import annotations

import math
import os
import pickle
import struct
import zipfile
import zlib
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from ..geometry import curves
from ..geometry.contours import KEYS, Contours, TextureMap
from ..errors import SpeakerFileError
from ..io.outputs import atomic_path
from ..io.text import check_size
from ..geometry.model import LipConfig, LipModel

FORMAT = "liptorch-speaker"
VERSION = 2
#: versions read (1: params (S, 6), the seed's curve; 2: params (S, 15))
READ_VERSIONS = (1, 2)


@dataclass
class Speaker:
    """contours: the scan's contours (one face); params: (S, 15) fitted; start_params: (S, 15)."""

    contours: Contours
    config: LipConfig
    params: torch.Tensor
    start_params: torch.Tensor
    report: dict
    texture: "np.ndarray | None" = None  # (H, W, 3) uint8 cylindrical scan texture, if known

    def __post_init__(self):
        """The seed's (S, 6) params (default_params of the seed's defaults, an old fit) are taken
        as the same curves in the current representation (:func:`curves.upgrade`)."""
        self.params = curves.upgrade(self.params)
        self.start_params = curves.upgrade(self.start_params)

    def model(self) -> LipModel:
        m = LipModel(self.config)
        with torch.no_grad():
            m.params.copy_(self.params)
        return m


def _plain(v):
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_plain(x) for x in v]
    return v


def save_speaker(path: str | os.PathLike, speaker: Speaker) -> None:
    c = speaker.contours
    doc = {
        "format": FORMAT, "version": VERSION, "units": "mm",
        "axis": {"origin": c.frame.origin.double(), "direction": c.frame.up.double(), "front": c.frame.front.double()},
        "contours": {k: getattr(c, k).detach().double().cpu() for k in KEYS},
        "texture": {"theta_range": list(c.texture.theta_range), "z_range": list(c.texture.z_range)},
        "params": speaker.params.detach().double().cpu(),
        "start_params": speaker.start_params.detach().double().cpu(),
        "config": _plain(asdict(speaker.config)),
        "report": _plain(speaker.report),
    }
    if speaker.texture is not None:
        doc["texture_image"] = torch.from_numpy(np.array(speaker.texture, dtype=np.uint8, copy=True))
    with atomic_path(path) as tmp:
        torch.save(doc, tmp)


#: Largest speaker file read (bytes) and its largest declared uncompressed content.
MAX_FILE_BYTES = 512 << 20
#: Largest |value| of the fitted section parameters (normalised control points, about 1).
MAX_PARAM = 100.0
#: Largest texture image kept in a speaker file (pixels per side).
MAX_TEXTURE_SIDE = 16384
#: What torch.load(weights_only=True) raises on files that are not (valid) torch files.
LOAD_ERRORS = (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, OSError, TypeError, AttributeError,
               IndexError, KeyError, zipfile.BadZipFile, UnicodeDecodeError, NotImplementedError, OverflowError,
               struct.error, ImportError, AssertionError, RecursionError)
#: Bounds of the LipConfig integers a speaker file may carry (beyond them: a corrupt file, and memory).
_CONFIG_INT_MAX = {"n_upper": 1000, "n_lower": 1000, "samples": 256, "visible_samples": 256, "resample": 10000,
                   "smooth_passes": 100, "turn_iters": 100}


def _fail(path: Path, what: str) -> SpeakerFileError:
    return SpeakerFileError(f"speaker {path.name}: {what}")


def _tensor(path: Path, name: str, v, shape: tuple, *, floating: bool = True) -> torch.Tensor:
    if not isinstance(v, torch.Tensor):
        raise _fail(path, f"{name}: expected a tensor of shape {_shape(shape)}, got {type(v).__name__}")
    if v.dim() != len(shape) or any(s is not None and s != d for s, d in zip(shape, v.shape)):
        raise _fail(path, f"{name}: expected shape {_shape(shape)}, got {tuple(v.shape)}")
    if floating:
        if not (v.is_floating_point() or v.dtype in (torch.int32, torch.int64)):
            raise _fail(path, f"{name}: expected a floating tensor, got dtype {v.dtype}")
        v = v.double()
        if not bool(torch.isfinite(v).all()):
            raise _fail(path, f"{name}: expected finite numbers, got NaN/inf")
    return v


def _shape(shape: tuple) -> str:
    return "(" + ", ".join("*" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def _check_zip(path: Path) -> None:
    """A torch file is a zip archive: refuse one whose declared contents are too large (a bomb)."""
    if not zipfile.is_zipfile(path):
        return
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            total = sum(i.file_size for i in infos)
            if total > MAX_FILE_BYTES or len(infos) > 10000:
                raise _fail(path, f"expected at most {MAX_FILE_BYTES >> 20} MiB in at most 10000 records, got "
                                  f"{total >> 20} MiB in {len(infos)} (a zip bomb?)")
            bad = zf.testzip()  # torch's reader does not check CRCs: a flipped byte would load silently
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, zlib.error, NotImplementedError) as exc:
        raise _fail(path, f"expected a liptorch speaker file (torch.save), got an unreadable zip "
                          f"({type(exc).__name__}: {' '.join(str(exc).split())[:100]})") from None
    if bad is not None:
        raise _fail(path, f"expected a liptorch speaker file, got a corrupt one (CRC error in record {bad[:80]!r})")


def load_speaker(path: str | os.PathLike) -> Speaker:
    """Read and check a speaker file (``torch.load(weights_only=True)``: no pickled code ever runs).

    Everything is checked before use: the file's size and declared contents, every tensor's
    type, shape and dtype, finite values, the contours and axis (the same checks as a contour
    file, :func:`liptorch.geometry.contours.contours_from_dict`), the config (:class:`LipConfig`).  Any
    problem is a one-line :class:`SpeakerFileError`.
    """
    path = Path(path)
    doc, version = _read_document(path)
    if doc.get("units", "mm") != "mm":
        raise _fail(path, f"units: expected 'mm', got {doc.get('units')!r:.40}")
    for key in ("axis", "contours", "texture", "params", "start_params", "config"):
        if key not in doc:
            raise SpeakerFileError(f"speaker: expected key '{key}' in {path.name}, got a file without it")
    for key in ("axis", "contours", "texture", "config"):
        if not isinstance(doc[key], dict):
            raise _fail(path, f"{key}: expected a dict, got {type(doc[key]).__name__}")
    contours = _read_contours(path, doc)
    config, model = _read_config(path, doc)
    params, start = _read_params(path, doc, config, model, version)
    report = doc.get("report", {})
    if not isinstance(report, dict):
        raise _fail(path, f"report: expected a dict, got {type(report).__name__}")
    return Speaker(contours, config, params, start, report, _read_texture_image(path, doc))


def _read_document(path: Path) -> tuple[dict, int]:
    """The checked file loaded (format and version checked) → (doc, version)."""
    path = Path(path)
    if not path.exists():
        raise SpeakerFileError(f"speaker: file not found: {path}")
    if not path.is_file():
        raise SpeakerFileError(f"speaker: expected a file, got {'a folder' if path.is_dir() else 'no regular file'} {path}")
    check_size(path, f"speaker {path.name}", SpeakerFileError, MAX_FILE_BYTES)
    _check_zip(path)
    try:
        doc = torch.load(path, weights_only=True, map_location="cpu")
    except LOAD_ERRORS as exc:
        msg = (str(exc).splitlines() or [type(exc).__name__])[0][:120]
        raise SpeakerFileError(f"speaker: expected a liptorch speaker file (torch.save), got an unreadable file "
                               f"{path.name} ({type(exc).__name__}: {msg})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        got = got if isinstance(got, str) else type(got).__name__
        raise SpeakerFileError(f"speaker: expected format '{FORMAT}', got {got[:60]!r}")
    version = doc.get("version")
    if isinstance(version, bool) or not isinstance(version, int) or version not in READ_VERSIONS:
        newer = isinstance(version, int) and not isinstance(version, bool) and version > VERSION
        shown = version if isinstance(version, (int, str, float, type(None))) else type(version).__name__
        raise SpeakerFileError(f"speaker: expected version {' or '.join(map(str, READ_VERSIONS))}, got {shown!r}"
                               + (" (written by a newer liptorch: upgrade)" if newer else ""))
    return doc, version


def _read_contours(path: Path, doc: dict) -> Contours:
    """The speaker's axis, contours and texture map, checked as a contour file is."""
    from ..geometry.contours import FORMAT as CONTOUR_FORMAT, contours_from_dict
    from ..errors import LiptorchError

    ax = doc["axis"]
    for k in ("origin", "direction", "front"):
        if k not in ax:
            raise SpeakerFileError(f"speaker: expected key 'axis.{k}' in {path.name}, got a file without it")
    axis = {k: _tensor(path, f"axis.{k}", ax[k], (3,)) for k in ("origin", "direction", "front")}
    polys = {}
    for k in KEYS:
        if k not in doc["contours"]:
            raise SpeakerFileError(f"speaker: expected key 'contours.{k}' in {path.name}, got a file without it")
        polys[k] = _tensor(path, f"contours.{k}", doc["contours"][k], (None, 3))
    tex = doc["texture"]
    try:
        lo, hi = (float(v) for v in tex["theta_range"])
        zlo, zhi = (float(v) for v in tex["z_range"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise _fail(path, f"texture: expected theta_range and z_range pairs of numbers ({type(exc).__name__})") from None
    if not all(np.isfinite([lo, hi, zlo, zhi])) or not (hi > lo and zhi > zlo):
        raise _fail(path, f"texture: expected finite increasing ranges, got θ {[lo, hi]}, z {[zlo, zhi]}")
    try:
        checked = contours_from_dict({
            "format": CONTOUR_FORMAT, "units": "mm",
            "axis": {k: axis[k].tolist() for k in ("origin", "direction", "front")},
            **{k: polys[k].tolist() for k in KEYS},
            "texture": {"theta_range_deg": [np.degrees(lo), np.degrees(hi)], "z_range_mm": [zlo, zhi]}})
    except LiptorchError as exc:
        raise _fail(path, f"contours: {exc}") from None
    contours = Contours(*(polys[k] for k in KEYS), frame=checked.frame, texture=TextureMap((lo, hi), (zlo, zhi)))
    return contours


def _read_config(path: Path, doc: dict) -> tuple[LipConfig, LipModel]:
    """The speaker's LipConfig (plain values only) and a model made with it."""
    from ..errors import LiptorchError

    names = {f.name for f in fields(LipConfig)}
    cfg = {}
    for k, v in doc["config"].items():
        if k not in names:
            continue
        v = tuple(v) if isinstance(v, list) else v
        if not _plain_value(v):
            raise _fail(path, f"config.{k}: expected finite numbers (within ±1e6), bools or tuples of them, got "
                              f"{v!r:.60}")
        if k in _CONFIG_INT_MAX and not (isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= _CONFIG_INT_MAX[k]):
            raise _fail(path, f"config.{k}: expected an integer in 0..{_CONFIG_INT_MAX[k]}, got {v!r:.40}")
        cfg[k] = v
    # a file from before the field (version 1) was made with the seed's control points, the
    # default then (the basic and thickness stages of a loaded speaker follow them)
    cfg.setdefault("control_prior", "seed")
    try:
        config = LipConfig(**cfg)
        model = LipModel(config)
    except LiptorchError as exc:
        raise _fail(path, f"config: {exc}") from None
    except (TypeError, ValueError, RuntimeError, IndexError, ZeroDivisionError, OverflowError) as exc:
        raise _fail(path, f"config: not a valid LipConfig ({type(exc).__name__}: {' '.join(str(exc).split())[:100]})") from None
    return config, model


def _read_params(path: Path, doc: dict, config: LipConfig, model: LipModel, version: int):
    """The fitted and start control parameters (S, 15), version 1 upgraded to the same curves."""
    S = config.layout.n_sections
    K = curves.N_PARAMS if version == 2 else curves.LEGACY_N_PARAMS
    if "params" in doc and isinstance(doc["params"], torch.Tensor) and tuple(doc["params"].shape) != (S, K):
        raise SpeakerFileError(f"speaker.params: expected shape ({S}, {K}) (version {version}), "
                               f"got {tuple(doc['params'].shape)}")
    params = _tensor(path, "params", doc["params"], (S, K))
    start = _tensor(path, "start_params", doc["start_params"], (S, K))
    for name, t in (("params", params), ("start_params", start)):
        big = float(t.abs().max())
        if big > MAX_PARAM:
            raise _fail(path, f"{name}: expected section-local control points within ±{MAX_PARAM:g}, got {big:.3g}")
    if version == 2:
        for name, t in (("params", params), ("start_params", start)):
            tau = t[:, curves.TAU]
            if not bool(((tau > 0.01) & (tau < 0.99)).all()):
                raise _fail(path, f"{name}: expected margin knots τ (column {curves.TAU}) in (0.01, 0.99), "
                                  f"got {float(tau.min()):.3g} to {float(tau.max()):.3g}")
    params, start = curves.upgrade(params), curves.upgrade(start)  # version 1: the same curves
    if tuple(model.params.shape) != (S, curves.N_PARAMS):
        raise _fail(path, f"config: gives params of shape {tuple(model.params.shape)}, expected ({S}, {curves.N_PARAMS})")
    return params, start


def _read_texture_image(path: Path, doc: dict):
    """The optional (H, W, 3) uint8 texture image as numpy, or None."""
    image = doc.get("texture_image")
    if image is not None:
        if not isinstance(image, torch.Tensor) or image.dtype != torch.uint8 or image.dim() != 3 \
                or image.shape[2] != 3 or not (0 < image.shape[0] <= MAX_TEXTURE_SIDE and 0 < image.shape[1] <= MAX_TEXTURE_SIDE):
            got = (f"{tuple(image.shape)} {image.dtype}" if isinstance(image, torch.Tensor) else type(image).__name__)
            raise _fail(path, f"texture_image: expected a (H, W, 3) uint8 image of at most {MAX_TEXTURE_SIDE} pixels "
                              f"a side, got {got}")
        image = image.numpy()
    return image


def _plain_value(v) -> bool:
    if isinstance(v, float):
        return math.isfinite(v) and abs(v) <= 1e6
    if isinstance(v, int) and not isinstance(v, bool):
        return abs(v) <= 10 ** 9
    if isinstance(v, (bool, str, type(None))):
        return True
    if isinstance(v, tuple):
        return len(v) <= 64 and all(_plain_value(x) for x in v)
    return False
