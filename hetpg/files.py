"""Files the learner writes and reads: atomic replacement, JSON and CSV.

Every file of a run directory or a results folder is written through ``write_atomic``: a
temporary file beside the target, flushed and synced, then renamed over it, so a reader sees
the old file or the new one, never a torn one. Every JSON file is read through ``read_json``
(or ``parse_json`` for JSON stored inside another file), which turns anything that is not
JSON (unreadable, not UTF-8, malformed, nested too deep, too large) into a
``FileFormatError`` naming the file; the reader then checks the structure it expects.
"""

import csv
import io
import json
import os
import pathlib
import tempfile

__all__ = ["FileFormatError", "MAX_JSON_BYTES", "current_umask", "parse_json", "read_json",
           "write_atomic", "write_csv", "write_json"]

MAX_JSON_BYTES = 64 * 2**20
"""The largest JSON file read (a 200-update run's checkpoint metadata is about 100 kB)."""


class FileFormatError(ValueError):
    """A file that is not what its reader expects; the message names the file and why."""


def current_umask():
    """The process's umask (read without changing it for longer than the call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path, write):
    """Calls ``write(file)`` on a temporary file beside `path`, then renames it over `path`.

    A crash mid-write leaves the previous file intact: readers see the old or the new file,
    never a torn one.
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600; give the file a normal mode
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path, obj):
    """Writes `obj` as indented JSON to `path` atomically."""
    text = json.dumps(obj, indent=2, sort_keys=True) + "\n"
    write_atomic(path, lambda f: f.write(text.encode()))


def write_csv(path, rows, cell=None):
    """Writes `rows` (dicts, columns in first-seen order) as CSV to `path` atomically.

    cell: a function applied to every value before it is written (None: the csv module's
    ``str``). Returns `path`.
    """
    columns = list(dict.fromkeys(key for row in rows for key in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row if cell is None else {k: cell(v) for k, v in row.items()})
    write_atomic(path, lambda f: f.write(buffer.getvalue().encode()))
    return path


def parse_json(text, source):
    """The JSON value of `text`; FileFormatError naming `source` (a path or a description)
    when it is not JSON (nesting deep enough to exhaust the parser's recursion included)."""
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as error:  # JSONDecodeError is a ValueError
        reason = "nested too deep" if isinstance(error, RecursionError) else error
        raise FileFormatError(f"{source}: not valid JSON ({reason})") from None


def read_json(path, max_bytes=MAX_JSON_BYTES):
    """The JSON value in file `path`; FileFormatError naming it when it cannot be read, is
    larger than `max_bytes`, is not UTF-8 or is not JSON."""
    path = pathlib.Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise FileFormatError(f"{path}: {size} bytes, more than the {max_bytes} a JSON file "
                                  "of hetpg may hold")
        text = path.read_bytes().decode("utf-8")
    except OSError as error:
        raise FileFormatError(f"{path}: unreadable ({error.strerror or error})") from None
    except UnicodeDecodeError as error:
        raise FileFormatError(f"{path}: not UTF-8 text ({error.reason})") from None
    return parse_json(text, path)
