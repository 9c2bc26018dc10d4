"""preprocess.atomic: the target is the old file or the new one, never a partial one."""

import pytest

from preprocess.atomic import atomic_path, temporary_name, write_bytes, write_text


def test_write_text_replaces_and_leaves_no_temporary(tmp_path):
    out = tmp_path / "a.txt"
    out.write_text("old")
    write_text(out, "new")
    assert out.read_text() == "new"
    assert list(tmp_path.iterdir()) == [out]


def test_failed_block_keeps_the_old_file(tmp_path):
    out = tmp_path / "a.bin"
    write_bytes(out, b"good")
    with pytest.raises(RuntimeError):
        with atomic_path(out) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("writer died")
    assert out.read_bytes() == b"good"
    assert list(tmp_path.iterdir()) == [out]


def test_temporary_keeps_the_suffix(tmp_path):
    # meshio, gmsh and matplotlib choose the format from the suffix
    assert temporary_name(tmp_path / "m.mesh").suffix == ".mesh"
    assert temporary_name(tmp_path / "m.mesh").name.startswith(".m.tmp-")


def test_block_that_writes_nothing_is_an_error(tmp_path):
    with pytest.raises(OSError, match="nothing was written"):
        with atomic_path(tmp_path / "x.png"):
            pass
    assert not (tmp_path / "x.png").exists()
