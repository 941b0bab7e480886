"""Compare the running Python environment with requirements.lock.

    python .ci/lockcheck.py --sync requirements.lock   # make install: remove what the lock does not
                                                       # list, fail if a version differs
    python .ci/lockcheck.py --diff requirements.lock   # make test-latest: print what is newer

Only the standard library is used.  pip itself and the project (editable) are not in the lock.
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
from importlib import metadata

KEEP = {"pip", "liptorch"}


def norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: str) -> dict[str, str]:
    pins = {}
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            m = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\;]+)", line)
            if m:
                pins[norm(m.group(1))] = m.group(2)
    if not pins:
        sys.exit(f"lockcheck: {path}: expected name==version lines, found none")
    return pins


def installed() -> dict[str, str]:
    return {norm(d.metadata["Name"]): d.version for d in metadata.distributions()
            if d.metadata["Name"]}


def main() -> int:
    ap = argparse.ArgumentParser()
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--sync", action="store_true")
    mode.add_argument("--diff", action="store_true")
    ap.add_argument("lock")
    a = ap.parse_args()
    lock, have = read_lock(a.lock), installed()
    if a.diff:
        rows = [(n, lock.get(n, "-"), have.get(n, "-")) for n in sorted(set(lock) | set(have))
                if n not in KEEP and lock.get(n) != have.get(n)]
        print("newest releases vs requirements.lock:" if rows else
              "newest releases: the same versions as requirements.lock")
        for n, lv, hv in rows:
            print(f"  {n:24s} lock {lv:16s} latest {hv}")
        return 0
    extra = sorted(n for n in have if n not in lock and n not in KEEP)
    if extra:
        print(f"lockcheck: removing what requirements.lock does not list: {' '.join(extra)}")
        subprocess.run([sys.executable, "-m", "pip", "uninstall", "-y", "-q", *extra], check=True)
        have = installed()
    missing = sorted(n for n in lock if n not in have)
    wrong = sorted(f"{n} {have[n]} (lock {lock[n]})" for n in lock if n in have and have[n] != lock[n])
    if missing or wrong:
        print("lockcheck: the environment differs from requirements.lock: "
              + "; ".join([*(f"missing {m}" for m in missing), *wrong]), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
