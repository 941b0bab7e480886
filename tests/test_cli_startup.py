"""``liptorch --help``, every ``liptorch CMD --help`` and an argument error answer without importing
the heavy libraries: argparse is built from light modules, each command imports torch, numpy,
trimesh, the renderer and PyAV inside its run function.  Behaviour (what is in ``sys.modules``),
not speed: experiments/cli_startup.py times it."""
from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("torch", "numpy", "scipy", "trimesh", "pyrender", "OpenGL", "av", "PIL", "tqdm", "ray")

PROBE = r"""
import contextlib, io, json, sys
from liptorch.cli import build_parser, main

HEAVY = set(json.loads(sys.argv[1]))
sub = next(a for a in build_parser()._actions if a.__class__.__name__ == "_SubParsersAction")
invocations = [["--help"]] + [[c, "--help"] for c in sub.choices] + [
    ["lips", "--depth-mm", "x"], ["nosuchcommand"], ["render"], []]
out = {}
for argv in invocations:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        try:
            code = main(argv)
        except SystemExit as exc:  # --help exits 0 through argparse
            code = exc.code
    heavy = sorted(m for m in sys.modules if m.split(".")[0] in HEAVY)
    out[" ".join(argv) or "(no arguments)"] = {"code": code, "heavy": heavy[:5], "text": buf.getvalue()[:200]}
print(json.dumps(out))
"""


def _probe() -> dict:
    res = subprocess.run([sys.executable, "-c", PROBE, json.dumps(HEAVY)], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.splitlines()[-1])


def test_help_and_argument_errors_import_nothing_heavy():
    got = _probe()
    assert len(got) >= 17  # --help, 13 commands, the errors
    heavy = {k: v["heavy"] for k, v in got.items() if v["heavy"]}
    assert not heavy, heavy
    assert got["--help"]["code"] == 0 and "usage: liptorch" in got["--help"]["text"]
    for k, v in got.items():
        if k.endswith("--help"):
            assert v["code"] == 0 and "usage: liptorch" in v["text"], (k, v)
    # argument errors: one line, exit 2, no traceback
    for k in ("lips --depth-mm x", "nosuchcommand", "render", "(no arguments)"):
        assert got[k]["code"] == 2 and got[k]["text"].startswith("error: liptorch"), (k, got[k])
        assert "Traceback" not in got[k]["text"]
