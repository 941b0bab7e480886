"""How long ``liptorch --help``, every ``liptorch CMD --help`` and an argument error take to answer.

    .venv/bin/python experiments/cli_startup.py [--repeats 5] [--baseline /path/to/other/liptorch]

Each cell is the median wall time of ``--repeats`` runs of the installed console script (a fresh
process each time, as a user runs it).  ``python -c pass`` (the bare interpreter) is timed beside
it, and ``--baseline`` times another install (e.g. a checkout before a change) side by side in the
same run, with the ratio.  Bytecode is compiled first, as ``pip install`` does (one untimed run
per invocation, ``.pyc`` files kept under a temporary ``PYTHONPYCACHEPREFIX`` even where
``PYTHONDONTWRITEBYTECODE`` is set, so the source tree stays clean); ``--no-bytecode`` times
the source compile too.  Wall-clock numbers on a shared machine are noisy: compare columns of
one run, not runs.  The goal (issue 23): every line <= 0.3 s on an idle 2-core machine.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _script() -> list[str]:
    exe = Path(sys.executable).with_name("liptorch")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "liptorch.cli"]


def _commands() -> list[str]:
    sys.path.insert(0, str(ROOT))
    from liptorch.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return list(sub.choices)


def _median_s(cmd: list[str], repeats: int, env: dict) -> float:
    def once() -> float:
        t0 = time.perf_counter()
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False, env=env)
        return time.perf_counter() - t0

    if "PYTHONPYCACHEPREFIX" in env:
        once()  # compiles and keeps the bytecode
    return statistics.median(once() for _ in range(repeats))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--baseline", help="another liptorch console script to time beside this one")
    ap.add_argument("--no-bytecode", action="store_true", help="compile the sources on every run")
    a = ap.parse_args()
    env = dict(os.environ)
    cache = tempfile.TemporaryDirectory(prefix="liptorch-pyc-")
    if a.no_bytecode:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    else:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
        env["PYTHONPYCACHEPREFIX"] = cache.name
    ours = _script()
    cases = [("python -c pass", None), ("liptorch --help", ["--help"])]
    cases += [(f"liptorch {c} --help", [c, "--help"]) for c in _commands()]
    cases += [("liptorch lips --depth-mm x (error)", ["lips", "--depth-mm", "x"]),
              ("liptorch nosuchcommand (error)", ["nosuchcommand"])]
    head = f"{'invocation':40s} {'this (s)':>9s}"
    if a.baseline:
        head += f" {'baseline (s)':>13s} {'ratio':>7s}"
    print(f"median of {a.repeats} runs ({'no bytecode' if a.no_bytecode else 'bytecode compiled'}); "
          f"this = {' '.join(ours)}")
    print(head)
    worst = 0.0
    for label, args in cases:
        if args is None:
            ours_s = _median_s([sys.executable, "-c", "pass"], a.repeats, env)
            base_s = ours_s
        else:
            ours_s = _median_s(ours + args, a.repeats, env)
            worst = max(worst, ours_s)
            base_s = _median_s([a.baseline, *args], a.repeats, env) if a.baseline else None
        line = f"{label:40s} {ours_s:9.3f}"
        if a.baseline:
            line += f" {base_s:13.3f} {base_s / ours_s:6.1f}x"
        print(line)
    print(f"slowest liptorch invocation: {worst:.3f} s (goal <= 0.3 s)")
    cache.cleanup()


if __name__ == "__main__":
    main()
