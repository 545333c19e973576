"""hetpg.files: atomic writes (never through a link), the one JSON reader, .npz archives read
through their headers."""

import json
import os

import numpy as np
import pytest

from hetpg import files


def test_write_json_then_read_json_round_trips(tmp_path):
    value = {"b": [1, 2.5, None], "a": "x"}
    files.write_json(tmp_path / "v.json", value)
    assert files.read_json(tmp_path / "v.json") == value
    assert not list(tmp_path.glob(".*.tmp"))  # the temporary file was renamed, not left


@pytest.mark.parametrize("content, reason", [
    (b"[" * 100000 + b"]" * 100000, "nested too deep"),   # RecursionError in the parser
    (b'{"a": ', "not valid JSON"),
    (b"\xff\xfe", "not UTF-8"),
])
def test_read_json_names_the_file_and_why(tmp_path, content, reason):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(files.FileFormatError, match=reason) as error:
        files.read_json(path)
    assert str(path) in str(error.value)


def test_read_json_refuses_a_file_larger_than_its_bound(tmp_path):
    path = tmp_path / "big.json"
    path.write_text(json.dumps("x" * 1000))
    with pytest.raises(files.FileFormatError, match="more than the 100"):
        files.read_json(path, max_bytes=100)
    with pytest.raises(files.FileFormatError, match="unreadable"):
        files.read_json(tmp_path / "missing.json")


def test_write_atomic_under_a_root_never_follows_a_linked_folder(tmp_path):
    root, elsewhere = tmp_path / "run", tmp_path / "elsewhere"
    root.mkdir()
    elsewhere.mkdir()
    (root / "logs").symlink_to(elsewhere)
    with pytest.raises(files.LinkError, match="logs is a link inside"):
        files.write_atomic(root / "logs" / "a.npz", lambda f: f.write(b"x"), root=root)
    assert list(elsewhere.iterdir()) == []
    files.write_atomic(root / "new" / "a.bin", lambda f: f.write(b"x"), root=root)  # made
    assert (root / "new" / "a.bin").read_bytes() == b"x"


def test_write_atomic_replaces_a_link_at_the_files_name(tmp_path):
    (tmp_path / "victim.txt").write_text("keep")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").symlink_to(tmp_path / "victim.txt")
    files.write_json(tmp_path / "run" / "config.json", {"a": 1}, root=tmp_path / "run")
    assert not (tmp_path / "run" / "config.json").is_symlink()
    assert (tmp_path / "victim.txt").read_text() == "keep"


@pytest.mark.parametrize("link", ["symbolic", "hard"])
def test_open_lock_file_refuses_a_link(tmp_path, link):
    (tmp_path / "thesis.txt").write_text("keep")
    lock = tmp_path / ".lock"
    if link == "symbolic":
        lock.symlink_to(tmp_path / "thesis.txt")
    else:
        os.link(tmp_path / "thesis.txt", lock)
    with pytest.raises(files.LinkError, match=r"\.lock is a link"):
        files.open_lock_file(lock)
    assert (tmp_path / "thesis.txt").read_text() == "keep"
    os.close(files.open_lock_file(tmp_path / ".other.lock"))


def test_npz_archive_checks_headers_before_reading(tmp_path):
    path = tmp_path / "a.npz"
    np.savez(path, x=np.zeros((3, 2)), n=np.arange(3), s=np.array("text"))
    with files.NpzArchive(path) as archive:
        assert archive.headers["x"] == (np.dtype(np.float64), (3, 2))
        assert archive.check("x", "f", (range(0, 4), 2)) == (3, 2)
        with pytest.raises(files.FileFormatError, match=r"member 'x': expected int64"):
            archive.check("x", "i", (3, 2))
        with pytest.raises(files.FileFormatError, match=r"expected float64 of shape \(0..2, 2\)"):
            archive.check("x", "f", (range(0, 3), 2))
        with pytest.raises(files.FileFormatError, match="no member 'y'"):
            archive.check("y", "f", ())
        np.testing.assert_array_equal(archive.read("n"), np.arange(3))
        assert archive.read_text("s") == "text"
    np.savez(path, o=np.array([None], dtype=object))
    with pytest.raises(files.FileFormatError, match="never a pickle"):
        files.NpzArchive(path)
    path.write_bytes(b"not a zip")
    with pytest.raises(files.FileFormatError, match="not an .npz archive"):
        files.NpzArchive(path)
