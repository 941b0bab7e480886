"""``liptorch stimuli --engine ray`` against a real ``ray start --head`` whose raylet is killed
mid-run: every manifest row ends in index.csv with a status (``ok``, ``error`` or
``not-run``), the command exits 2 with one line saying the cluster was lost and how many rows
were made, failed and not run, and a re-run (here with the serial engine) completes the set.

The test starts its own head on a free loopback port in a private temporary folder, waits for
the product to report a finished row (``liptorch -v``'s INFO line), kills that head's raylet
(found by its command line, which names the folder), and stops every process of that head by
pid afterwards.  Each wait is bounded; none is a guess of how long something takes.
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, write_manifest

pytest.importorskip("ray")

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]

ROWS = list("abcdef")
FRAMES = 120  # frames of each row: long enough that rows are still running when the kill lands


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _head_pids(folder: str, what: str = "") -> list[int]:
    """Pids of the processes whose command line names ``folder`` (and ``what``)."""
    out = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit() or int(p.name) == os.getpid():
            continue
        try:
            cmd = (p / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if folder in cmd and what in cmd:
            out.append(int(p.name))
    return out


def _stop_head(folder: str) -> None:
    """SIGKILL every process of the head started in ``folder`` (and their children), by pid."""
    for _ in range(3):
        pids = _head_pids(folder)
        if not pids:
            return
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for pid in pids:  # reap the ones that are our children (ray start's own are not)
            try:
                os.waitpid(pid, os.WNOHANG)
            except ChildProcessError:
                pass


def _wait_for(log: Path, pattern: str, proc, timeout: float) -> re.Match:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        m = re.search(pattern, log.read_text())
        if m:
            return m
        if proc.poll() is not None:
            pytest.fail(f"stimuli ended before {pattern!r}: {log.read_text()[-3000:]}")
        time.sleep(0.02)  # a poll of the log
    proc.kill()
    pytest.fail(f"{pattern!r} never reported: {log.read_text()[-3000:]}")


#: the head's patience on a loaded 2-core machine: its raylet may take long to register, and its
#: heartbeats may lag (these settings are the test cluster's own, read when it starts)
_HEAD_ENV = dict(_env(), RAY_raylet_start_wait_time_s="300",
                 RAY_health_check_failure_threshold="60")


@pytest.fixture
def head():
    """A Ray head on 127.0.0.1:PORT (2 CPUs) in a private folder: (address, folder)."""
    folder = tempfile.mkdtemp(prefix="lt-ray-", dir="/tmp")  # short: Ray's socket paths
    port = _free_port()
    ray_bin = Path(sys.executable).with_name("ray")
    try:
        r = subprocess.run([str(ray_bin), "start", "--head", "--node-ip-address", "127.0.0.1",
                            "--port", str(port), "--num-cpus", "2", "--include-dashboard",
                            "false", "--temp-dir", folder, "--disable-usage-stats"],
                           env=_HEAD_ENV, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
        yield f"127.0.0.1:{port}", folder
    finally:
        _stop_head(folder)
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture
def rows_data(tmp_path, gl):
    from liptorch.speaking.framesfile import save_frames
    from test_compose import build_ict_frames

    ff = build_ict_frames()["ff"]
    k = np.arange(FRAMES) % ff.n_frames
    save_frames(dataclasses.replace(ff, lips=ff.lips[k], coeffs=ff.coeffs[k],
                                    corrected=ff.corrected[k],
                                    time=np.arange(FRAMES, dtype=np.float64) / 25),
                tmp_path / "long.npz")
    return write_manifest(tmp_path / "m.csv", [(n, "long.npz", "", "", "", "", "video-only",
                                                "profile") for n in ROWS])


def _index(out: Path) -> list[dict]:
    with open(out / "index.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_head_raylet_killed_mid_run(head, rows_data, tmp_path):
    address, folder = head
    out = tmp_path / "out"
    log = tmp_path / "err.txt"
    args = ["stimuli", str(rows_data), "-o", str(out), "--size", "32x24"]
    with open(log, "w") as err, open(tmp_path / "out.txt", "w") as so:
        proc = subprocess.Popen([sys.executable, "-m", "liptorch.cli", "-v", *args, "--engine",
                                 "ray", "--ray-address", address, "--workers", "2"],
                                cwd=tmp_path, env=_env(), stdout=so, stderr=err)
    try:
        _wait_for(log, r"row \w: made, index rewritten", proc, timeout=1200)  # workers start
        raylets = _head_pids(folder, "raylet/raylet ")
        assert len(raylets) == 1, raylets
        os.kill(raylets[0], signal.SIGKILL)
        proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = log.read_text()
    assert proc.returncode == 2, text[-3000:]
    assert "Traceback" not in text
    errors = [ln for ln in text.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and text.rstrip().endswith(errors[0]), text[-3000:]
    m = re.fullmatch(rf"error: the Ray cluster at {re.escape(address)} was lost \(head raylet "
                     rf"died\); (\d+) made, (\d+) failed, (\d+) not run; run again to resume",
                     errors[0])
    assert m, errors[0]
    made, failed, not_run = map(int, m.groups())
    idx = _index(out)  # every manifest row, with a status; the folder agrees
    assert [r["name"] for r in idx] == ROWS
    status = [r["status"] for r in idx]
    assert (status.count("ok"), status.count("error"), status.count("not-run")) == \
        (made, failed, not_run) and made >= 1 and not_run >= 1, idx
    ok = [r for r in idx if r["status"] == "ok"]
    assert sorted(p.name for p in out.glob("*.mp4")) == sorted(r["file"] for r in ok)
    assert all(hashlib.sha256((out / r["file"]).read_bytes()).hexdigest() == r["sha256"]
               for r in ok)
    assert all(r["error"].startswith(f"the Ray cluster at {address} was lost")
               for r in idx if r["status"] == "not-run")
    _stop_head(folder)
    again = subprocess.run([sys.executable, "-m", "liptorch.cli", *args], cwd=tmp_path,
                           env=_env(), capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stdout.count("skipped ") == made
    assert [r["status"] for r in _index(out)] == ["ok"] * len(ROWS)
