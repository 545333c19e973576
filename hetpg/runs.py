"""Run directories: config, metrics, policy, per-update transition logs and a resumable checkpoint.

    <run>/config.json              every setting (hetpg.pg.Config)
    <run>/metrics.csv              one row per update (row 0: the initial policy)
    <run>/policy.npz               the latest policy: ``params`` and its ``spec`` (JSON)
    <run>/policies.npz             ``params`` (updates + 1, d): row i after update i, row 0 initial
    <run>/checkpoint.npz           trainer state after the last completed update (below)
    <run>/transitions/update-NNNN.npz   the true-environment transitions of update NNNN
    <run>/.lock                    held (flock) by the one process writing the run; its pid

A run directory is data that others open: JSON, CSV and ``.npz`` files without object arrays,
read with ``allow_pickle=False``; nothing in it can run code. The checkpoint holds the policy
parameters, their history, the kept data, the model's documented state (``hetpg.gp`` ``state``
/ ``from_state``) as arrays, and a ``meta`` JSON string (format version, config, update, metrics
rows). A ``checkpoint.pkl`` (the pickle of a hetpg older than the state format) is refused,
never read.

Guarantees:
- Every file is written atomically (hetpg.files.write_atomic); the checkpoint is written last,
  after the update's transitions, metrics and policies, so a run killed at any moment resumes
  at the first update its checkpoint lacks, and ends with the numbers of an uninterrupted run.
- A new run is built under a hidden temporary name beside `path` and renamed into place once its
  first checkpoint exists: a killed creation leaves no half-made run, and the same command
  starts it again.
- One writer: a process holds an exclusive lock on ``.lock`` while it writes; another is refused
  at once with a message naming the holder's pid. The lock dies with the process.
- ``resume`` rewrites every derived file (metrics, policy, policy history, a missing or damaged
  transition log, which the update's seeds and the policy history determine) from the
  checkpoint, and may extend ``updates`` (never shrink it); config.json and the checkpoint then
  agree on everything else.
- Nothing is written, renamed or deleted through a link inside the run directory (the
  directory itself may be one: the user's choice): ``resume`` refuses a run whose files or
  folders are links, naming the link, before anything is written, and every write walks to
  its file without following one (hetpg.files).
- Readers that find a damaged file raise RunDirectoryError naming it; every file has one
  schema and reader, in hetpg.run_files, checked before anything is written.
"""

import contextlib
import dataclasses
import errno
import fcntl
import os
import pathlib
import shutil
import tempfile
import time

from hetpg.files import LinkError, current_umask, open_lock_file, refuse_links
from hetpg.pg import Trainer
from hetpg.run_files import (CHECKPOINT, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, CONFIG,  # noqa: F401
                             LEGACY_SETTINGS, LOCK, METRICS, PICKLED_CHECKPOINT, POLICIES, POLICY,
                             TRANSITIONS, LogShape, RunDirectoryError, config_from_values,
                             is_run, read_checkpoint, read_config, read_metrics, read_policy,
                             read_policy_history, read_transitions, resolve, transition_file,
                             write_checkpoint, write_config, write_metrics, write_policy,
                             write_policy_history, write_transitions)

# Every name a run holds, each refused as a link (transitions/'s entries are added as found).
ENTRIES = (CONFIG, METRICS, POLICY, POLICIES, CHECKPOINT, PICKLED_CHECKPOINT, TRANSITIONS, LOCK)


# -- locking and clean-up ------------------------------------------------------------------------


class _Lock:
    """An exclusive flock on <folder>/<name> holding the writer's pid; released when closed or
    when the process ends. `shown`: the path the refusal names (default: `folder`)."""

    def __init__(self, folder, name=LOCK, shown=None):
        path = folder if shown is None else shown
        self.fd = None
        try:
            self.fd = open_lock_file(pathlib.Path(folder) / name)
        except LinkError as error:
            raise RunDirectoryError(str(error)) from None
        try:
            fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            holder = os.pread(self.fd, 64, 0).decode(errors="replace").strip() or "unknown"
            self.close()
            if error.errno in (errno.EAGAIN, errno.EACCES):
                raise RunDirectoryError(
                    f"{path} is being written by another process (pid {holder}); wait for it "
                    "to finish or stop it") from None
            raise
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, f"{os.getpid()}\n".encode(), 0)

    def close(self):
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    __del__ = close  # a Run dropped without close() releases its directory too


def wait_for_writer(path, timeout=30.0):
    """Waits (up to `timeout` s) while another process holds run `path`'s writer lock (a
    worker of an interrupted sweep may still be exiting); RunDirectoryError naming the holder
    after that."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            _Lock(path).close()
            return
        except RunDirectoryError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def refuse_links_in(path):
    """RunDirectoryError naming the first file or folder of run `path` that is a link (or
    lies in a linked folder), or a folder where a file belongs (or the reverse): nothing is
    written through a link, nothing half-written beside a folder in a file's place."""
    names = list(ENTRIES)
    if (path / TRANSITIONS).is_dir() and not (path / TRANSITIONS).is_symlink():
        names += [f"{TRANSITIONS}/{entry.name}" for entry in (path / TRANSITIONS).iterdir()
                  if not entry.name.endswith(".tmp")]  # a temporary is deleted, link or not
    try:
        refuse_links(path, names)
    except LinkError as error:
        raise RunDirectoryError(str(error)) from None
    for name in names:
        entry = path / name
        if entry.exists() and entry.is_dir() != (name == TRANSITIONS):
            found, kept = ("folder", "file") if entry.is_dir() else ("file", "folder")
            raise RunDirectoryError(f"{entry}: a {found} where the run keeps a {kept}")


def _remove_stale_temporaries(path):
    """Temporary files a killed writer left (``.NAME.XXXX.tmp``); call while holding the lock,
    after refuse_links_in (a linked temporary is unlinked itself, never followed)."""
    for folder in (path, path / TRANSITIONS):
        if folder.is_dir() and not folder.is_symlink():
            for stale in folder.glob(".*.tmp"):
                with contextlib.suppress(OSError):
                    stale.unlink()


class Run:
    """A training run bound to its directory; holds the directory's writer lock while alive."""

    def __init__(self, path, trainer, rows, history, lock):
        self.path = pathlib.Path(path)
        self.trainer = trainer
        self.rows = rows
        self.history = history  # policy parameters after each update, row 0 the initial
        self._lock = lock

    @classmethod
    def create(cls, path, config):
        """A new run in `path`, which must not exist or be an empty directory.

        The run is built in a hidden temporary directory beside `path` (config, initial
        evaluation, first checkpoint) and renamed to `path` when complete; while it is built,
        ``.NAME.lock`` beside it keeps a second writer of the same `path` out.
        """
        given = pathlib.Path(path)
        trainer = Trainer(config)  # checks every setting before anything is written
        if given.exists() and not given.is_dir():
            raise RunDirectoryError(f"{given} exists and is not a directory")
        # `path` a link to an (empty) directory: the user's choice; the run is made there
        path = given.resolve() if given.is_symlink() else given
        path.parent.mkdir(parents=True, exist_ok=True)
        creating = _Lock(path.parent, f".{path.name}{LOCK}", shown=given)
        try:
            if is_run(path):
                _Lock(path).close()  # refuses, naming the pid, while another process writes it
                raise RunDirectoryError(
                    f"{given} already holds a run; pass --resume to continue it")
            if path.is_dir() and any(path.iterdir()):
                raise RunDirectoryError(f"{given} exists and is not empty; choose a new directory")
            for stale in path.parent.glob(f".{path.name}.{'?' * 8}.creating"):
                # a killed creation's (we hold its lock); rmtree refuses a link, never follows it
                shutil.rmtree(stale, ignore_errors=True)
            building = pathlib.Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.",
                                                     suffix=".creating"))
            lock = None
            try:
                os.chmod(building, 0o777 & ~current_umask())
                lock = _Lock(building)
                write_config(building, trainer.config)
                run = cls(building, trainer, [trainer.initial_row()], [trainer.policy.params],
                          lock)
                run._save()
                os.rename(building, path)  # replaces the empty directory `path` if there is one
            except BaseException:
                if lock is not None:
                    lock.close()
                shutil.rmtree(building, ignore_errors=True)
                raise
        finally:
            with contextlib.suppress(OSError):
                os.unlink(path.parent / f".{path.name}{LOCK}")
            creating.close()
        run.path = given
        return run

    @classmethod
    def resume(cls, path, overrides=None):
        """Continues the run in `path`; `overrides` (explicit settings) must agree with it,
        except ``updates``, which may extend the run (not shrink it)."""
        path = pathlib.Path(path)
        if path.is_dir():
            refuse_links_in(path)
        written = read_config(path)
        lock = _Lock(path)
        try:
            refuse_links_in(path)  # again, now that no other writer can change it
            _remove_stale_temporaries(path)
            config = resolve(written, path / CONFIG)
            state = cls._read_state(path)
            saved = state["config"]
            # config.json may already hold an extension whose first checkpoint was not written
            if (dataclasses.replace(config, updates=saved.updates) != saved
                    or config.updates < saved.updates):
                raise RunDirectoryError(
                    f"{path}: config.json does not match the checkpoint's config")
            for key, value in (overrides or {}).items():
                if key != "updates" and getattr(config, key) != value:
                    raise RunDirectoryError(
                        f"{path}: --{key.replace('_', '-')} {value} contradicts the run's "
                        f"config.json ({key} = {getattr(config, key)!r})")
            updates = (overrides or {}).get("updates", config.updates)
            if updates < config.updates:
                raise RunDirectoryError(
                    f"{path}: the run is set to {config.updates} updates; --updates {updates} "
                    "would shrink it (a resumed run can only be extended)")
            config = dataclasses.replace(config, updates=updates)
            trainer = Trainer(config)
            trainer.restore(state["params"], state["model"], state["data"], state["update"],
                            state["rows"], state["direction"])
            run = cls(path, trainer, state["rows"], state["history"], lock)
            run._repair()
            write_config(path, config)
            run._save()
        except BaseException:
            lock.close()
            raise
        return run

    @staticmethod
    def _read_state(path):
        if (path / CHECKPOINT).is_file():
            return read_checkpoint(path)
        if (path / PICKLED_CHECKPOINT).is_file():
            raise RunDirectoryError(
                f"{path / PICKLED_CHECKPOINT} is a pickle, which hetpg never reads (a pickle "
                "can run code): the run was written by a hetpg too old to resume")
        raise RunDirectoryError(f"{path} has a config but no {CHECKPOINT}: not resumable")

    def _repair(self):
        """Rewrites every transition log the checkpoint's updates made that is missing or
        damaged (update i's seeds and the policy before it determine it exactly)."""
        shape = LogShape.of(self.trainer.config)
        for update in range(1, self.trainer.update + 1):
            try:
                read_transitions(self.path, update, shape)
            except RunDirectoryError:
                log = self.trainer.update_transitions(update - 1, self.history[update - 1])
                write_transitions(self.path, update, log)

    @property
    def done(self):
        return self.trainer.update >= self.trainer.config.updates

    def step(self):
        """One update; all its files written before it returns."""
        row, transitions = self.trainer.step()
        write_transitions(self.path, self.trainer.update, transitions)
        self.rows.append(row)
        self.history.append(self.trainer.policy.params)
        self._save()
        return row

    def close(self):
        """Releases the directory's writer lock (also released when the process ends)."""
        self._lock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _save(self):
        # The derived files first, the checkpoint last: a checkpoint always has its files.
        write_metrics(self.path, self.rows)
        write_policy(self.path, self.trainer.policy)
        write_policy_history(self.path, self.history)
        write_checkpoint(self.path, self.trainer, self.rows, self.history)
