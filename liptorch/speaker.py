"""The speaker file: a fitted lip model, saved with ``torch.save`` and loaded with
``torch.load(weights_only=True)``.

Contents (tensors and plain metadata only)::

    {"format": "liptorch-speaker", "version": 1, "units": "mm",
     "axis": {"origin": (3,), "direction": (3,), "front": (3,)},
     "contours": {"outer_upper": (N, 3), ...}, "texture": {"theta_range": [lo, hi], "z_range": [lo, hi]},
     "params": (S, 6) fitted, "start_params": (S, 6) thickness-corrected,
     "config": {LipConfig fields}, "report": {fit report},
     "texture_image": (H, W, 3) uint8 (optional: the scan's cylindrical texture)}
"""
from __future__ import annotations

import os
import pickle
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import torch

from .contours import KEYS, Contours, TextureMap
from .cylinder import CylinderFrame
from .errors import SpeakerFileError
from .fileio import atomic_path
from .model import LipConfig, LipModel

FORMAT = "liptorch-speaker"
VERSION = 1


@dataclass
class Speaker:
    """contours: the scan's contours (one face); params: (S, 6) fitted; start_params: (S, 6)."""

    contours: Contours
    config: LipConfig
    params: torch.Tensor
    start_params: torch.Tensor
    report: dict
    texture: "np.ndarray | None" = None  # (H, W, 3) uint8 cylindrical scan texture, if known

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


def load_speaker(path: str | os.PathLike) -> Speaker:
    path = Path(path)
    if not path.exists():
        raise SpeakerFileError(f"speaker: file not found: {path}")
    try:
        doc = torch.load(path, weights_only=True, map_location="cpu")
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError) as exc:
        raise SpeakerFileError(f"speaker: expected a liptorch speaker file (torch.save), got an unreadable file "
                               f"{path.name} ({str(exc).splitlines()[0][:120]})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise SpeakerFileError(f"speaker: expected format '{FORMAT}', got {got!r}")
    version = doc.get("version")
    if version != VERSION:
        newer = isinstance(version, int) and version > VERSION
        raise SpeakerFileError(f"speaker: expected version {VERSION}, got {version!r}"
                               + (" (written by a newer liptorch: upgrade)" if newer else ""))
    try:
        ax = doc["axis"]
        frame = CylinderFrame(ax["origin"], ax["direction"], ax["front"])
        tex = TextureMap(tuple(doc["texture"]["theta_range"]), tuple(doc["texture"]["z_range"]))
        contours = Contours(*(doc["contours"][k] for k in KEYS), frame=frame, texture=tex)
        names = {f.name for f in fields(LipConfig)}
        cfg = {k: tuple(v) if isinstance(v, list) else v for k, v in doc["config"].items() if k in names}
        config = LipConfig(**cfg)
        params, start = doc["params"], doc["start_params"]
    except KeyError as exc:
        raise SpeakerFileError(f"speaker: expected key {exc} in {path.name}, got a file without it") from None
    S = config.layout.n_sections
    if tuple(params.shape) != (S, 6):
        raise SpeakerFileError(f"speaker.params: expected shape ({S}, 6), got {tuple(params.shape)}")
    image = doc.get("texture_image")
    return Speaker(contours, config, params, start, doc.get("report", {}),
                   None if image is None else image.numpy())
