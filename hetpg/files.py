"""Files the learner writes: atomic replacement, JSON and CSV.

Every file of a run directory or a results folder is written through ``write_atomic``: a
temporary file beside the target, flushed and synced, then renamed over it, so a reader sees
the old file or the new one, never a torn one.
"""

import csv
import io
import json
import os
import pathlib
import tempfile

__all__ = ["current_umask", "write_atomic", "write_csv", "write_json"]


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
