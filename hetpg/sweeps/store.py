"""The results store: one folder per finished point, replaced whole, and the records beside it.

    <results>/<experiment>/<name>/          a finished point's small files and RUN_INFO
                                            (seconds, machine, backend)
    <results>/<experiment>/sweep.json       one record per driver session: wall time, backend,
                                            machine, points finished, per-point overhead

A results folder is replaced atomically (built under a hidden ``.NAME.partial.*`` name, then
renamed), so it is either absent or complete. One driver at a time writes an experiment's
results: :class:`SweepLock` (``<results>/<experiment>/.sweep.lock`` while it runs).

Both records are read through ``SESSIONS`` and ``RUN_RECORD`` (hetpg.sweeps.schema): a file
that is not what its writer writes is one SweepError naming the file and the field.
"""

import datetime
import errno
import fcntl
import json
import os
import pathlib
import shutil
import tempfile
import time

from hetpg.files import FileFormatError, current_umask, write_atomic, write_json
from hetpg.sweeps import schema
from hetpg.sweeps.points import SweepError, machine

SWEEP_LOG = "sweep.json"
RUN_INFO = "sweep-run.json"
LOCK = ".sweep.lock"
_PARTIAL = ".partial."  # temporary results folders; *.partial.* is git-ignored

# What SessionLog writes: older logs may lack the fields the tables do not read.
SESSION = schema.record(
    dict(wall_seconds=schema.SECONDS, finished=schema.COUNT),
    dict(started=schema.TEXT, backend=schema.TEXT, machine=schema.TEXT,
         startup_seconds=schema.SECONDS, skipped=schema.COUNT, failed=schema.COUNT,
         run_seconds=schema.SECONDS, overhead_seconds=schema.SECONDS,
         not_started=schema.COUNT))
SESSIONS = schema.record(dict(sessions=schema.list_of(SESSION)))
# What run_info writes.
RUN_RECORD = schema.record(dict(seconds=schema.SECONDS, machine=schema.TEXT),
                           dict(backend=schema.TEXT, finished=schema.TEXT))


def results_folder(results, point):
    return pathlib.Path(results) / point.experiment / point.name


class StoreError(SweepError):
    """The results store could not be written mid-sweep (a full disk, a folder made read-only):
    the finished run stays in its work folder and the same command copies it."""


def write_results(folder, files):
    """Replaces `folder` by one holding `files` ({name: bytes}), atomically: readers see the old
    folder, no folder, or the new one complete, never a part. StoreError when it cannot be
    written (the old folder, if any, is kept)."""
    folder = pathlib.Path(folder)
    try:
        _write_results(folder, files)
    except OSError as error:
        raise StoreError(f"cannot write {folder}: {error.strerror or error}; the run is kept "
                         "in its work folder and the same command copies it") from None


def _write_results(folder, files):
    folder.parent.mkdir(parents=True, exist_ok=True)
    incoming = pathlib.Path(tempfile.mkdtemp(dir=folder.parent,
                                             prefix=f".{folder.name}{_PARTIAL}"))
    old = None
    try:
        os.chmod(incoming, 0o777 & ~current_umask())
        for name, data in files.items():
            write_atomic(incoming / name, lambda f, data=data: f.write(data))
        if folder.exists():
            old = pathlib.Path(tempfile.mkdtemp(dir=folder.parent,
                                                prefix=f".{folder.name}{_PARTIAL}old."))
            os.rename(folder, old / "run")
        os.rename(incoming, folder)
    except BaseException:
        shutil.rmtree(incoming, ignore_errors=True)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def remove_partial(results, experiments):
    """Removes the partial folders a killed driver left under results/<experiment>/."""
    for experiment in experiments:
        for stale in (pathlib.Path(results) / experiment).glob(f".*{_PARTIAL}*"):
            shutil.rmtree(stale, ignore_errors=True)


def run_info(outcome, backend):
    """RUN_INFO's bytes for `outcome` (a :class:`hetpg.sweeps.points.Outcome`) run on
    `backend`."""
    info = dict(seconds=round(outcome.seconds, 3), machine=outcome.machine,
                backend=backend.description,
                finished=datetime.datetime.now(datetime.timezone.utc).isoformat(
                    timespec="seconds"))
    return (json.dumps(info, indent=2, sort_keys=True) + "\n").encode()


def read_run_info(folder):
    """RUN_INFO of a results folder as a dict ({} when absent); SweepError naming the file and
    the field when it is not a run record."""
    path = pathlib.Path(folder) / RUN_INFO
    if not os.path.lexists(path):
        return {}
    try:
        return schema.read(path, RUN_RECORD)
    except FileFormatError as error:
        raise SweepError(f"not a sweep run record: {error}") from None


class SessionLog:
    """results/<experiment>/sweep.json: this driver session's record, rewritten as points finish
    (a killed session keeps what it had done). A log that is not one is refused (SweepError),
    never replaced: its records are the provenance of the experiment's tables."""

    def __init__(self, results, experiment, backend, started):
        self.path = pathlib.Path(results) / experiment / SWEEP_LOG
        self.sessions = read_sessions(results, experiment)
        self.record = dict(started=started, backend=backend.description, machine=machine(),
                           startup_seconds=round(backend.startup_seconds, 3), wall_seconds=0.0,
                           finished=0, skipped=0, failed=0, run_seconds=0.0,
                           overhead_seconds=0.0, not_started=0)
        self.t0 = time.perf_counter()

    def update(self, **changes):
        for key, value in changes.items():
            self.record[key] = self.record[key] + value if key in (
                "finished", "failed", "run_seconds", "overhead_seconds") else value
        self.record["wall_seconds"] = round(time.perf_counter() - self.t0, 3)
        for key in ("run_seconds", "overhead_seconds"):
            self.record[key] = round(self.record[key], 3)
        try:
            write_json(self.path, {"sessions": self.sessions + [self.record]})
        except OSError as error:
            raise StoreError(f"cannot write {self.path}: {error.strerror or error}") from None


def read_sessions(results, experiment):
    """The session records of results/<experiment>/sweep.json ([] when there is none);
    SweepError naming the file and the field when it is not a sweep log."""
    path = pathlib.Path(results) / experiment / SWEEP_LOG
    if not os.path.lexists(path):
        return []
    try:
        return schema.read(path, SESSIONS)["sessions"]
    except FileFormatError as error:
        raise SweepError(f"not a sweep log (fix it or move it aside; a rerun would drop its "
                         f"records): {error}") from None


class SweepLock:
    """One driver at a time per experiment of a results store: an exclusive flock on
    ``<results>/<experiment>/.sweep.lock`` (holding the driver's pid) for each of
    `experiments`, taken at once or refused (SweepError naming the holder's pid). The kernel
    releases it when the process ends, however it ends; ``close`` also removes the files."""

    def __init__(self, results, experiments):
        self.held = []  # (path, fd)
        try:
            for experiment in sorted(set(experiments)):
                folder = pathlib.Path(results) / experiment
                try:
                    folder.mkdir(parents=True, exist_ok=True)
                except OSError as error:
                    raise SweepError(f"cannot create {folder}: "
                                     f"{error.strerror or error}") from None
                self.held.append(_lock(folder, folder / LOCK))
        except BaseException:
            self.close()
            raise

    def close(self):
        while self.held:
            path, fd = self.held.pop()
            # Removed while still locked: a driver that opened the file meanwhile finds
            # another inode at the path after its flock, and opens the new one (_lock).
            try:
                if os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino:
                    os.unlink(path)
            except OSError:
                pass
            os.close(fd)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _lock(folder, path):
    """(path, fd) of an exclusive flock on `path` (never through a link); SweepError when
    another driver holds it."""
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
        except OSError as error:
            reason = ("it is a symbolic link" if error.errno == errno.ELOOP
                      else error.strerror or error)
            raise SweepError(f"cannot lock {path}: {reason}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            if error.errno in (errno.EAGAIN, errno.EACCES):
                raise SweepError(f"{folder} is being swept by another driver (pid {holder}); "
                                 "wait for it to finish or stop it") from None
            raise SweepError(f"cannot lock {path}: {error.strerror or error}") from None
        try:
            same = os.stat(path, follow_symlinks=False).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            return path, fd
        os.close(fd)  # its holder removed it as we opened it: take the new one
