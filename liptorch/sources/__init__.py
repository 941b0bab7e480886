"""Data sources: the virtual range scanner, the ICT Face Model and the synthetic speaker.

Subpackages :mod:`.ict` and :mod:`.synth`; the scanner's names load lazily.
"""
from __future__ import annotations

from ..exports import lazy_exports

_EXPORTS = {
    "ScanSettings": ".scanner",
    "scan_mesh": ".scanner",
    "virtual_scan": ".scanner",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
