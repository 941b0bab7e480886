"""Lazy package exports (PEP 562): a package names what it exports and from which submodule, and
the submodule is imported only when one of its names is first used.

::

    __all__ = ["LipModel", "load_contours"]
    __getattr__, __dir__ = lazy_exports(__name__, {"LipModel": ".model", "load_contours": ".contours"})

So ``import liptorch`` and ``liptorch --help`` import neither torch nor the renderer, and
``liptorch.LipModel`` costs the import of :mod:`liptorch.geometry.model` the first time only.
"""
from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping

__all__ = ["lazy_exports"]


def lazy_exports(package: str, names: Mapping[str, str]) -> tuple[Callable, Callable]:
    """``(__getattr__, __dir__)`` for ``package``: ``names`` maps an exported name to the module
    that defines it (absolute, or relative to ``package`` when it starts with a dot)."""
    table = dict(names)

    def __getattr__(name: str):
        if name not in table:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(table[name], package), name)
        setattr(sys.modules[package], name, value)  # the next lookup is a plain attribute
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(table))

    return __getattr__, __dir__
