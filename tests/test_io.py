"""Tests of drake_formation.io: atomic writes."""

import os
import stat

import pytest

from drake_formation.io import atomic_write, write_bytes, write_text


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_write_replaces_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "a.dot"
    path.write_text("old")
    write_bytes(path, b"new")
    assert path.read_bytes() == b"new"
    assert os.listdir(tmp_path) == ["a.dot"]


def test_a_failed_write_keeps_the_old_file_and_removes_the_temporary(tmp_path):
    path = tmp_path / "run.npz"
    path.write_text("old")
    with pytest.raises(RuntimeError, match="disk full"), atomic_write(path) as tmp:
        with open(tmp, "w") as f:
            f.write("half")
        raise RuntimeError("disk full")
    assert path.read_text() == "old"
    assert os.listdir(tmp_path) == ["run.npz"]


def test_the_temporary_keeps_the_suffix(tmp_path):
    with atomic_write(tmp_path / "fig.svg") as tmp:
        assert tmp.endswith(".svg")
        assert os.path.dirname(tmp) == str(tmp_path)
        open(tmp, "w").close()


def test_a_new_file_gets_the_umask_mode_and_the_umask_is_left_alone(tmp_path):
    old = os.umask(0o027)
    try:
        write_text(tmp_path / "new.md", "x")
        assert os.umask(0o027) == 0o027  # not changed behind our back
    finally:
        os.umask(old)
    assert _mode(tmp_path / "new.md") == 0o640


def test_a_replaced_file_keeps_its_mode(tmp_path):
    path = tmp_path / "table.csv"
    path.write_text("old")
    os.chmod(path, 0o604)
    write_text(path, "new")
    assert path.read_text() == "new"
    assert _mode(path) == 0o604
