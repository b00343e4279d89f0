"""workcell.files: a file is replaced whole or not at all, and no temporary file is left behind."""
import os

import pytest

from workcell.files import atomic_path, write_atomically


def test_write_replaces_the_file_whole(tmp_path):
    target = tmp_path / "model.yaml"
    target.write_text("old\n")
    assert write_atomically(target, "new: 1\n") == target
    assert target.read_text() == "new: 1\n"
    write_atomically(target, b"\x00\x01")
    assert target.read_bytes() == b"\x00\x01"
    assert os.listdir(tmp_path) == ["model.yaml"]


def test_a_writer_that_fails_half_way_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "index.yaml"
    target.write_text("demonstrations: [a, b]\n")
    with pytest.raises(RuntimeError, match="killed"):
        with atomic_path(target) as tmp:
            tmp.write_text("demonstrations: [a")      # half of the new content ...
            raise RuntimeError("killed")              # ... and the writer dies
    assert target.read_text() == "demonstrations: [a, b]\n"
    assert os.listdir(tmp_path) == ["index.yaml"]


def test_the_temporary_is_beside_the_target_with_its_suffix(tmp_path):
    """Same folder (rename(2) stays on one file system) and suffix (savefig picks PNG by it)."""
    target = tmp_path / "plot.png"
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".png" and tmp != target
        assert not target.exists()                    # nothing visible until the rename
        tmp.write_bytes(b"png")
    assert target.read_bytes() == b"png"


def test_a_missing_folder_is_an_error_and_leaves_nothing(tmp_path):
    with pytest.raises(FileNotFoundError):
        write_atomically(tmp_path / "absent" / "x.json", "{}")
    assert os.listdir(tmp_path) == []
