"""The public API: ``import liptorch`` gives the names a Python user needs, lazily (PEP 562), and
each stage package exports its own; importing the package imports neither torch nor the renderer."""
from __future__ import annotations

import importlib
import json
import subprocess
import sys

import pytest

STAGES = ["animation", "fitting", "geometry", "io", "motion", "render", "sources", "speaking",
          "speech", "video"]

TOP = ["LipConfig", "LipModel", "load_contours", "load_scan", "fit_speaker", "Speaker",
       "save_speaker", "load_speaker", "MotionModel", "LipAnimator", "speak", "render_video",
       "make_stimuli", "LiptorchError"]


def _modules_after(code: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", code + "\nimport json, sys\n"
                          "print(json.dumps(sorted(sys.modules)))"],
                         capture_output=True, text=True, check=True)
    return set(json.loads(out.stdout.splitlines()[-1]))


def test_import_liptorch_is_light():
    mods = _modules_after("import liptorch")
    heavy = {m for m in mods if m.split(".")[0] in ("torch", "numpy", "trimesh", "pyrender", "OpenGL", "av")}
    assert not heavy, sorted(heavy)[:10]


@pytest.mark.parametrize("stage", ["render", "video", "speaking", "io"])
def test_stage_packages_are_light(stage):
    mods = _modules_after(f"import liptorch.{stage}")
    assert not {m for m in mods if m.split(".")[0] in ("torch", "pyrender", "OpenGL", "av")}


def test_top_level_names():
    import liptorch

    assert set(TOP) <= set(liptorch.__all__) and "__version__" in liptorch.__all__
    assert set(TOP) <= set(dir(liptorch))
    for name in TOP:
        obj = getattr(liptorch, name)
        assert obj.__name__ == name
        # the object its defining module holds, not a copy
        assert getattr(importlib.import_module(obj.__module__), name) is obj
    assert issubclass(liptorch.LiptorchError, Exception)
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        liptorch.nope  # noqa: B018


@pytest.mark.parametrize("stage", STAGES)
def test_stage_exports_resolve(stage):
    pkg = importlib.import_module(f"liptorch.{stage}")
    assert pkg.__all__, stage
    for name in pkg.__all__:
        getattr(pkg, name)
        assert name in dir(pkg)
    with pytest.raises(AttributeError):
        getattr(pkg, "not_a_name")


def test_submodules_still_import_from_a_lazy_package():
    """``from package import submodule`` falls back to the import system (the lazy __getattr__
    raises AttributeError for names it does not export)."""
    from liptorch.video import probing, writer

    assert writer.VideoWriter.__module__ == "liptorch.video.writer"
    assert probing.probe.__module__ == "liptorch.video.probing"


@pytest.mark.parametrize("stage", STAGES + ["stimuli"])
def test_no_export_shares_its_name_with_a_submodule(stage):
    """A package export named like one of the package's submodules is replaced by the module as
    soon as anything imports that submodule (the import system sets the attribute), so what
    ``from liptorch.<stage> import name`` gives would depend on test order."""
    import pkgutil

    try:
        pkg = importlib.import_module(f"liptorch.{stage}")
    except ModuleNotFoundError:
        pytest.skip(f"liptorch.{stage} is not a package here")
    submodules = {m.name for m in pkgutil.iter_modules(pkg.__path__)}
    assert not submodules & set(pkg.__all__), sorted(submodules & set(pkg.__all__))
