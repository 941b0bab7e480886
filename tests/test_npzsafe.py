"""The safe npz loader: malformed archives are one-line errors naming the file, never pickles,
and sizes are checked from the headers before anything is inflated."""
import io
import zipfile

import numpy as np
import pytest

from liptorch.errors import FrameInputError, ScanError
from liptorch.io.npzsafe import MAX_RATIO, check_array, load_npz, open_npz


def _good(path, **arrays):
    arrays = arrays or {"a": np.arange(12, dtype=np.float32).reshape(3, 4), "b": np.array("x")}
    np.savez(path, **arrays)
    return path


def _npy_bytes(arr) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, arr, allow_pickle=True)
    return buf.getvalue()


def _one_line(exc, path):
    msg = str(exc.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


def test_good_archive_round_trips(tmp_path):
    p = _good(tmp_path / "g.npz")
    with open_npz(p, "test") as d:
        assert d.files == ["a", "b"] and d.shape("a") == (3, 4) and d.dtype("a") == np.float32
        np.testing.assert_array_equal(d["a"], np.arange(12).reshape(3, 4))
    c = tmp_path / "c.npz"
    np.savez_compressed(c, z=np.zeros(1000))
    assert load_npz(c)["z"].shape == (1000,)


@pytest.mark.parametrize("case", ["missing", "directory", "random", "empty", "truncated", "npy"])
def test_unreadable_files(tmp_path, case):
    p = tmp_path / "x.npz"
    if case == "directory":
        p.mkdir()
    elif case == "random":
        p.write_bytes(np.random.default_rng(0).bytes(3000))
    elif case == "empty":
        p.write_bytes(b"")
    elif case == "truncated":
        _good(p)
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    elif case == "npy":
        np.save(tmp_path / "x.npy", np.zeros(3))
        (tmp_path / "x.npy").rename(p)
    with pytest.raises(FrameInputError) as exc:
        load_npz(p, "test")
    _one_line(exc, p)


def test_crc_bad_member_is_refused(tmp_path):
    p = _good(tmp_path / "c.npz", a=np.arange(1000, dtype=np.float64))
    data = bytearray(p.read_bytes())
    i = data.index(np.arange(1000, dtype=np.float64)[500:501].tobytes())
    data[i] ^= 0xFF  # flip a data byte of a stored member: only the CRC can tell
    p.write_bytes(bytes(data))
    with open_npz(p) as d, pytest.raises(FrameInputError) as exc:
        d["a"]
    assert "CRC" in _one_line(exc, p)


def test_object_arrays_are_refused_without_unpickling(tmp_path):
    p = tmp_path / "o.npz"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("a.npy", _npy_bytes(np.array([{"x": 1}, None], dtype=object)))
    with pytest.raises(FrameInputError) as exc:
        open_npz(p, "test")
    assert "object" in _one_line(exc, p) or "pickle" in str(exc.value)


def _header_only(shape, dtype="<f8") -> bytes:
    header = {"descr": dtype, "fortran_order": False, "shape": shape}
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, header)
    return buf.getvalue()


def test_header_claiming_1e11_elements_is_refused_before_reading(tmp_path):
    p = tmp_path / "h.npz"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("coeffs.npy", _header_only((10 ** 11 // 12, 12)) + b"\0" * 64)
    with pytest.raises(FrameInputError) as exc:
        open_npz(p, "coefficient")
    assert "coeffs" in _one_line(exc, p) and "limit" in str(exc.value)
    # a modest claim that the member does not hold is refused as truncated
    q = tmp_path / "t.npz"
    with zipfile.ZipFile(q, "w") as zf:
        zf.writestr("coeffs.npy", _header_only((100, 12)) + b"\0" * 64)
    with pytest.raises(FrameInputError) as exc:
        open_npz(q, "coefficient")
    assert "truncated" in _one_line(exc, q)


def test_total_cap_and_zip_bomb(tmp_path):
    p = _good(tmp_path / "big.npz", a=np.zeros(1000, dtype=np.float64))
    with pytest.raises(FrameInputError) as exc:
        open_npz(p, "test", max_bytes=4000)  # 8000 bytes of data + headers
    assert "limit" in _one_line(exc, p)
    assert open_npz(p, "test", max_bytes=9000).files == ["a"]  # probe: just above passes
    # a deflated member of 40 MiB of zeros (ratio ~1000) is refused before inflating
    bomb = tmp_path / "bomb.npz"
    n = 40 << 20
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        with zf.open("a.npy", "w", force_zip64=True) as f:
            f.write(_header_only((n // 8,)))
            chunk = b"\0" * (1 << 20)
            for _ in range(n // len(chunk)):
                f.write(chunk)
    info = zipfile.ZipFile(bomb).infolist()[0]
    assert info.file_size / info.compress_size > MAX_RATIO
    with pytest.raises(FrameInputError) as exc:
        open_npz(bomb, "test")
    assert "bomb" in _one_line(exc, bomb)


def test_error_class_is_the_callers(tmp_path):
    p = tmp_path / "r.npz"
    p.write_bytes(b"PK\x03\x04garbage")
    with pytest.raises(ScanError):
        open_npz(p, "scan", error=ScanError)


def test_check_array_names_the_array():
    with pytest.raises(FrameInputError, match=r"src: x must have shape \(\*, 3\), got \(2, 2\)"):
        check_array("src", "x", np.zeros((2, 2)), (None, 3))
    with pytest.raises(FrameInputError, match="must be finite, got nan at index"):
        check_array("src", "x", np.array([[0, np.nan, 0]]), (None, 3))
    with pytest.raises(FrameInputError, match="int dtype"):
        check_array("src", "x", np.zeros(3), (3,), "int")
