"""The native animation kernel (liptorch/csrc/lipanim.c) against the PyTorch reference."""
from __future__ import annotations

import logging
import os
import subprocess
import sys

import pytest
import torch

from liptorch import native
from liptorch.animate import LipAnimator
from liptorch.errors import ConfigError
from liptorch.model import LipConfig, default_params

from conftest import ict_animation_rig, require_native

FIELDS = ("verts", "flagged", "corrected", "penetration_before", "penetration_after")


def _both(an: LipAnimator, co: torch.Tensor):
    old = an.backend
    try:
        an.backend = "torch"
        ref = an(co)
        an.backend = "native"
        nat = an(co)
    finally:
        an.backend = old
    return ref, nat


def _assert_same(ref, nat, atol=1e-9):
    torch.testing.assert_close(nat.verts, ref.verts, atol=atol, rtol=0)
    for f in ("flagged", "corrected"):
        assert torch.equal(getattr(nat, f), getattr(ref, f)), f
    for f in ("penetration_before", "penetration_after"):
        torch.testing.assert_close(getattr(nat, f), getattr(ref, f), atol=atol, rtol=0)


@pytest.fixture(scope="module")
def ict_rig():
    r = ict_animation_rig(5)
    return LipAnimator(r["fit"].params, LipConfig(), r["contours"].frame, r["motion"]), r["motion"]


@pytest.fixture(scope="module")
def synth_rig():
    from liptorch.contours import contours_from_dict
    from liptorch.motion import fit_motion
    from liptorch.synth import SpeakerParams, make_speaker, synth_postures

    motion = fit_motion(synth_postures(1, 30), 8)
    contours = contours_from_dict(make_speaker(SpeakerParams.from_seed(1)).contours)
    return contours, motion


def _random_coeffs(motion, T, scale=1.0, seed=0, dtype=torch.float64):
    gen = torch.Generator().manual_seed(seed)
    P = motion.n_components
    sd = motion.explained_variance[:P].double().sqrt()
    return (torch.randn(T, P, generator=gen, dtype=torch.float64) * sd * scale).to(dtype)


def test_native_equals_torch_ict_float64(ict_rig):
    """Random ICT frames, many in contact: same vertices (1e-9 mm), flags, corrected sections and
    penetrations as the PyTorch reference."""
    require_native()
    an, motion = ict_rig
    co = _random_coeffs(motion, 1500, 0.9)
    ref, nat = _both(an, co)
    assert int((ref.penetration_before > 0).sum()) > 100  # contact is exercised
    assert int(ref.flagged.flatten(1).any(1).sum()) > int((ref.penetration_before > 0).sum())
    _assert_same(ref, nat)


def test_native_equals_torch_synthetic_and_other_layout(synth_rig):
    """The synthetic speaker (other contour sizes), with the default layout and with a
    non-default one (sections, samples, resampling, smoothing, iterations, passes, tolerance).

    The synthetic mouth is mirror-symmetric, so with an odd number of sections on a lip its middle section's nearest
    inner-contour point is an exact tie between two mirrored points, which rounding breaks either
    way; the layout here keeps both lips even."""
    require_native()
    contours, motion = synth_rig
    co = _random_coeffs(motion, 800, 1.0, seed=1)
    for cfg, kw in ((LipConfig(), {}),
                    (LipConfig(n_upper=28, n_lower=16, upper_density=0.3, lower_density=0.2, samples=11,
                               visible_samples=5, resample=47, smooth_passes=2, turn_iters=3, blend_x=0.2,
                               depth_mm=15.0), {"contact_passes": 2, "contact_tol_mm": 0.02})):
        an = LipAnimator(default_params(cfg), cfg, contours.frame, motion, **kw)
        ref, nat = _both(an, co)
        assert int(ref.corrected.any(1).sum()) > 20
        _assert_same(ref, nat)


def test_native_float32_close_to_torch(ict_rig):
    """float32 in, float32 out; the kernel computes in float64, so it is the more accurate one."""
    require_native()
    an, motion = ict_rig
    co = _random_coeffs(motion, 400, 0.9, seed=2)
    exact = _both(an, co)[1]
    ref, nat = _both(an, co.float())
    assert nat.verts.dtype == torch.float32 and nat.penetration_after.dtype == torch.float32
    err_nat = (nat.verts.double() - exact.verts).abs().max()
    err_ref = (ref.verts.double() - exact.verts).abs().max()
    assert err_nat < 1e-4 < err_ref  # float32 rounding of the output only
    assert float((nat.penetration_after - exact.penetration_after.float()).abs().max()) < 1e-5


def test_native_threads_chunks_and_frames_agree(ict_rig):
    """1 or 2 threads, any chunk size, frame by frame: the same numbers, bit for bit."""
    require_native()
    an, motion = ict_rig
    co = _random_coeffs(motion, 300, 0.9, seed=3)
    an.backend = "native"
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = an(co)
        torch.set_num_threads(2)
        two = an(co)
        an.chunk = 7
        chunked = an(co)
        frames = [an(co[k:k + 1]) for k in range(0, 300, 37)]
    finally:
        torch.set_num_threads(threads)
        an.chunk, an.backend = 2048, "auto"
    for f in FIELDS:
        assert torch.equal(getattr(one, f), getattr(two, f)), f
        assert torch.equal(getattr(one, f), getattr(chunked, f)), f
        for i, k in enumerate(range(0, 300, 37)):
            assert torch.equal(getattr(one, f)[k:k + 1], getattr(frames[i], f)), (f, k)


def test_contact_off_matches(ict_rig):
    require_native()
    an, motion = ict_rig
    co = _random_coeffs(motion, 200, 0.9, seed=4)
    an.contact = False
    try:
        ref, nat = _both(an, co)
    finally:
        an.contact = True
    _assert_same(ref, nat)
    assert not nat.corrected.any() and not nat.flagged.any() and not nat.penetration_before.any()


def test_backend_selection(ict_rig):
    require_native()
    an, motion = ict_rig
    co = _random_coeffs(motion, 3, 0.5)
    assert an.native_reason(co) is None
    grad = co.clone().requires_grad_(True)
    assert "grad" in an.native_reason(grad)
    assert "dtype" in an.native_reason(co.half())
    with torch.no_grad():
        assert an.native_reason(grad) is None  # no graph is built: the kernel may run
    an.backend = "native"
    try:
        with pytest.raises(ConfigError, match="^backend: expected the native kernel to apply, got: coeffs require grad"):
            an(grad)
        with pytest.raises(ConfigError, match="backend: .*dtype torch.bfloat16"):
            an(co.bfloat16())
    finally:
        an.backend = "auto"
    out = an(grad)  # auto: the PyTorch path, differentiable
    assert out.verts.requires_grad
    with pytest.raises(ConfigError, match="^backend: expected one of auto, native, torch, got 'cuda'$"):
        LipAnimator(an.params[:, :6], an.config, None, motion, backend="cuda")
    bad = co.clone()
    bad[1, 3] = float("nan")
    with pytest.raises(ConfigError, match="^coeffs: expected finite values, got NaN/inf in frame 1$"):
        an(bad)


def test_unavailable_kernel_falls_back(ict_rig, tmp_path, monkeypatch, caplog):
    """No compiler, or a failing one: auto uses PyTorch with one warning; backend="native" is a
    one-line error."""
    an, motion = ict_rig
    co = _random_coeffs(motion, 4, 0.5)
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("LIPTORCH_CACHE_DIR", str(tmp_path / "cache"))
    native.reset()
    try:
        with caplog.at_level(logging.WARNING, logger="liptorch.native"):
            res = an(co)
        assert "no C compiler" in caplog.text and "PyTorch path" in caplog.text
        an.backend = "torch"
        torch.testing.assert_close(res.verts, an(co).verts, atol=0, rtol=0)
        an.backend = "native"
        with pytest.raises(ConfigError, match="^backend: expected the native kernel to apply, got: no C compiler"):
            an(co)
        monkeypatch.setenv("CC", "false")  # a "compiler" that fails every build
        native.reset()
        with pytest.raises(ConfigError, match="^backend: expected the native kernel to apply, got: the build with "
                                              ".*false failed"):
            an(co)
        assert not list((tmp_path / "cache").glob("*"))  # no half-built library left behind
        monkeypatch.setenv("LIPTORCH_NATIVE", "0")
        monkeypatch.delenv("CC")
        native.reset()
        with pytest.raises(ConfigError, match="switched off by LIPTORCH_NATIVE=0"):
            an(co)
    finally:
        an.backend = "auto"
        native.reset()


def test_build_into_cache_is_atomic(tmp_path):
    """A fresh cache directory gets exactly one finished library and no temporary files, also
    when two processes build at once."""
    require_native()
    env = {**os.environ, "LIPTORCH_CACHE_DIR": str(tmp_path)}
    code = "from liptorch import native; k = native.load(); assert k is not None; print(k.path)"
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    paths = {p.communicate(timeout=300)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs)
    files = sorted(f.name for f in tmp_path.iterdir())
    assert len(paths) == 1 and files == [os.path.basename(paths.pop())]


ASAN_SCRIPT = r'''
import ctypes, sys, torch
from liptorch import native
from liptorch.animate import LipAnimator
from liptorch.contours import contours_from_dict
from liptorch.model import LipConfig, default_params
from liptorch.motion import fit_motion
from liptorch.synth import SpeakerParams, make_speaker, synth_postures

lib = ctypes.CDLL(sys.argv[1])
lib.lipanim_run.restype = ctypes.c_int
lib.lipanim_run.argtypes = native.load().lib.lipanim_run.argtypes
kernel = native.Kernel(lib, None, ["-fopenmp"])
motion = fit_motion(synth_postures(2, 20), 6)
contours = contours_from_dict(make_speaker(SpeakerParams.from_seed(2)).contours)
gen = torch.Generator().manual_seed(0)
co = torch.randn(300, 6, generator=gen, dtype=torch.float64) * motion.explained_variance[:6].double().sqrt()
for cfg in (LipConfig(), LipConfig(n_upper=4, n_lower=2, samples=4, visible_samples=2, resample=8, smooth_passes=0,
                                   turn_iters=1),
            LipConfig(n_upper=120, n_lower=90, samples=40, visible_samples=20, resample=300)):
    an = LipAnimator(default_params(cfg), cfg, contours.frame, motion, backend="torch")
    rig = native.NativeRig(an)
    for contact in (True, False):
        an.contact = contact
        ref = an(co)
        for dt in (torch.float64, torch.float32):
            out = rig.run(kernel, co.to(dt), contact, 2)
            err = float((out[0].double() - ref.verts).abs().max())
            assert err < (1e-9 if dt == torch.float64 else 1e-3), (cfg, contact, dt, err)
            assert torch.equal(out[2], ref.corrected) or dt == torch.float32
print("clean")
'''


def test_kernel_memory_safe_under_asan(tmp_path):
    """The kernel built with AddressSanitizer and UBSan, on three layouts (tiny, default, large),
    both dtypes, contact on and off: no memory error, no undefined behaviour, same results."""
    require_native()
    import shutil

    gcc = shutil.which("gcc")
    libasan = subprocess.run([gcc, "-print-file-name=libasan.so"], capture_output=True, text=True).stdout.strip() if gcc else ""
    libubsan = subprocess.run([gcc, "-print-file-name=libubsan.so"], capture_output=True, text=True).stdout.strip() if gcc else ""
    if not (gcc and os.path.isabs(libasan) and os.path.isabs(libubsan)):
        pytest.skip("gcc with AddressSanitizer not available")
    so = tmp_path / "lipanim_asan.so"
    build = subprocess.run([gcc, "-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=undefined",
                            "-fno-omit-frame-pointer", "-fopenmp", "-fPIC", "-shared", "-o", str(so), str(native.SRC),
                            "-lm"], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    script = tmp_path / "asan_run.py"
    script.write_text(ASAN_SCRIPT)
    env = {**os.environ, "LD_PRELOAD": f"{libasan}:{libubsan}", "ASAN_OPTIONS": "detect_leaks=0",
           "UBSAN_OPTIONS": "print_stacktrace=1"}
    run = subprocess.run([sys.executable, str(script), str(so)], capture_output=True, text=True, env=env, timeout=600)
    assert run.returncode == 0 and "clean" in run.stdout, run.stderr[-3000:]


def test_concurrent_calls(ict_rig):
    """ctypes releases the GIL: Python threads may run the kernel at once, with and without
    contact, and each gets its own answer."""
    import threading

    require_native()
    an, motion = ict_rig
    co = _random_coeffs(motion, 500, 0.9, seed=5)
    rig, kernel = native.NativeRig(an), native.load()
    want = {c: rig.run(kernel, co, c, 1) for c in (True, False)}
    got = {}
    threads = [threading.Thread(target=lambda i=i: got.__setitem__(i, rig.run(kernel, co, i % 2 == 0, 2)))
               for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i in range(6):
        for a, b in zip(got[i], want[i % 2 == 0]):
            assert torch.equal(a, b)
