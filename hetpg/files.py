"""Files the learner writes and reads: atomic replacement, no writes through links, JSON,
CSV and ``.npz`` archives read through their headers.

Every file of a run directory or a results folder is written through ``write_atomic``: a
temporary file beside the target, flushed and synced, then renamed over it, so a reader sees
the old file or the new one, never a torn one. Given the folder the tool owns (`root`), it
walks from there to the file's folder without following a link (``O_NOFOLLOW`` and
``dir_fd``), so nothing is written, renamed or deleted through a link inside that folder
(``LinkError`` names the link); the rename replaces a link at the file's own name instead of
writing through it. ``open_lock_file`` opens a lock file the same way (a lock is the one file
written in place).

Every JSON file is read through ``read_json`` (or ``parse_json`` for JSON stored inside
another file), which turns anything that is not JSON (unreadable, not UTF-8, malformed, nested
too deep, too large) into a ``FileFormatError`` naming the file; the reader then checks the
structure it expects. An ``.npz`` is read through ``NpzArchive``, which knows every member's
dtype and shape from its ``.npy`` header before any data is read: a reader checks them
(``NpzArchive.check``) before a member declaring 745 GiB is allocated.
"""

import csv
import errno
import io
import json
import math
import os
import pathlib
import secrets
import stat
import zipfile

__all__ = ["FileFormatError", "LinkError", "MAX_JSON_BYTES", "NpzArchive", "current_umask",
           "open_lock_file", "parse_json", "read_json", "refuse_links", "write_atomic",
           "write_csv", "write_json"]

MAX_JSON_BYTES = 64 * 2**20
"""The largest JSON file read (a 200-update run's checkpoint metadata is about 100 kB)."""


class FileFormatError(ValueError):
    """A file that is not what its reader expects; the message names the file and why."""


class LinkError(ValueError):
    """A symbolic (or hard) link where the tool would write, rename or delete; the message
    names it. Nothing is written through it."""

    def __init__(self, path, root):
        super().__init__(f"{path} is a link inside {root}; hetpg writes nothing through a "
                         "link (replace it by the file or folder itself, or remove it)")
        self.path = path


def current_umask():
    """The process's umask (read without changing it for longer than the call)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _relative_parts(root, path):
    """The names leading from folder `root` to `path`, or ValueError if it is not inside."""
    parts = pathlib.Path(os.path.normpath(path)).relative_to(os.path.normpath(root)).parts
    if not parts or ".." in parts:
        raise ValueError(f"{path}: not a path inside {root}")
    return parts


def _open_folder(root, parts, create):
    """A descriptor of folder root/parts[0]/..., walked without following a link below `root`
    (`root` itself may be one: the caller's choice); missing folders made when `create`."""
    fd = os.open(root, os.O_RDONLY | os.O_DIRECTORY)
    here = pathlib.Path(root)
    try:
        for name in parts:
            here = here / name
            try:
                child = os.open(name, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=fd)
            except FileNotFoundError:
                if not create:
                    raise
                os.mkdir(name, 0o777, dir_fd=fd)
                child = os.open(name, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=fd)
            except OSError as error:
                if error.errno in (errno.ELOOP, errno.ENOTDIR) and stat.S_ISLNK(
                        os.lstat(name, dir_fd=fd).st_mode):
                    raise LinkError(here, root) from None
                raise
            os.close(fd)
            fd = child
    except BaseException:
        os.close(fd)
        raise
    return fd


def refuse_links(root, names):
    """Raises LinkError naming the first of `names` (paths relative to folder `root`) that is a
    symbolic link or has a symbolic link among its folders; missing ones are fine."""
    for name in names:
        parts = pathlib.Path(name).parts
        for depth in range(1, len(parts) + 1):
            here = pathlib.Path(root).joinpath(*parts[:depth])
            try:
                if stat.S_ISLNK(os.lstat(here).st_mode):
                    raise LinkError(here, root)
            except FileNotFoundError:
                break


def write_atomic(path, write, root=None):
    """Calls ``write(file)`` on a temporary file beside `path`, then renames it over `path`.

    A crash mid-write leaves the previous file intact: readers see the old or the new file,
    never a torn one. root: the folder the tool owns that holds `path` (None: `path`'s
    folder); it is made if missing, and the folders from it to `path` too, never followed
    through a link (LinkError); a link at `path` itself is replaced, not written through.
    """
    path = pathlib.Path(path)
    root = path.parent if root is None else root
    pathlib.Path(root).mkdir(parents=True, exist_ok=True)
    parts = _relative_parts(root, path)
    try:
        _write_in(_open_folder(root, parts[:-1], create=True), path.name, write)
    except OSError as error:  # name the file, not the folder descriptor's relative name
        raise type(error)(error.errno, error.strerror, str(path)) from None


def _write_in(folder, name, write):
    """write_atomic's temporary file and rename inside the open folder `folder` (closed)."""
    try:
        while True:
            tmp = f".{name}.{secrets.token_hex(4)}.tmp"
            try:
                # O_EXCL never follows a link; the mode is 0o666 less the umask, as for open()
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o666,
                             dir_fd=folder)
                break
            except FileExistsError:
                continue
        try:
            with os.fdopen(fd, "wb") as f:
                write(f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, name, src_dir_fd=folder, dst_dir_fd=folder)
        except BaseException:
            try:
                os.unlink(tmp, dir_fd=folder)
            except FileNotFoundError:
                pass
            raise
    finally:
        os.close(folder)


def open_lock_file(path, root=None):
    """A read-write descriptor of lock file `path` (created if missing), opened without
    following a link: LinkError for a symbolic link, or for a hard link (a lock is written in
    place, so writing it would change the other name's file too). root: as for write_atomic.
    """
    path = pathlib.Path(path)
    root = path.parent if root is None else root
    folder = _open_folder(root, _relative_parts(root, path)[:-1], create=False)
    try:
        fd = os.open(path.name, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666, dir_fd=folder)
    except OSError as error:
        if error.errno == errno.ELOOP:
            raise LinkError(path, root) from None
        raise
    finally:
        os.close(folder)
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
        os.close(fd)
        raise LinkError(path, root)
    return fd


def write_json(path, obj, root=None):
    """Writes `obj` as indented JSON to `path` atomically (root: as for write_atomic)."""
    text = json.dumps(obj, indent=2, sort_keys=True) + "\n"
    write_atomic(path, lambda f: f.write(text.encode()), root=root)


def write_csv(path, rows, cell=None, root=None):
    """Writes `rows` (dicts, columns in first-seen order) as CSV to `path` atomically.

    cell: a function applied to every value before it is written (None: the csv module's
    ``str``); root: as for write_atomic. Returns `path`.
    """
    columns = list(dict.fromkeys(key for row in rows for key in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow(row if cell is None else {k: cell(v) for k, v in row.items()})
    write_atomic(path, lambda f: f.write(buffer.getvalue().encode()), root=root)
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


class NpzArchive:
    """An ``.npz`` (np.savez) opened for reading: ``headers`` holds every member's (dtype,
    shape) read from its ``.npy`` header, before any data is read; ``check`` compares one with
    what the reader expects, ``read`` reads it (never a pickle). Errors are FileFormatError
    naming the file and the member. Use as a context manager.
    """

    def __init__(self, path):
        self.path = pathlib.Path(path)
        self.headers = {}
        self._members = {}
        try:
            self._zip = zipfile.ZipFile(self.path)
        except (OSError, zipfile.BadZipFile, ValueError) as error:
            raise FileFormatError(f"{self.path}: not an .npz archive "
                                  f"({getattr(error, 'strerror', None) or error})") from None
        try:
            for info in self._zip.infolist():
                name = info.filename[:-4] if info.filename.endswith(".npy") else None
                if name is None or name in self.headers:
                    raise FileFormatError(f"{self.path}: member {info.filename!r} is not one "
                                          "array of an np.savez archive")
                with self._zip.open(info) as f:
                    header = self._header(f, name)
                dtype, shape = header
                size = dtype.itemsize * math.prod(shape)
                if size > info.file_size:  # the header claims more data than the member holds
                    raise FileFormatError(f"{self.path}: member {name!r} declares {shape} "
                                          f"{dtype} ({size} bytes) but holds {info.file_size}")
                self.headers[name] = header
                self._members[name] = info
        except BaseException:
            self._zip.close()
            raise

    def _header(self, f, name):
        import numpy as np  # here, not at the top: the sweep engine imports this module only
        try:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                raise ValueError(f"unsupported .npy version {version}")
        except (ValueError, OSError, EOFError, zipfile.BadZipFile, SyntaxError) as error:
            raise FileFormatError(f"{self.path}: member {name!r} is not an array "
                                  f"({error})") from None
        if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
            raise FileFormatError(f"{self.path}: member {name!r} has dtype {dtype}: hetpg "
                                  "reads plain numbers and strings only (never a pickle)")
        return dtype, tuple(shape)

    def check(self, name, kind, shape):
        """Raises FileFormatError unless member `name` exists with dtype kind `kind` ("f" a
        float64, "i" an int64, "U" a string of any length) and `shape`: a tuple whose entries
        are ints (that length) or ``range``s (a length in it). Returns the member's shape."""
        wanted = {"f": "float64", "i": "int64", "U": "a string"}[kind]
        expected = "(" + ", ".join(
            str(n) if isinstance(n, int) else f"{n.start}..{n.stop - 1}" for n in shape) + \
            ("," if len(shape) == 1 else "") + ")"
        if name not in self.headers:
            raise FileFormatError(f"{self.path}: no member {name!r} ({wanted} {expected})")
        dtype, actual = self.headers[name]
        ok_dtype = (dtype.kind == "U" if kind == "U" else
                    dtype.kind == kind and dtype.itemsize == 8)
        ok_shape = len(actual) == len(shape) and all(
            n == want if isinstance(want, int) else n in want for n, want in zip(actual, shape))
        if not (ok_dtype and ok_shape):
            raise FileFormatError(f"{self.path}: member {name!r}: expected {wanted} of shape "
                                  f"{expected}, got {dtype} of shape {actual}")
        return actual

    def read(self, name):
        """Member `name` as an array (native byte order); FileFormatError if it is damaged."""
        import numpy as np
        try:
            with self._zip.open(self._members[name]) as f:
                array = np.lib.format.read_array(f, allow_pickle=False)
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as error:
            raise FileFormatError(f"{self.path}: member {name!r} is damaged ({error})") from None
        return array.astype(array.dtype.newbyteorder("="), copy=False)

    def read_text(self, name, max_chars=MAX_JSON_BYTES):
        """String member `name` (shape ()) of at most `max_chars` characters, as a str."""
        self.check(name, "U", ())
        if self.headers[name][0].itemsize > 4 * max_chars:
            raise FileFormatError(f"{self.path}: member {name!r} is longer than the "
                                  f"{max_chars} characters it may hold")
        return str(self.read(name))

    def close(self):
        self._zip.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
