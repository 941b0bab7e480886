"""Output paths: checked before work, written atomically, temporaries of killed runs swept."""
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from liptorch.io import outputs as fileio
from liptorch.io.outputs import OutputPathError, atomic_path, check_output_dir, check_output_file


def _listing(d):
    return sorted(p.relative_to(d).as_posix() for p in d.rglob("*"))


@pytest.fixture
def readonly_dir(tmp_path):
    """A folder nobody may write, root included (the tests may run as root: chattr +i)."""
    d = tmp_path / "ro"
    d.mkdir()
    if os.geteuid() == 0:
        if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(d)]).returncode != 0:
            pytest.skip("running as root without chattr +i: no folder is unwritable")
        yield d
        subprocess.run(["chattr", "-i", str(d)], check=True)
    else:
        d.chmod(0o555)
        yield d
        d.chmod(0o755)


def test_savez_to_a_name_without_npz_keeps_the_data(tmp_path):
    # np.savez appends .npz to a name without it: the old writer left an empty fr.dat and the
    # data in a hidden temporary (exit 0, data lost)
    target = tmp_path / "fr.dat"
    with atomic_path(target) as tmp:
        np.savez(tmp, a=np.arange(5))
    with np.load(target) as z:
        np.testing.assert_array_equal(z["a"], np.arange(5))
    assert _listing(tmp_path) == ["fr.dat"]


def test_failed_write_leaves_the_target_and_no_temporary(tmp_path):
    target = tmp_path / "lips.ply"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("crash")
    assert target.read_bytes() == b"old"
    assert _listing(tmp_path) == ["lips.ply"]


def test_temporary_never_matches_the_target_glob(tmp_path):
    with atomic_path(tmp_path / "a.ply") as tmp:
        tmp.write_bytes(b"x")
        assert list(tmp_path.glob("*.ply")) == []  # pathlib's glob sees hidden files too
    assert [p.name for p in tmp_path.glob("*.ply")] == ["a.ply"]


def test_a_writer_that_writes_nothing_is_an_error(tmp_path):
    with pytest.raises(OutputPathError, match="produced no file"):
        with atomic_path(tmp_path / "a.ply"):
            pass
    assert _listing(tmp_path) == []


def test_stale_temporaries_of_killed_runs_are_swept(tmp_path, monkeypatch):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".liptorch.tmp-{dead_pid}-abcd1234"
    stale.mkdir()
    (stale / "lips.ply").write_bytes(b"unfinished")
    live = tmp_path / f".liptorch.tmp-{os.getppid()}-abcd1234"  # a running process's: kept
    live.mkdir()
    old_style = tmp_path / ".scan.ply.tmp-ab12cd34.ply"
    old_style.write_bytes(b"unfinished")
    user_file = tmp_path / ".hidden.ply"
    user_file.write_bytes(b"mine")
    past = time.time() - 3600
    for p in (stale, live, old_style):
        os.utime(p, (past, past))
    monkeypatch.setattr(fileio, "_swept", set())
    with atomic_path(tmp_path / "lips.ply") as tmp:
        tmp.write_bytes(b"done")
    assert _listing(tmp_path) == sorted([".hidden.ply", live.name, "lips.ply"])


def test_a_fresh_temporary_of_a_dead_pid_is_kept(tmp_path, monkeypatch):
    # newer than this process: may belong to a run in another pid namespace; not swept
    d = tmp_path / ".liptorch.tmp-999999999-abcd1234"
    d.mkdir()
    monkeypatch.setattr(fileio, "_swept", set())
    monkeypatch.setattr(fileio, "_PROCESS_START", time.time() - 3600)
    fileio.sweep_stale(tmp_path)
    assert d.exists()


@pytest.mark.parametrize("case", ["folder", "parent_file", "too_long", "suffix", "empty", "sys"])
def test_check_output_file_refuses(tmp_path, case):
    (tmp_path / "f").write_bytes(b"")
    path = {"folder": tmp_path, "parent_file": tmp_path / "f" / "x.ply",
            "too_long": tmp_path / ("a" * 300 + ".ply"), "suffix": tmp_path / "scan.txt", "empty": "",
            "sys": "/sys/x.ply"}[case]
    expected = {"folder": "existing folder", "parent_file": "existing file", "too_long": "at most",
                "suffix": "ending in .ply or .obj", "empty": "empty", "sys": "writable folder"}[case]
    before = _listing(tmp_path)
    with pytest.raises(OutputPathError, match=expected) as exc:
        check_output_file(path, arg="-o", suffixes=(".ply", ".obj"))
    assert str(exc.value).startswith("-o: ") and "\n" not in str(exc.value)
    assert _listing(tmp_path) == before


def test_check_output_file_refuses_a_readonly_folder(readonly_dir):
    with pytest.raises(OutputPathError, match="writable"):
        check_output_file(readonly_dir / "sub" / "x.ply", suffixes=(".ply",))


def test_check_output_accepts_new_nested_paths_without_creating_them(tmp_path):
    assert check_output_file(tmp_path / "a" / "b" / "x.PLY", suffixes=(".ply",)) == tmp_path / "a" / "b" / "x.PLY"
    assert check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert _listing(tmp_path) == []


def test_check_output_dir_refuses(tmp_path, readonly_dir):
    (tmp_path / "f").write_bytes(b"")
    with pytest.raises(OutputPathError, match="existing file"):
        check_output_dir(tmp_path / "f")
    with pytest.raises(OutputPathError, match="existing file"):
        check_output_dir(tmp_path / "f" / "sub")
    with pytest.raises(OutputPathError, match="at most"):
        check_output_dir(tmp_path / ("d" * 300))
    with pytest.raises(OutputPathError, match="writable"):
        check_output_dir(readonly_dir)


def test_a_failed_write_removes_the_folders_it_created(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "a" / "b" / "x.ply") as tmp:
            tmp.write_bytes(b"x")
            raise RuntimeError("crash")
    assert _listing(tmp_path) == []


def test_dotdot_through_a_missing_folder_finds_the_file_in_the_way(tmp_path):
    (tmp_path / "f.ply").write_bytes(b"mine")
    with pytest.raises(OutputPathError, match="existing file"):
        check_output_file(tmp_path / "a" / ".." / "f.ply" / "x.ply", suffixes=(".ply",))
    assert _listing(tmp_path) == ["f.ply"]


def test_an_output_group_writes_all_files_or_none(tmp_path):
    from liptorch.io.outputs import output_group, write_text_atomic

    out = tmp_path / "new"
    with pytest.raises(RuntimeError):
        with output_group():
            write_text_atomic(out / "a.json", "{}")
            write_text_atomic(out / "b.json", "{}")
            assert not (out / "a.json").exists()  # not yet: renamed when the group completes
            raise RuntimeError("the third output failed")
    assert _listing(tmp_path) == []  # the folder it created is gone too
    with output_group():
        write_text_atomic(out / "a.json", "1")
        write_text_atomic(out / "b.json", "2")
    assert _listing(tmp_path) == ["new", "new/a.json", "new/b.json"]
    assert (out / "b.json").read_text() == "2"


def test_a_name_at_the_length_limit_is_written(tmp_path):
    # no room for np.savez's ".npz" beside it: looking for that file must not fail
    target = tmp_path / ("x" * (fileio.name_max(tmp_path) - 4) + ".ply")
    with atomic_path(target) as tmp:
        tmp.write_bytes(b"ok")
    assert target.read_bytes() == b"ok" and _listing(tmp_path) == [target.name]
