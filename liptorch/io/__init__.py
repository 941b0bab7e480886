"""Bottom layer: atomic output files and output-path checks, meshes, safe npz reading, text decoding,
the one frame-rate parser and the data types several stages exchange.

Its names load lazily (each imports its module when first used).
"""
from __future__ import annotations

from ..exports import lazy_exports

_EXPORTS = {
    "OutputPathError": ".outputs",
    "atomic_path": ".outputs",
    "check_output_dir": ".outputs",
    "check_output_file": ".outputs",
    "write_bytes_atomic": ".outputs",
    "write_text_atomic": ".outputs",
    "read_lip_ply": ".meshes",
    "write_lip_mesh": ".meshes",
    "load_npz": ".npzsafe",
    "open_npz": ".npzsafe",
    "PostureSet": ".postureset",
    "load_postures": ".postureset",
    "save_postures": ".postureset",
    "RangeImage": ".rangeimage",
    "load_range_image": ".rangeimage",
    "MAX_FRAMES": ".rates",
    "fps_text": ".rates",
    "parse_fps": ".rates",
    "read_text": ".text",
    "write_wav": ".wav",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
