"""hetpg.files: atomic writes and the one JSON reader."""

import json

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
