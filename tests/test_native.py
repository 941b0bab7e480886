"""The native animation kernel (liptorch/animation/csrc/lipanim.c) against the PyTorch reference."""
from __future__ import annotations

import ctypes
import logging
import os
import subprocess
import sys

import pytest
import torch

from liptorch.animation import native
from liptorch.animation.animator import LipAnimator
from liptorch.errors import ConfigError
from liptorch.geometry.model import LipConfig, default_params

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
    from liptorch.geometry.contours import contours_from_dict
    from liptorch.motion.pca import fit_motion
    from liptorch.sources.synth import SpeakerParams, make_speaker, synth_postures

    motion = fit_motion(synth_postures(1, 30), 8)
    contours = contours_from_dict(make_speaker(SpeakerParams.from_seed(1)).contours)
    return contours, motion


def _random_coeffs(motion, T, scale=1.0, seed=0, dtype=torch.float64):
    gen = torch.Generator().manual_seed(seed)
    P = motion.n_components
    sd = motion.explained_variance[:P].double().sqrt()
    return (torch.randn(T, P, generator=gen, dtype=torch.float64) * sd * scale).to(dtype)


@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
def test_native_float32_close_to_torch(ict_rig):
    """float32 in, float32 out; the kernel computes in float64, so its float32 output is the
    float64 result on the same (float32) coefficients, rounded once: bit for bit.  The PyTorch
    float32 path, which computes in float32, stays within 0.05 mm of it (measured 0.0025 mm before
    the slice separation, 0.022 mm with it: the separation's lateral bins pick up the float32
    rounding of the section geometry where the lips touch on a slope), with the same flags.  Each bound is its own (probed: the native output
    rounded through bfloat16 fails the first, a 0.02 mm shift of the reference fails the second)."""
    require_native()
    an, motion = ict_rig
    co = _random_coeffs(motion, 400, 0.9, seed=2).float()
    exact_ref, exact = _both(an, co.double())  # float64 on exactly the float32 coefficients
    _assert_same(exact_ref, exact)
    ref, nat = _both(an, co)
    assert nat.verts.dtype == torch.float32 and nat.penetration_after.dtype == torch.float32
    assert torch.equal(nat.verts, exact.verts.float())
    for f in ("penetration_before", "penetration_after"):
        assert torch.equal(getattr(nat, f), getattr(exact, f).float()), f
    for f in ("flagged", "corrected"):
        assert torch.equal(getattr(nat, f), getattr(exact, f)), f
    assert float((ref.verts.double() - exact.verts).abs().max()) < 0.05
    assert float((ref.penetration_after.double() - exact.penetration_after).abs().max()) < 0.05


@pytest.mark.slow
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
        with caplog.at_level(logging.WARNING, logger="liptorch.animation.native"):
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


@pytest.mark.slow
def test_build_into_cache_is_atomic(tmp_path):
    """A fresh cache directory gets exactly one finished library and no temporary files, also
    when two processes build at once."""
    require_native()
    env = {**os.environ, "LIPTORCH_CACHE_DIR": str(tmp_path)}
    code = "from liptorch.animation import native; k = native.load(); assert k is not None; print(k.path)"
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True)
             for _ in range(2)]
    paths = {p.communicate(timeout=300)[0].strip() for p in procs}
    assert all(p.returncode == 0 for p in procs)
    files = sorted(f.name for f in tmp_path.iterdir())
    assert len(paths) == 1 and files == [os.path.basename(paths.pop())]


ASAN_SCRIPT = r'''
import ctypes, sys, torch
from liptorch.animation import native
from liptorch.animation.animator import LipAnimator
from liptorch.geometry.contours import contours_from_dict
from liptorch.geometry.model import LipConfig, default_params
from liptorch.motion.pca import fit_motion
from liptorch.sources.synth import SpeakerParams, make_speaker, synth_postures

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
        # float32 in: compared with the reference on the same (float32-rounded) coefficients,
        # which the kernel computes in float64: the same corrected sections, vertices within
        # rounding to float32 (half an ulp of 128 mm, 3.8e-6)
        ref32 = an(co.float().double())
        for dt, want in ((torch.float64, ref), (torch.float32, ref32)):
            out = rig.run(kernel, co.to(dt), contact, 2)
            if contact:  # the animator's last step on both backends (animation/separation.py),
                # on the kernel's float64 output as LipAnimator runs it
                from liptorch.animation.animator import AnimationResult
                out64 = rig.run(kernel, co.to(dt).double(), contact, 2)
                assert float((out[0].double() - out64[0]).abs().max()) < 4e-6
                out = an._separate(AnimationResult(*out64))
                out = (out.verts, out.flagged, out.corrected)
            err = float((out[0].double() - want.verts).abs().max())
            assert err < (1e-9 if dt == torch.float64 else 4e-6), (cfg, contact, dt, err)
            assert torch.equal(out[1], want.flagged), (cfg, contact, dt)
            assert torch.equal(out[2], want.corrected), (cfg, contact, dt)
print("clean")
'''


@pytest.mark.slow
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


@pytest.mark.slow
def test_rig_follows_config_and_buffer_changes(synth_rig):
    """The native rig is rebuilt when anything it was built from changes: a config field changed
    after a native call (smooth_passes, turn_iters, smooth_max_shift_mm), the contact settings,
    or a buffer changed in place.  Before the rig was keyed by its config, changing
    smooth_passes after one native call left native 0.2 mm away from torch."""
    require_native()
    contours, motion = synth_rig
    co = _random_coeffs(motion, 300, 1.0, seed=6)
    cfg = LipConfig()
    an = LipAnimator(default_params(cfg), cfg, contours.frame, motion)
    _assert_same(*_both(an, co))
    for name, value in (("smooth_passes", 3), ("turn_iters", 1), ("smooth_max_shift_mm", 0.6)):
        before = _both(an, co)[1].verts
        setattr(an.config, name, value)
        ref, nat = _both(an, co)
        assert float((ref.verts - before).abs().max()) > 1e-3, name  # the change matters
        _assert_same(ref, nat)
    an.contact_passes, an.contact_tol_mm = 1, 0.05
    _assert_same(*_both(an, co))
    with torch.no_grad():
        an.ab_fit.mul_(1.01)  # in place: same storage, new version
    _assert_same(*_both(an, co))


def test_rig_refuses_buffers_that_do_not_match_the_config(synth_rig):
    """A layout change after building the animator would make the kernel index past its
    buffers: refused with a one-line error instead."""
    require_native()
    contours, motion = synth_rig
    cfg = LipConfig()
    an = LipAnimator(default_params(cfg), cfg, contours.frame, motion, backend="native")
    an.config.samples = 20
    with pytest.raises(ConfigError, match=r"^config: expected the animator's ab_fit buffer to match its config, "
                                          r"shape \(62, 20, 2\), got \(62, 16, 2\)"):
        an(_random_coeffs(motion, 2))


def _wrong_layouts():
    base = list(native._Rig._fields_)
    i = [n for n, _ in base].index("tol")
    swapped = base[:i] + [("tol", ctypes.c_float)] + base[i + 1:]  # a field of the wrong type
    dropped = base[:-1]  # the last pointer missing
    renamed = [("n_outer" if n == "n_ou" else n, t) for n, t in base]
    extra = base + [("spare", ctypes.c_int32)]
    return {name: type(name, (ctypes.Structure,), {"_fields_": f})
            for name, f in (("swapped", swapped), ("dropped", dropped), ("renamed", renamed), ("extra", extra))}


def test_layout_mismatch_detected(monkeypatch, caplog):
    """The ctypes mirror is checked against the struct layout the library reports (size, field
    names, offsets, sizes); a wrong mirror refuses the library with a one-line reason, and auto
    falls back to PyTorch with a warning."""
    kernel = require_native()
    assert native.layout_mismatch(kernel.lib, native._Rig) is None
    wrong = _wrong_layouts()
    reasons = {k: native.layout_mismatch(kernel.lib, s) for k, s in wrong.items()}
    assert reasons["swapped"] == ("Rig field 18: expected tol at offset 88, 8 bytes (C), got tol at offset 88, "
                                  "4 bytes (ctypes)")
    assert reasons["dropped"].startswith("Rig field 30: expected grp_lower (offset ")
    assert reasons["renamed"].startswith("Rig field 1: expected n_ou at offset 4, 4 bytes (C), got n_outer")
    assert reasons["extra"] == "Rig: expected 31 fields (C), got 32 in the ctypes mirror"
    monkeypatch.setattr(native, "_Rig", wrong["swapped"])
    native.reset()
    try:
        with caplog.at_level(logging.WARNING, logger="liptorch.animation.native"):
            assert native.load() is None
        why = native.unavailable_reason()
        assert "\n" not in why and why.startswith("the library's Rig layout does not match liptorch.animation.native._Rig (")
        assert "Rig field 18: expected tol" in why and "using the PyTorch path" in caplog.text
    finally:
        monkeypatch.undo()
        native.reset()
    assert native.load() is not None


def test_operator_schema_and_fake_match_the_kernel(synth_rig):
    """``liptorch::animate_frames`` is a registered operator whose fake (meta) implementation
    gives the kernel's output shapes and dtypes (torch.library.opcheck runs both and compares;
    probe: a fake with S·M + 1 vertices fails it), and LipAnimator's native path is that op."""
    require_native()
    contours, motion = synth_rig
    cfg = LipConfig(n_upper=6, n_lower=4, samples=6, visible_samples=3, resample=16)
    an = LipAnimator(default_params(cfg), cfg, contours.frame, motion, backend="native")
    rig = native.NativeRig(an)
    for dt in (torch.float64, torch.float32):
        co = _random_coeffs(motion, 5, 0.8, seed=11, dtype=dt)
        for contact in (True, False):
            torch.library.opcheck(torch.ops.liptorch.animate_frames.default,
                                  (co, rig.buffers, rig.dims, rig.params, contact, 1, 0),
                                  test_utils=("test_schema", "test_faketensor"))
    co = _random_coeffs(motion, 5, 0.8, seed=12)
    via_op = torch.ops.liptorch.animate_frames(co, rig.buffers, rig.dims, rig.params, True, 1)
    out = an(co)
    assert torch.equal(via_op[0], out.verts) and torch.equal(via_op[2], out.corrected)
