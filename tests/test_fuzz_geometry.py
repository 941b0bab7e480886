"""Malformed input to the geometry commands (lips, synth, scan, ict, fit, export, demo): issue 9, item 7.

Every case must end with exit status 2, exactly one line on stderr starting ``error: ``, no
traceback, the output folder's listing unchanged (no new file, no temporary) and an existing output
untouched.  The cases run in-process through ``liptorch.cli.main``; the signal cases (SIGINT,
SIGTERM, SIGKILL mid-run of ``fit`` and ``scan``) in subprocesses.
"""
from __future__ import annotations

import io
import json
import math
import os
import signal
import struct
import subprocess
import sys
import time
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from liptorch.cli import main

from conftest import ICT_NPZ, ROOT, analytic_contours_doc

SYS_DIR = Path("/sys")  # not writable, root included


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """Valid inputs: a synthetic speaker, its fitted speaker file, meshes and a range image."""
    d = tmp_path_factory.mktemp("fuzzbase")
    assert main(["synth", "--seed", "1", "-o", str(d / "spk")]) == 0
    assert main(["fit", "--scan", str(d / "spk" / "scan.ply"), "--contours", str(d / "spk" / "contours.json"),
                 "-o", str(d / "speaker.pt")]) == 0
    trimesh.creation.icosphere(subdivisions=2, radius=80.0).export(d / "ball.ply")
    assert main(["scan", str(d / "spk" / "gt.ply"), "-o", str(d / "range.npz"), "--dtheta-deg", "2",
                 "--dz-mm", "2", "--noise-mm", "0"]) == 0
    (d / "contours.json").write_text(json.dumps(analytic_contours_doc()))
    (d / "afile").write_bytes(b"not a folder")
    return d


def _listing(d: Path) -> list[str]:
    return sorted(p.relative_to(d).as_posix() for p in d.rglob("*"))


def _ply(verts, faces, header_counts=None, fmt="ascii") -> bytes:
    nv, nf = header_counts or (len(verts), len(faces))
    head = (f"ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {nf}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    if fmt != "ascii":
        body = np.asarray(verts, "<f4").tobytes() + b"".join(struct.pack("<Biii", 3, *f) for f in faces)
        return head + body
    return head + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in verts).encode() + \
        "".join(f"3 {a} {b} {c}\n" for a, b, c in faces).encode()


TET_V = [[0.0, 0.0, 80.0], [10.0, 0.0, 80.0], [0.0, 10.0, 80.0], [0.0, 0.0, 90.0]]
TET_F = [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]


def _npy_header(shape, descr="<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _zip(members: dict[str, bytes], deflate=False) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED if deflate else zipfile.ZIP_STORED) as zf:
        for k, v in members.items():
            zf.writestr(k, v)
    return buf.getvalue()


def _npz_bytes(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _crc_bad(data: bytes) -> bytes:
    b = bytearray(data)
    i = len(b) // 3
    b[i] ^= 0xFF
    return bytes(b)


def _png(width, height, idat=b"") -> bytes:
    def chunk(kind, payload):
        return struct.pack(">I", len(payload)) + kind + payload + struct.pack(">I", zlib.crc32(kind + payload))
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat or zlib.compress(b"\0" * 64)) + \
        chunk(b"IEND", b"")


def _rand(n=2000, seed=0) -> bytes:
    return np.random.default_rng(seed).bytes(n)


# --------------------------------------------------------------------------- contour files
def _doc(**changes):
    doc = analytic_contours_doc()
    for k, v in changes.items():
        doc[k] = v(doc) if callable(v) else v
    return doc


def _shuffled(doc):
    pts = doc["outer_upper"][1:-1]
    order = np.random.default_rng(3).permutation(len(pts))
    return [doc["outer_upper"][0]] + [pts[i] for i in order] + [doc["outer_upper"][-1]]


def _crossing(doc):
    p = list(doc["outer_upper"])
    n = len(p)
    a, b = n // 3, 2 * n // 3
    p[a], p[b] = p[b], p[a]  # a loop that crosses itself
    return p


def _folded(doc):
    """A Z-shaped fold: forward to 60 %, back to 40 % (0.15 mm higher), forward again (0.3 mm higher);
    it never crosses itself, so only the turning-back check refuses it."""
    ou = doc["outer_upper"]
    n = len(ou)
    i, j = int(0.6 * n), int(0.4 * n)
    back = [[p[0], p[1] + 0.15, p[2]] for p in reversed(ou[j:i])]
    return ou[:i] + back + [[p[0], p[1] + 0.3, p[2]] for p in ou[j:]]


def _collinear(_doc_):
    line = [[x, 0.0, 80.0] for x in np.linspace(-25, 25, 20).tolist()]
    return line


CONTOUR_CASES = {
    "random_bytes": _rand(),
    "empty": b"",
    "not_utf8": b'{"format": "liptorch-contours/1", "units": "\xff\xfe"}',
    "deep_nesting": b"[" * 100000 + b"]" * 100000,
    "digits_5000": b'{"format": "liptorch-contours/1", "units": "mm", "axis": {"origin": [' + b"9" * 5000 + b', 0, 0]}}',
    "list_doc": b"[1, 2, 3]",
    "units_list": json.dumps(_doc(units=["mm"])).encode(),
    "units_absurd": json.dumps(_doc(units="furlong")).encode(),
    "coords_1e30": json.dumps(_doc(outer_upper=lambda d: [[x * 1e30 for x in p] for p in d["outer_upper"]])).encode(),
    "coords_1e300_all": json.dumps(_doc(**{k: (lambda d, k=k: [[x * 1e300 for x in p] for p in d[k]])
                                           for k in ("outer_upper", "outer_lower", "inner_upper", "inner_lower")})).encode(),
    "coords_nan": json.dumps(_doc(inner_lower=lambda d: [[math.nan, 0, 0]] + d["inner_lower"][1:])).encode(),
    "coords_inf_literal": json.dumps(_doc()).replace('"inner_upper": [[', '"inner_upper": [[1e999, ').encode(),
    "axis_zero": json.dumps(_doc(axis={"origin": [0, 0, 0], "direction": [0, 0, 0]})).encode(),
    "axis_1e300": json.dumps(_doc(axis={"origin": [0, 0, 0], "direction": [0, 1e300, 1e300]})).encode(),
    "axis_nan": json.dumps(_doc(axis={"origin": [0, math.nan, 0], "direction": [0, 1, 0]})).encode(),
    "axis_origin_1e30": json.dumps(_doc(axis={"origin": [1e30, 0, 0], "direction": [0, 1, 0]})).encode(),
    "axis_string": json.dumps(_doc(axis={"origin": "here", "direction": [0, 1, 0]})).encode(),
    "front_scalar": json.dumps(_doc(axis={"origin": [0, 0, 0], "direction": [0, 1, 0], "front": 5})).encode(),
    "direction_scalar": json.dumps(_doc(axis={"origin": [0, 0, 0], "direction": 1})).encode(),
    "front_parallel": json.dumps(_doc(axis={"origin": [0, 0, 0], "direction": [0, 1, 0], "front": [0, 2, 0]})).encode(),
    "shuffled_outer": json.dumps(_doc(outer_upper=_shuffled)).encode(),
    "self_crossing_outer": json.dumps(_doc(outer_upper=_crossing)).encode(),
    "folded_outer": json.dumps(_doc(outer_upper=_folded)).encode(),
    "collinear_all": json.dumps(_doc(**{k: _collinear for k in
                                        ("outer_upper", "outer_lower", "inner_upper", "inner_lower")})).encode(),
    "inner_one_point": json.dumps(_doc(inner_upper=lambda d: [d["inner_upper"][len(d["inner_upper"]) // 2]] * 5)).encode(),
    "inner_on_outer": json.dumps(_doc(inner_upper=lambda d: d["outer_upper"], inner_lower=lambda d: d["outer_lower"])).encode(),
    "inner_swapped_open": json.dumps(dict(analytic_contours_doc(gap=8.0),
                                          inner_upper=analytic_contours_doc(gap=8.0)["inner_lower"],
                                          inner_lower=analytic_contours_doc(gap=8.0)["inner_upper"])).encode(),
    "texture_inf": json.dumps(_doc(texture={"theta_range_deg": [-1e999, 1e999], "z_range_mm": [-100, 100]})).encode(),
    "texture_list": json.dumps(_doc(texture=[1, 2])).encode(),
    "texture_z_zero_width": json.dumps(_doc(texture={"theta_range_deg": [-90, 90],
                                                     "z_range_mm": [0, 1e-300]})).encode(),
    "points_dicts": json.dumps(_doc(outer_lower=[{"x": 1}] * 5)).encode(),
    "format_missing": json.dumps({k: v for k, v in _doc().items() if k != "format"}).encode(),
}


# --------------------------------------------------------------------------- mesh files
MESH_CASES = {
    "random.ply": _rand(),
    "empty.ply": b"",
    "random.obj": _rand(seed=1),
    "not_utf8.obj": b"v 0 0 80\nv 10 0 80\nv 0 10 80\n# caf\xe9 \xff\nf 1 2 3\n",
    "negative_index.ply": _ply(TET_V, [[0, 1, 2], [0, -1, 3]]),
    "index_past_count.ply": _ply(TET_V, [[0, 1, 2], [0, 9, 3]]),
    "no_faces.ply": _ply(TET_V, []),
    "zero_area.ply": _ply([[1.0, 2.0, 80.0]] * 3, [[0, 1, 2]]),
    "header_1e11_ascii.ply": _ply(TET_V, TET_F, header_counts=(10 ** 11, 4)),
    "header_1e11_binary.ply": _ply(TET_V, TET_F, header_counts=(10 ** 11, 4), fmt="binary_little_endian"),
    "truncated_binary.ply": _ply(TET_V * 50, TET_F * 50, fmt="binary_little_endian")[:-700],
    "coords_1e30.ply": _ply([[x * 1e30 for x in v] for v in TET_V], TET_F),
    "coords_nan.ply": _ply([[math.nan, 0.0, 0.0]] + TET_V[1:], TET_F),
    "binary_stl_huge_count.stl": b"\0" * 80 + struct.pack("<I", 10 ** 9) + b"\0" * 100,
    "wrong_suffix.txt": _ply(TET_V, TET_F),
    "folder.ply": None,  # a directory
    # a face mesh in metres read as mm: it says so and how to say its units
    "metres.ply": _ply((trimesh.creation.icosphere(subdivisions=2, radius=0.08).vertices).tolist(),
                       trimesh.creation.icosphere(subdivisions=2).faces.tolist()),
}


# --------------------------------------------------------------------------- range images (.npz)
def _range_cases(base: Path) -> dict[str, bytes]:
    good = (base / "range.npz").read_bytes()
    with np.load(base / "range.npz") as z:
        arrays = {k: z[k] for k in z.files}
    return {
        "random": _rand(),
        "empty": b"",
        "truncated": good[: len(good) // 2],
        "crc_bad": _crc_bad(good),
        "object_array": _npz_bytes(**dict(arrays, r=np.array([{"a": 1}, None], dtype=object))),
        "header_1e11": _zip({"r.npy": _npy_header((10 ** 11,)) + b"\0" * 16,
                             "theta.npy": _npy_header((1,)) + b"\0" * 8}),
        "zip_bomb": _zip({"r.npy": _npy_header((3000, 1000)) + b"\0" * 24_000_000}, deflate=True),
        "r_1d": _npz_bytes(**dict(arrays, r=arrays["r"].ravel())),
        "r_inf": _npz_bytes(**dict(arrays, r=np.full_like(arrays["r"], np.inf))),
        "r_1e300": _npz_bytes(**dict(arrays, r=np.full_like(arrays["r"], 1e300))),
        "units_absurd": _npz_bytes(**dict(arrays, units=np.array("parsec"))),
        "axis_zero": _npz_bytes(**dict(arrays, axis_direction=np.zeros(3))),
        "theta_degrees": _npz_bytes(**dict(arrays, theta=np.degrees(arrays["theta"]))),
        "r_strings": _npz_bytes(**dict(arrays, r=np.array([["a", "b"], ["c", "d"]]))),
    }


# --------------------------------------------------------------------------- speaker files
class _Payload:
    """Unpickling this creates a file: it must never happen."""

    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (open, (self.target, "w"))


def _speaker_cases(base: Path, payload_target: Path) -> dict[str, bytes]:
    good_bytes = (base / "speaker.pt").read_bytes()
    good = torch.load(base / "speaker.pt", weights_only=True)

    def saved(obj) -> bytes:
        buf = io.BytesIO()
        torch.save(obj, buf)
        return buf.getvalue()

    def changed(**kv):
        doc = dict(good)
        for k, v in kv.items():
            doc[k] = v(doc) if callable(v) else v
        return saved(doc)

    nan_params = good["params"].clone()
    nan_params[5, 2] = math.nan
    nan_contour = {k: v.clone() for k, v in good["contours"].items()}
    nan_contour["outer_lower"][3, 1] = math.nan
    return {
        "random": _rand(),
        "empty": b"",
        "truncated": good_bytes[: len(good_bytes) // 2],
        "crc_bad": _crc_bad(good_bytes),
        "zip_not_torch": _zip({"hello.txt": b"hello"}),
        "wrong_structure_list": saved([1, 2, 3]),
        "format_tensor": changed(format=torch.zeros(3)),
        "version_tensor": changed(version=torch.ones(1)),
        "version_3": changed(version=3),
        "nan_params": changed(params=nan_params),
        "nan_contour": changed(contours=nan_contour),
        "zero_axis": changed(axis=lambda d: dict(d["axis"], direction=torch.zeros(3, dtype=torch.float64))),
        "params_1e30": changed(params=torch.full(good["params"].shape, 1e30, dtype=torch.float64)),
        "config_nan": changed(config=lambda d: dict(d["config"], blend_x=math.nan)),
        "params_shape": changed(params=torch.zeros(3, 6, dtype=torch.float64)),
        "params_dtype_bool": changed(params=torch.ones(good["params"].shape, dtype=torch.bool)),
        "params_list": changed(params=[[0.0] * 6] * 62),
        "contours_missing_key": changed(contours=lambda d: {k: v for k, v in d["contours"].items() if k != "inner_upper"}),
        "contour_1d": changed(contours=lambda d: dict(d["contours"], outer_upper=torch.zeros(5, dtype=torch.float64))),
        "config_huge_sections": changed(config=lambda d: dict(d["config"], n_upper=10 ** 9)),
        "config_tensor": changed(config=lambda d: dict(d["config"], depth_mm=torch.tensor(12.0))),
        "axis_not_dict": changed(axis=[0, 1, 2]),
        "texture_image_float": changed(texture_image=torch.zeros(4, 4, 3)),
        "pickle_payload": saved({"format": "liptorch-speaker", "version": 1, "evil": _Payload(str(payload_target))}),
    }


# --------------------------------------------------------------------------- the table
def _cases(base: Path, work: Path) -> list[tuple[str, list[str], dict[str, bytes | None]]]:
    """(id, argv with {OUT} for the output folder and {IN} for the input file, input files)."""
    spk = base / "spk"
    c, scan, tex, pt = spk / "contours.json", spk / "scan.ply", spk / "texture.png", base / "speaker.pt"
    long_name = "x" * 300
    cases = []
    for name, data in CONTOUR_CASES.items():
        cases.append((f"lips-contours-{name}", ["lips", "--contours", "{IN}", "-o", "{OUT}/existing.ply"],
                      {"c.json": data}))
    for name in ("shuffled_outer", "collinear_all", "inner_one_point", "coords_1e30", "random_bytes"):
        cases.append((f"fit-contours-{name}", ["fit", "--scan", str(scan), "--contours", "{IN}",
                                               "-o", "{OUT}/existing.pt"], {"c.json": CONTOUR_CASES[name]}))
    out_cases = {
        "folder": "{OUT}/adir", "parent_is_file": "{OUT}/existing.ply/x.ply", "sys": str(SYS_DIR / "x.ply"),
        "too_long": "{OUT}/" + long_name + ".ply", "suffix": "{OUT}/lips.txt", "no_suffix": "{OUT}/lips",
        "empty": "",
    }
    for name, o in out_cases.items():
        cases.append((f"lips-output-{name}", ["lips", "--contours", str(c), "-o", o], {}))
        cases.append((f"export-output-{name}", ["export", str(pt), "-o", o], {}))
        cases.append((f"scan-output-{name}", ["scan", str(base / "ball.ply"), "-o", o], {}))
    for arg in (["--depth-mm", "nan"], ["--depth-mm", "1e300", "--allow-any-depth"], ["--depth-mm", "abc"],
                ["--depth-mm", "-1", "--allow-any-depth"], ["--stage", "adapted"], ["--bogus"]):
        cases.append((f"lips-args-{'_'.join(arg)}", ["lips", "--contours", str(c), *arg, "-o", "{OUT}/existing.ply"], {}))
    # synth
    for name, args in {"postures_-1": ["--postures", "-1"], "postures_huge": ["--postures", "100000000"],
                       "postures_501": ["--postures", "501"],
                       "postures_1e9_text": ["--postures", "1e9"], "noise_1e9": ["--noise-mm", "1e9"],
                       "noise_nan": ["--noise-mm", "nan"], "noise_negative": ["--noise-mm", "-1"],
                       "seed_-1": ["--seed", "-1"]}.items():
        cases.append((f"synth-args-{name}", ["synth", *args, "-o", "{OUT}/spk"], {}))
    for name, o in {"file": "{OUT}/existing.ply", "under_file": "{OUT}/existing.ply/spk", "sys": str(SYS_DIR / "spk"),
                    "too_long": "{OUT}/" + long_name, "empty": ""}.items():
        cases.append((f"synth-output-{name}", ["synth", "-o", o], {}))
        cases.append((f"ict-output-{name}", ["ict", "--npz", str(ICT_NPZ), "-o", o], {}))
    # scan
    for name, data in MESH_CASES.items():
        cases.append((f"scan-mesh-{name}", ["scan", "{IN}", "-o", "{OUT}/existing.ply"], {name: data}))
    for name in ("negative_index.ply", "index_past_count.ply", "not_utf8.obj", "header_1e11_binary.ply",
                 "zero_area.ply", "random.ply"):
        cases.append((f"fit-scan-{name}", ["fit", "--scan", "{IN}", "--contours", str(c), "-o", "{OUT}/existing.pt"],
                      {name: MESH_CASES[name]}))
    ball = str(base / "ball.ply")
    for name, args in {"noise_1e9": ["--noise-mm", "1e9"], "dz_1e-5": ["--dz-mm", "1e-5"],
                       "dtheta_1e-4": ["--dtheta-deg", "1e-4"], "dtheta_0": ["--dtheta-deg", "0"],
                       "dz_nan": ["--dz-mm", "nan"], "axis_zero": ["--axis-direction", "0,0,0"],
                       "axis_nan": ["--axis-direction", "nan,1,0"], "axis_1e300": ["--axis-origin", "1e300,0,0"],
                       "front_parallel": ["--front", "0,1,0"], "axis_two_numbers": ["--axis-direction", "0,1"],
                       "seed_-1": ["--seed", "-1"]}.items():
        cases.append((f"scan-args-{name}", ["scan", ball, *args, "-o", "{OUT}/existing.ply"], {}))
    # range images as fit --scan
    for name, data in _range_cases(base).items():
        cases.append((f"fit-range-{name}", ["fit", "--scan", "{IN}", "--contours", str(c), "-o", "{OUT}/existing.pt"],
                      {"r.npz": data}))
    # fit outputs and texture
    fit = ["fit", "--scan", str(scan), "--contours", str(c)]
    for name, args in {"plot_txt": ["-o", "{OUT}/s.pt", "--plot", "{OUT}/fit.txt"],
                       "report_dir": ["-o", "{OUT}/s.pt", "--report", "{OUT}/adir"],
                       "report_sys": ["-o", "{OUT}/s.pt", "--report", str(SYS_DIR / "fit.json")],
                       "plot_too_long": ["-o", "{OUT}/s.pt", "--plot", "{OUT}/" + long_name + ".png"],
                       "output_txt": ["-o", "{OUT}/s.txt"], "output_dir": ["-o", "{OUT}/adir"],
                       "report_is_output": ["-o", "{OUT}/s.pt", "--report", "{OUT}/s.pt"],
                       "scan_units": ["-o", "{OUT}/s.pt", "--scan-units", "furlong"],
                       "depth_nan": ["-o", "{OUT}/s.pt", "--depth-mm", "nan"]}.items():
        cases.append((f"fit-output-{name}", [*fit, *args], {}))
    full = tex.read_bytes()
    for name, data in {"random": _rand(), "empty": b"", "truncated": full[: len(full) // 2],
                       "bomb_30000": _png(30000, 30000), "bad_idat": _png(8, 8, idat=b"garbage")}.items():
        cases.append((f"fit-texture-{name}", [*fit, "--texture", "{IN}", "-o", "{OUT}/existing.pt"],
                      {"t.png": data}))
    # ict
    for name, args in {"expr_1e9": ["--expr", "jawOpen=1e9"], "expr_-5": ["--expr", "jawOpen=-5"],
                       "expr_nan": ["--expr", "jawOpen=nan"], "expr_unknown": ["--expr", "jawOpn=0.5"],
                       "expr_twice": ["--expr", "jawOpen=0.5", "jawOpen=0.2"], "seed_-1": ["--seed", "-1"],
                       "expr_text": ["--expr", "jawOpen=wide"]}.items():
        cases.append((f"ict-args-{name}", ["ict", "--npz", str(ICT_NPZ), *args, "-o", "{OUT}/face"], {}))
    cases.append(("ict-args-neither", ["ict", "-o", "{OUT}/face"], {}))
    ict_bytes = {"random": _rand(), "truncated": b"PK\x03\x04" + _rand(500),
                 "object_array": _npz_bytes(faces=np.array([None, {"x": 1}], dtype=object)),
                 "header_1e11": _zip({"faces.npy": _npy_header((10 ** 11, 3), "<i8") + b"\0" * 24}),
                 "missing_arrays": _npz_bytes(faces=np.zeros((2, 3), np.int64)),
                 "faces_float": _npz_bytes(faces=np.zeros((2, 3)), neutral=np.zeros((3, 3)),
                                           identity_modes=np.zeros((1, 3, 3)), expression_modes=np.zeros((1, 3, 3)),
                                           expression_names=np.array(["a"]), landmarks68=np.zeros(68, np.int64),
                                           regions=np.array([[0, 3]]), region_names=np.array(["face"])),
                 "names_0d": _npz_bytes(faces=np.zeros((2, 3), np.int64), neutral=np.zeros((3, 3)),
                                        identity_modes=np.zeros((1, 3, 3)), expression_modes=np.zeros((1, 3, 3)),
                                        expression_names=np.array("a"), landmarks68=np.zeros(68, np.int64),
                                        regions=np.array([[0, 3]]), region_names=np.array(["face"]))}
    for name, data in ict_bytes.items():
        cases.append((f"ict-npz-{name}", ["ict", "--npz", "{IN}", "-o", "{OUT}/face"], {"m.npz": data}))
    # export
    for name, data in _speaker_cases(base, work / "PWNED").items():
        cases.append((f"export-speaker-{name}", ["export", "{IN}", "-o", "{OUT}/existing.ply"], {"s.pt": data}))
    # demo: its output paths
    for name, o in {"folder": "{OUT}/adir", "suffix": "{OUT}/demo.txt", "sys": str(SYS_DIR / "demo.mp4"),
                    "too_long": "{OUT}/" + long_name + ".mp4", "work_is_file": "{OUT}/w/demo.mp4",
                    "parent_is_file": "{OUT}/existing.ply/demo.mp4"}.items():
        cases.append((f"demo-output-{name}", ["demo", "-o", o], {}))
    return cases


@pytest.fixture(scope="module")
def table(base, tmp_path_factory):
    work = tmp_path_factory.mktemp("fuzzwork")
    return {c[0]: c for c in _cases(base, work)}, work


@pytest.mark.slow
def test_malformed_inputs_are_one_line_errors(table, tmp_path, capsys):
    cases, work = table
    failures = []
    for case_id, argv, inputs in cases.values():
        d = tmp_path / case_id
        out = d / "out"
        out.mkdir(parents=True)
        (out / "adir").mkdir()
        (out / "w").mkdir()
        (out / "w" / "demo").write_bytes(b"a file where demo/ must go")
        existing = {"existing.ply": b"precious ply", "existing.pt": b"precious pt"}
        for k, v in existing.items():
            (out / k).write_bytes(v)
        infile = None
        for name, data in inputs.items():
            infile = d / name
            if data is None:
                infile.mkdir()
            else:
                infile.write_bytes(data)
        args = [a.replace("{OUT}", str(out)).replace("{IN}", str(infile)) for a in argv]
        before = _listing(out)
        capsys.readouterr()
        try:
            rc = main(args)
        except SystemExit as exc:  # argparse must not exit on its own
            rc = f"SystemExit({exc.code})"
        err = capsys.readouterr().err
        lines = err.splitlines()
        problems = []
        if rc != 2:
            problems.append(f"exit {rc}")
        if len(lines) != 1 or not lines[0].startswith("error: "):
            problems.append(f"stderr {err[-300:]!r}")
        if "Traceback" in err:
            problems.append("traceback")
        if _listing(out) != before:
            problems.append(f"files {sorted(set(_listing(out)) ^ set(before))}")
        for k, v in existing.items():
            if (out / k).read_bytes() != v:
                problems.append(f"{k} changed")
        if problems:
            failures.append(f"{case_id}: {'; '.join(problems)}")
    assert not (work / "PWNED").exists(), "a pickle payload ran"
    assert not failures, "\n".join(failures)
    assert len(cases) > 150


# --------------------------------------------------------------------------- signals
def _cli(*args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "liptorch.cli", *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _nonempty(path: str) -> bool:
    try:
        return any(True for _ in os.scandir(path))
    except FileNotFoundError:  # removed between the two looks
        return False


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.slow
def test_signals_mid_run_leave_no_finished_file(base, tmp_path):
    """fit (Nelder–Mead, many seconds: signalled once it has worked 3.5 s of CPU) and scan (signalled
    while it writes its output), each under SIGINT, SIGTERM and SIGKILL, all six at once: no output
    file; SIGINT/SIGTERM print one line and exit 130/143, no traceback; a killed run's temporary is
    swept by the next run writing there."""
    from liptorch.io import outputs as fileio

    spk = base / "spk"
    runs = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        for cmd in ("fit", "scan"):
            d = tmp_path / f"{cmd}-{sig.name}"
            d.mkdir()
            if cmd == "fit":
                p = _cli("fit", "--scan", str(spk / "scan.ply"), "--contours", str(spk / "contours.json"),
                         "--optimizer", "nelder-mead", "-o", str(d / "s.pt"), "--report", str(d / "fit.json"),
                         cwd=tmp_path)
            else:
                p = _cli("scan", str(spk / "gt.ply"), "-o", str(d / "scan.ply"), "--dtheta-deg", "0.3",
                         "--dz-mm", "0.3", cwd=tmp_path)
            runs[(cmd, sig)] = (p, d)
    pending = dict(runs)
    deadline = time.monotonic() + 90
    while pending and time.monotonic() < deadline:
        for (cmd, sig), (p, d) in list(pending.items()):
            assert p.poll() is None, f"{cmd} finished before it could be signalled with {sig.name}"
            # scan: its output is being written (a hidden temporary folder holding the file; the
            # output check's own writability probe is an empty folder that comes and goes first)
            ready = _cpu_s(p.pid) > 3.5 if cmd == "fit" else any(
                e.name.startswith(fileio.TMP_PREFIX) and e.is_dir() and _nonempty(e.path)
                for e in os.scandir(d))
            if ready:
                p.send_signal(sig)
                del pending[(cmd, sig)]
        time.sleep(0.002)
    for p, _ in pending.values():
        p.kill()
    assert not pending, f"never ready: {sorted(pending)}"
    for (cmd, sig), (p, d) in runs.items():
        _, err = p.communicate(timeout=90)
        expected = {signal.SIGINT: 130, signal.SIGTERM: 143, signal.SIGKILL: -9}[sig]
        assert p.returncode == expected, (cmd, sig.name, p.returncode, err[-2000:])
        assert "Traceback" not in err, (cmd, sig.name, err[-2000:])
        if sig != signal.SIGKILL:
            assert err.count("\n") == 1 and err.startswith("error: interrupted"), (cmd, sig.name, err)
            assert os.listdir(d) == [], (cmd, sig.name, os.listdir(d))
        assert [q.name for q in d.glob("*") if not q.name.startswith(".")] == [], (cmd, sig.name, os.listdir(d))
    # the killed scan left its hidden temporary; the next run writing there sweeps it
    d = runs[("scan", signal.SIGKILL)][1]
    assert [e for e in os.listdir(d) if e.startswith(fileio.TMP_PREFIX)]
    nxt = _cli("lips", "--contours", str(spk / "contours.json"), "-o", str(d / "lips.ply"), cwd=tmp_path)
    assert nxt.wait(timeout=60) == 0
    assert os.listdir(d) == ["lips.ply"]


# --------------------------------------------------------------------------- several outputs: all or none
def test_fit_whose_last_output_fails_writes_none(base, tmp_path, monkeypatch, capsys):
    from liptorch.fitting import plot as fitplot
    from liptorch.errors import RenderError

    def broken_plot(path, *args, **kwargs):
        raise RenderError("plot: the figure could not be drawn")

    monkeypatch.setattr(fitplot, "plot_fit", broken_plot)
    spk = base / "spk"
    rc = main(["fit", "--scan", str(spk / "scan.ply"), "--contours", str(spk / "contours.json"),
               "-o", str(tmp_path / "s.pt"), "--report", str(tmp_path / "fit.json"), "--plot", str(tmp_path / "fit.png")])
    assert rc == 2 and capsys.readouterr().err.startswith("error: plot:")
    assert _listing(tmp_path) == []  # the speaker file and the report were not left behind


def test_synth_whose_last_output_fails_writes_none(tmp_path, monkeypatch, capsys):
    from liptorch.io import postureset as postures
    from liptorch.errors import FrameInputError

    def broken_save(ps, path):
        raise FrameInputError("postures: could not be saved")

    monkeypatch.setattr(postures, "save_postures", broken_save)
    assert main(["synth", "--seed", "2", "--postures", "2", "-o", str(tmp_path / "a" / "spk")]) == 2
    assert capsys.readouterr().err.startswith("error: postures:")
    assert _listing(tmp_path) == []  # nor the folders it created


def test_the_last_bad_inputs_say_what_is_wrong(base, tmp_path, capsys):
    """The four inputs a held-out fuzz still let through, each with its own words: an ICT
    model whose expression names are a 0-d array, a texture z range 1e-300 mm wide, and a mesh
    in metres (scan without --units says so; --units m and --units auto read it; fit spells it
    --units too, --scan-units kept as its alias).  Probe: without the checks the first is a
    TypeError traceback, the second is accepted and the third says "expected at least a 2 × 2
    grid"."""
    from liptorch.cli import build_parser

    m = tmp_path / "m.npz"
    m.write_bytes(_cases_by_id(base, tmp_path)["ict-npz-names_0d"][2]["m.npz"])
    assert main(["ict", "--npz", str(m), "-o", str(tmp_path / "face")]) == 2
    err = capsys.readouterr().err.strip()
    assert "expression_names must be a 1-D array of names, got shape ()" in err and "\n" not in err
    c = tmp_path / "c.json"
    c.write_bytes(CONTOUR_CASES["texture_z_zero_width"])
    assert main(["lips", "--contours", str(c), "-o", str(tmp_path / "l.ply")]) == 2
    err = capsys.readouterr().err.strip()
    assert "texture: expected ranges at least 0.001° and 0.001 mm wide" in err and "\n" not in err
    mesh = tmp_path / "metres.ply"
    mesh.write_bytes(MESH_CASES["metres.ply"])
    scan = ["scan", str(mesh), "--dtheta-deg", "4", "--dz-mm", "4", "--noise-mm", "0"]
    assert main([*scan, "-o", str(tmp_path / "r.npz")]) == 2
    err = capsys.readouterr().err.strip()
    assert "looks like metres" in err and "--units m" in err and "\n" not in err, err
    assert not (tmp_path / "r.npz").exists()
    for units in ("m", "auto"):
        assert main([*scan, "--units", units, "-o", str(tmp_path / f"r_{units}.npz")]) == 0
        with np.load(tmp_path / f"r_{units}.npz") as z:  # an 80 mm ball: the rays hit at 80 mm
            assert np.nanmax(z["r"]) == pytest.approx(80.0, abs=1.0)
    p = build_parser()
    for flag in ("--units", "--scan-units"):
        a = p.parse_args(["fit", "--scan", "s.ply", "--contours", "c.json", "-o", "s.pt", flag, "cm"])
        assert a.scan_units == "cm"


def _cases_by_id(base, work):
    return {c[0]: c for c in _cases(base, work)}
