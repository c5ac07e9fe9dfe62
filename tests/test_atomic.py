import pytest

from grd_viz.store.atomic import open_atomic, write_atomic


def test_a_write_replaces_the_file_whole(tmp_path):
    p = tmp_path / "sub" / "f.bin"
    write_atomic(p, b"old")
    write_atomic(p, b"new")
    assert p.read_bytes() == b"new" and not (tmp_path / "sub" / "f.bin.tmp").exists()


def test_a_write_that_fails_midway_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "f.bin"
    write_atomic(p, b"old")
    with pytest.raises(KeyboardInterrupt):
        with open_atomic(p) as f:
            f.write(b"half of the new")
            raise KeyboardInterrupt  # Ctrl-C in the middle of a write
    assert p.read_bytes() == b"old" and not (tmp_path / "f.bin.tmp").exists()
