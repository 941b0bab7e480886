"""Random fuzz of the geometry commands (lips, synth, scan, ict, fit, export, demo); not a test.

    PYTHONPATH=. python experiments/fuzz_geometry.py --n 400 --seed 1 [--only lips,scan]

Mutates valid inputs (contour JSON, PLY/OBJ meshes, range-image npz, speaker files, texture PNGs,
numeric arguments, output paths) at random and runs each case in-process through
``liptorch.cli.main``.  A finding: an exception escaping ``main`` (a traceback), an exit status
other than 0 and 2, stderr other than one ``error: `` line on failure, files left in the output
folder after a failure, an existing output changed by a failure, or an output of a successful run
that does not read back finite.  Address space is capped (RLIMIT_AS) so that a memory blow-up is a
MemoryError finding, not the OOM killer.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import resource
import shutil
import sys
import tempfile
import traceback
from pathlib import Path

import numpy as np
import torch

from liptorch.cli import main

ICT = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "ict" / "ict_face_dev.npz"
WEIRD_NUMBERS = [math.nan, math.inf, -math.inf, 1e300, -1e300, 1e30, 0.0, -1.0, 1e-300, 5e-324, 1e9, -5.0]
WEIRD_TEXT = ["nan", "inf", "-inf", "1e300", "-1e300", "0", "-1", "1e-300", "abc", "", "1e9", "-5", "0x10",
              "1,2", "9" * 5000]


def flip(rng, data: bytes, n=None) -> bytes:
    b = bytearray(data)
    if not b:
        return bytes(rng.bytes(rng.integers(1, 100)))
    for _ in range(n or rng.integers(1, 8)):
        b[rng.integers(len(b))] = rng.integers(256)
    return bytes(b)


def mutate_bytes(rng, data: bytes) -> bytes:
    k = rng.integers(5)
    if k == 0:
        return data[: rng.integers(len(data) + 1)]
    if k == 1:
        return flip(rng, data)
    if k == 2:
        return bytes(rng.bytes(rng.integers(0, 3000)))
    if k == 3:
        i = rng.integers(len(data) + 1)
        return data[:i] + bytes(rng.bytes(rng.integers(1, 50))) + data[i:]
    return b""


def weird_value(rng):
    k = rng.integers(8)
    if k == 0:
        return float(rng.choice(WEIRD_NUMBERS))
    if k == 1:
        return "text"
    if k == 2:
        return None
    if k == 3:
        return [] if rng.uniform() < 0.5 else [[]]
    if k == 4:
        return {"x": 1}
    if k == 5:
        return True
    if k == 6:
        return [[float(rng.choice(WEIRD_NUMBERS))] * 3] * int(rng.integers(1, 6))
    return int(rng.integers(-10 ** 6, 10 ** 6))


def mutate_contours(rng, doc: dict) -> bytes:
    doc = json.loads(json.dumps(doc))
    for _ in range(rng.integers(1, 4)):
        k = rng.integers(9)
        keys = ["outer_upper", "outer_lower", "inner_upper", "inner_lower"]
        key = str(rng.choice(keys))
        pts = doc.get(key)
        if k == 0:
            doc[str(rng.choice(list(doc)))] = weird_value(rng)
        elif k == 1:
            doc.pop(str(rng.choice(list(doc))), None)
        elif k == 2 and isinstance(pts, list) and pts:
            i = rng.integers(len(pts))
            if isinstance(pts[i], list) and pts[i]:
                pts[i][rng.integers(len(pts[i]))] = float(rng.choice(WEIRD_NUMBERS))
        elif k == 3 and isinstance(pts, list):
            rng.shuffle(pts)
        elif k == 4 and isinstance(pts, list) and pts:
            doc[key] = [pts[rng.integers(len(pts))]] * int(rng.integers(1, 8))
        elif k == 5:
            ax = doc.get("axis")
            if isinstance(ax, dict):
                ax[str(rng.choice(["origin", "direction", "front"]))] = weird_value(rng) if rng.uniform() < 0.5 else \
                    [float(rng.choice(WEIRD_NUMBERS)) for _ in range(3)]
        elif k == 6 and isinstance(pts, list):
            scale = float(rng.choice([1e30, 1e-30, 0.0, -1.0, 1e6, 1e-3]))
            doc[key] = [[c * scale for c in p] if isinstance(p, list) else p for p in pts]
        elif k == 7:
            doc["units"] = weird_value(rng) if rng.uniform() < 0.5 else str(rng.choice(["km", "MM", "in", ""]))
        else:
            line = [[x, 0.0, 80.0] for x in np.linspace(-25, 25, 9).tolist()]
            for kk in keys[: rng.integers(1, 5)]:
                doc[kk] = line
    text = json.dumps(doc).encode()
    if rng.uniform() < 0.2:
        text = mutate_bytes(rng, text)
    return text


def mutate_ply(rng, data: bytes) -> bytes:
    k = rng.integers(4)
    if k == 0:
        return mutate_bytes(rng, data)
    head_end = data.find(b"end_header")
    head, body = data[:head_end].decode(), data[head_end:]
    if k == 1:
        import re
        head = re.sub(r"element (\w+) (\d+)", lambda m: f"element {m.group(1)} "
                      f"{int(rng.choice([0, 1, 10 ** 11, 2 ** 31, int(m.group(2)) * 2, int(m.group(2)) - 1]))}", head)
        return head.encode() + body
    if k == 2:
        return head.encode() + flip(rng, body, rng.integers(1, 40))
    return data[: head_end + len(b"end_header\n") + rng.integers(0, max(1, len(body)))]


def mutate_obj(rng, text: str) -> bytes:
    lines = text.splitlines()
    for _ in range(rng.integers(1, 6)):
        i = rng.integers(len(lines))
        k = rng.integers(5)
        if k == 0:
            lines[i] = "f " + " ".join(str(int(v)) for v in rng.integers(-10, 10 ** 6, size=3))
        elif k == 1:
            lines[i] = "v " + " ".join(str(float(rng.choice(WEIRD_NUMBERS))) for _ in range(3))
        elif k == 2:
            lines[i] = "mtllib /nonexistent/" + "x" * int(rng.integers(1, 300)) + ".mtl"
        elif k == 3:
            lines.insert(i, "f 1 2")
        else:
            lines[i] = ""
    data = "\n".join(lines).encode()
    if rng.uniform() < 0.3:
        data = data + b"\n# \xff\xfe\xe9\n"
    return data


def mutate_npz(rng, arrays: dict) -> bytes:
    a = dict(arrays)
    k = rng.integers(6)
    key = str(rng.choice(list(a)))
    if k == 0:
        a[key] = np.array(float(rng.choice(WEIRD_NUMBERS)))
    elif k == 1:
        a[key] = np.zeros(tuple(int(s) for s in rng.integers(0, 4, size=rng.integers(0, 4))))
    elif k == 2:
        a.pop(key)
    elif k == 3 and a[key].dtype.kind in "biuf":
        arr = np.array(a[key], dtype=np.float64, copy=True)
        if arr.size:
            arr.flat[rng.integers(arr.size)] = float(rng.choice(WEIRD_NUMBERS))
        a[key] = arr
    elif k == 4:
        a[key] = np.array(["x", "y"])
    else:
        a[key] = np.array([None, 1], dtype=object)
    buf = io.BytesIO()
    np.savez(buf, **a) if rng.uniform() < 0.5 else np.savez_compressed(buf, **a)
    data = buf.getvalue()
    if rng.uniform() < 0.25:
        data = mutate_bytes(rng, data)
    return data


def mutate_speaker(rng, good: dict, raw: bytes) -> bytes:
    if rng.uniform() < 0.3:
        return mutate_bytes(rng, raw)
    doc = {k: (dict(v) if isinstance(v, dict) else v) for k, v in good.items()}
    for _ in range(rng.integers(1, 4)):
        key = str(rng.choice(list(doc)))
        v = doc[key]
        k = rng.integers(5)
        if k == 0:
            doc[key] = weird_value(rng)
        elif k == 1 and isinstance(v, dict) and v:
            sub = str(rng.choice(list(v)))
            v[sub] = weird_value(rng) if rng.uniform() < 0.5 else torch.tensor(float(rng.choice(WEIRD_NUMBERS)))
        elif k == 2 and isinstance(v, torch.Tensor) and v.numel():
            t = v.clone().double()
            t.view(-1)[rng.integers(t.numel())] = float(rng.choice(WEIRD_NUMBERS))
            doc[key] = t
        elif k == 3 and isinstance(v, torch.Tensor):
            doc[key] = v.to(rng.choice([torch.bool, torch.uint8, torch.complex64, torch.float16]))
        else:
            doc.pop(key)
    buf = io.BytesIO()
    torch.save(doc, buf)
    return buf.getvalue()


def listing(d: Path) -> list[str]:
    return sorted(p.relative_to(d).as_posix() for p in d.rglob("*"))


OUTCOMES: dict[str, int] = {}


def run_case(argv: list[str], out: Path, protect: dict[str, bytes]) -> str | None:
    before = listing(out)
    err = io.StringIO()
    stdout = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(stdout):
            rc = main(argv)
    except SystemExit as exc:
        return f"SystemExit {exc.code}: {err.getvalue()[-200:]!r}"
    except BaseException as exc:  # noqa: BLE001 - the fuzz reports whatever escapes main
        return f"TRACEBACK {type(exc).__name__}: {str(exc)[:200]}\n{traceback.format_exc()[-1500:]}"
    text = err.getvalue()
    OUTCOMES[f"{argv[0]} exit {rc}"] = OUTCOMES.get(f"{argv[0]} exit {rc}", 0) + 1
    if rc not in (0, 2):
        return f"exit {rc}: {text[-300:]!r}"
    if rc == 2:
        lines = text.splitlines()
        if len(lines) != 1 or not lines[0].startswith("error: "):
            return f"stderr not one error line: {text[-400:]!r}"
        if listing(out) != before:
            return f"files changed after error: {sorted(set(listing(out)) ^ set(before))}"
    for name, data in protect.items():
        if rc == 2 and (out / name).read_bytes() != data:
            return f"{name} changed after an error"
    return None


def check_output(kind: str, path: Path) -> str | None:
    """A successful run's output must read back with finite numbers."""
    from liptorch.io.meshes import read_lip_ply

    try:
        if kind == "lipply" and path.suffix == ".ply":
            a = read_lip_ply(path)
            if not np.isfinite(a["verts"]).all():
                return "lips PLY with non-finite vertices"
        if kind == "scanply":
            import trimesh
            m = trimesh.load(path, force="mesh", process=False)
            if len(m.faces) == 0 or not np.isfinite(m.vertices).all():
                return "scan output empty or non-finite"
    except Exception as exc:  # noqa: BLE001 - the fuzz reports what cannot be read back
        return f"output unreadable: {type(exc).__name__}: {exc}"
    return None


def main_fuzz() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", default="")
    ap.add_argument("--mem-gb", type=float, default=6.0)
    ap.add_argument("--keep-accepted", action="store_true", help="keep (and list) the cases that exited 0")
    args = ap.parse_args()
    resource.setrlimit(resource.RLIMIT_AS, (int(args.mem_gb * (1 << 30)),) * 2)
    rng = np.random.default_rng(args.seed)
    root = Path(tempfile.mkdtemp(prefix="fuzzgeo-"))
    base = root / "base"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["synth", "--seed", "1", "-o", str(base / "spk")]) == 0
        assert main(["fit", "--scan", str(base / "spk/scan.ply"), "--contours", str(base / "spk/contours.json"),
                     "-o", str(base / "speaker.pt")]) == 0
        assert main(["scan", str(base / "spk/gt.ply"), "-o", str(base / "range.npz"), "--dtheta-deg", "2",
                     "--dz-mm", "2", "--noise-mm", "0"]) == 0
    import trimesh
    ball = trimesh.creation.icosphere(subdivisions=1, radius=80.0)
    ball.export(base / "ball.ply", file_type="ply", encoding="ascii")
    ball.export(base / "ball_bin.ply", file_type="ply")
    ball.export(base / "ball.obj")
    doc = json.loads((base / "spk/contours.json").read_text())
    with np.load(base / "range.npz") as z:
        range_arrays = {k: z[k] for k in z.files}
    good_speaker = torch.load(base / "speaker.pt", weights_only=True)
    raw_speaker = (base / "speaker.pt").read_bytes()
    tex = (base / "spk/texture.png").read_bytes()
    c, scan = str(base / "spk/contours.json"), str(base / "spk/scan.ply")
    kinds = ["lips", "scan", "fit-scan", "fit-range", "fit-texture", "export", "args", "ict", "outputs", "ict-arrays"]
    if args.only:
        kinds = [k for k in kinds if k in args.only.split(",")]
    findings = []
    ict_arrays = None
    accepted = 0
    for i in range(args.n):
        kind = str(rng.choice(kinds))
        d = root / f"case{i:05d}"
        out = d / "out"
        out.mkdir(parents=True)
        protect = {"existing.ply": b"precious", "existing.pt": b"precious"}
        for k, v in protect.items():
            (out / k).write_bytes(v)
        target = out / ("existing.ply" if rng.uniform() < 0.5 else "new.ply")
        check = None
        if kind == "lips":
            (d / "c.json").write_bytes(mutate_contours(rng, doc))
            argv = ["lips", "--contours", str(d / "c.json"), "-o", str(target)]
            check = ("lipply", target)
        elif kind == "scan":
            src = str(rng.choice(["ball.ply", "ball_bin.ply", "ball.obj"]))
            raw = (base / src).read_bytes()
            data = mutate_obj(rng, raw.decode()) if src.endswith(".obj") else mutate_ply(rng, raw)
            (d / src).write_bytes(data)
            argv = ["scan", str(d / src), "-o", str(target), "--dtheta-deg", "4", "--dz-mm", "4"]
            check = ("scanply", target)
        elif kind == "fit-scan":
            raw = (base / "ball_bin.ply").read_bytes()
            (d / "s.ply").write_bytes(mutate_ply(rng, (base / "spk/scan.ply").read_bytes()) if rng.uniform() < 0.5
                                      else mutate_ply(rng, raw))
            argv = ["fit", "--scan", str(d / "s.ply"), "--contours", c, "-o", str(out / "existing.pt")]
        elif kind == "fit-range":
            (d / "r.npz").write_bytes(mutate_npz(rng, range_arrays))
            argv = ["fit", "--scan", str(d / "r.npz"), "--contours", c, "-o", str(out / "existing.pt")]
        elif kind == "fit-texture":
            (d / "t.png").write_bytes(mutate_bytes(rng, tex) if rng.uniform() < 0.7 else flip(rng, tex[:40]) + tex[40:])
            argv = ["fit", "--scan", scan, "--contours", c, "--texture", str(d / "t.png"), "-o", str(out / "existing.pt")]
        elif kind == "export":
            (d / "s.pt").write_bytes(mutate_speaker(rng, good_speaker, raw_speaker))
            argv = ["export", str(d / "s.pt"), "-o", str(target)]
            check = ("lipply", target)
        elif kind == "args":
            cmd = str(rng.choice(["lips", "scan", "synth", "fit"]))
            val = str(rng.choice(WEIRD_TEXT))
            if cmd == "lips":
                argv = ["lips", "--contours", c, str(rng.choice(["--depth-mm"])), val, "-o", str(target)]
                if rng.uniform() < 0.5:
                    argv.insert(-2, "--allow-any-depth")
            elif cmd == "scan":
                flag = str(rng.choice(["--dtheta-deg", "--dz-mm", "--noise-mm", "--seed", "--axis-origin",
                                       "--axis-direction", "--front"]))
                if flag in ("--axis-origin", "--axis-direction", "--front"):
                    val = ",".join(str(rng.choice(WEIRD_TEXT[:10])) for _ in range(3))
                argv = ["scan", str(base / "ball.ply"), flag, val, "-o", str(target)]
            elif cmd == "synth":
                flag = str(rng.choice(["--seed", "--noise-mm", "--postures"]))
                argv = ["synth", flag, val, "-o", str(out / "spk")]
            else:
                flag = str(rng.choice(["--depth-mm", "--scan-units", "--optimizer"]))
                argv = ["fit", "--scan", scan, "--contours", c, flag, val, "-o", str(out / "existing.pt")]
        elif kind == "ict-arrays":
            if ict_arrays is None:
                with np.load(ICT) as z:
                    ict_arrays = {k: z[k] for k in z.files}
            a = dict(ict_arrays)
            key = str(rng.choice(list(a)))
            arr = a[key]
            k = int(rng.integers(6))
            if k == 0 and arr.dtype.kind in "iu" and arr.size:
                arr = arr.copy()
                arr.flat[rng.integers(arr.size)] = int(rng.choice([-1, -10 ** 6, 10 ** 9, arr.max() + 1]))
            elif k == 1 and arr.dtype.kind == "f" and arr.size:
                arr = arr.copy()
                arr.flat[rng.integers(arr.size)] = float(rng.choice(WEIRD_NUMBERS))
            elif k == 2:
                arr = arr[: max(0, len(arr) // int(rng.integers(2, 5)))] if arr.ndim else arr
            elif k == 3:
                arr = np.zeros_like(arr)
            elif k == 4 and arr.ndim:
                arr = arr[rng.permutation(len(arr))]
            else:
                arr = arr.astype(str(rng.choice(["float32", "int64", "U3"]))) if arr.dtype.kind != "U" else np.array([], dtype="U1")
            a[key] = arr
            np.savez(d / "m.npz", **a)
            argv = ["ict", "--npz", str(d / "m.npz"), "-o", str(out / "f")]
        elif kind == "ict":
            if rng.uniform() < 0.5:
                name = str(rng.choice(["jawOpen", "mouthSmile", "mouthSmile_L", "x", ""]))
                argv = ["ict", "--npz", str(ICT), "--expr", f"{name}={rng.choice(WEIRD_TEXT)}", "-o", str(out / "f")]
            else:
                (d / "m.npz").write_bytes(mutate_bytes(rng, ICT.read_bytes()[:200000]))
                argv = ["ict", "--npz", str(d / "m.npz"), "-o", str(out / "f")]
        else:
            cmd = str(rng.choice(["lips", "scan", "export", "synth", "demo"]))
            name = str(rng.choice(["x" * int(rng.integers(200, 400)) + ".ply", "existing.ply/x.ply", "", ".", "..",
                                   "a/../existing.ply/b.ply", "x.PLY", "x.ply.", "x.npz", "-", "x\u00e9.ply", "/sys/x.ply",
                                   "/proc/x.ply", "/dev/null", "x.txt"]))
            o = name if name.startswith("/") else str(out / name) if name else ""
            argv = {"lips": ["lips", "--contours", c, "-o", o], "scan": ["scan", str(base / "ball.ply"), "-o", o,
                                                                         "--dtheta-deg", "4", "--dz-mm", "4"],
                    "export": ["export", str(base / "speaker.pt"), "-o", o], "synth": ["synth", "-o", o],
                    "demo": ["demo", "-o", o]}[cmd]
            if cmd == "demo":
                argv = None if not o or o.endswith((".mp4", ".mov")) else argv  # a valid demo takes a minute
        if argv is None:
            continue
        problem = run_case(argv, out, protect)
        if problem is None and check is not None and check[1].exists() and check[1].read_bytes() != b"precious":
            problem = check_output(*check)
        if problem:
            findings.append((i, kind, argv, problem))
            print(f"[{i}] {kind}: {problem.splitlines()[0]}\n    argv: {' '.join(argv)[:300]}", flush=True)
            if "TRACEBACK" in problem:
                print("    " + "\n    ".join(problem.splitlines()[-6:]), flush=True)
        elif args.keep_accepted and sum(v for k, v in OUTCOMES.items() if k.endswith("exit 0")) > accepted:
            print(f"[{i}] accepted {kind}: {' '.join(argv)[:200]}", flush=True)
        else:
            shutil.rmtree(d, ignore_errors=True)
        accepted = sum(v for k, v in OUTCOMES.items() if k.endswith("exit 0"))
    print("outcomes:", ", ".join(f"{k}: {v}" for k, v in sorted(OUTCOMES.items())))
    print(f"{len(findings)} findings in {args.n} cases (kept in {root})")
    return 1 if findings else 0


if __name__ == "__main__":
    sys.exit(main_fuzz())
