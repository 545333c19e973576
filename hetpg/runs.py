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
- Readers that find a damaged file raise RunDirectoryError naming it.
"""

import contextlib
import csv
import dataclasses
import errno
import fcntl
import io
import json
import os
import pathlib
import shutil
import tempfile
import time
import zipfile

import numpy as np

from hetpg import checks, gp
from hetpg.data import FIELDS as TRANSITION_FIELDS
from hetpg.data import Transitions
from hetpg.files import current_umask, write_atomic, write_csv, write_json
from hetpg.pg import Config, Trainer
from hetpg.policy import policy_from_dict

CONFIG = "config.json"
METRICS = "metrics.csv"
POLICY = "policy.npz"
POLICIES = "policies.npz"
CHECKPOINT = "checkpoint.npz"
PICKLED_CHECKPOINT = "checkpoint.pkl"  # what hetpg wrote before the state format; refused
TRANSITIONS = "transitions"
LOCK = ".lock"
CHECKPOINT_FORMAT = "hetpg.run-checkpoint"
CHECKPOINT_VERSION = 2  # 1 was the pickle
# How runs written before a setting existed behave: the value that reproduces what the code did
# then. Kept apart from today's defaults (hetpg.domains.Defaults), which may change without
# changing how an old run resumes.
LEGACY_SETTINGS = {"step_rule": "capped", "line_search": 0, "explore": 0.0, "max_iter": 10,
                   "schedule": "fixed", "schedule_decay": 50.0, "search": "full",
                   "estimator": gp.PAPER}


class RunDirectoryError(ValueError):
    """A directory that is not a run, a damaged file of a run, or a run that does not match
    what was asked. The message names the path."""


def is_run(path):
    return (pathlib.Path(path) / CONFIG).is_file()


def _with_legacy_defaults(values):
    """A saved config with the settings it predates filled by what those runs did
    (``LEGACY_SETTINGS``), not by today's domain defaults."""
    return {**LEGACY_SETTINGS, **values}


def _config_from_values(values, source):
    """Config(**values) or RunDirectoryError naming `source`."""
    if not isinstance(values, dict):
        raise RunDirectoryError(f"{source} is not a valid run config: expected a JSON object")
    try:
        return Config(**_with_legacy_defaults(values))
    except TypeError as error:
        raise RunDirectoryError(f"{source} is not a valid run config: {error}") from error


def read_config(path):
    """The Config of run `path` as written (unset settings None)."""
    path = pathlib.Path(path)
    if not path.exists():
        raise RunDirectoryError(f"{path} does not exist")
    if not is_run(path):
        raise RunDirectoryError(f"{path} is not a hetpg run directory (no {CONFIG})")
    try:
        values = json.loads((path / CONFIG).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError) as error:
        raise RunDirectoryError(f"{path / CONFIG} is not a valid run config: {error}") from error
    return _config_from_values(values, path / CONFIG)


def _number(text):
    if text == "":
        return np.nan
    if text in ("True", "False"):  # em_converged in runs written before it became 0/1
        return float(text == "True")
    return float(text)


def read_metrics(path):
    """metrics.csv of run `path` as column -> (rows,) float arrays (blank -> NaN).

    Raises RunDirectoryError naming the file for a missing file, no rows, a missing ``update``
    or ``true_return`` column, a row with too few or too many values, a file cut short (the
    writer ends every row with a newline), a value that is not a number, or updates that are
    not 0, 1, 2, ... in order.
    """
    file = pathlib.Path(path) / METRICS
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {METRICS}")
    try:
        text = file.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise RunDirectoryError(f"{file}: unreadable ({error})") from error
    if text and not text.endswith("\n"):
        raise RunDirectoryError(f"{file}: the last row is cut short (no final newline)")
    reader = csv.reader(io.StringIO(text))
    lines = list(reader)
    if len(lines) < 2:
        raise RunDirectoryError(f"{file} holds no rows")
    header, rows = lines[0], lines[1:]
    missing = [c for c in ("update", "true_return") if c not in header]
    if missing:
        raise RunDirectoryError(f"{file}: missing column(s) {missing}")
    values = np.empty((len(rows), len(header)))
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise RunDirectoryError(
                f"{file}: row {i + 1} has {len(row)} values for {len(header)} columns")
        for k, cell in enumerate(row):
            try:
                values[i, k] = _number(cell)
            except ValueError:
                raise RunDirectoryError(
                    f"{file}: row {i + 1}, column {header[k]!r}: {cell!r} is not a number"
                ) from None
    columns = {name: values[:, k] for k, name in enumerate(header)}
    if not np.array_equal(columns["update"], np.arange(len(rows))):
        raise RunDirectoryError(
            f"{file}: updates are {columns['update'].tolist()}, expected 0, 1, 2, ... in order")
    return columns


def _load_npz(file, what):
    """The arrays of `file` (no pickles), or RunDirectoryError saying it is not `what`."""
    try:
        with np.load(file, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise RunDirectoryError(f"{file}: not {what} ({error})") from error


def read_policy(path):
    """The policy saved in run `path` (or a policy.npz file)."""
    path = pathlib.Path(path)
    file = path / POLICY if path.is_dir() else path
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {POLICY}")
    data = _load_npz(file, "a saved policy")
    try:
        return policy_from_dict(json.loads(str(data["spec"])))
    except (KeyError, ValueError, TypeError) as error:
        raise RunDirectoryError(f"{file}: not a saved policy ({error!r})") from error


def read_policy_history(path):
    """Parameters (updates + 1, d) of run `path` after every update (row 0: the initial)."""
    file = pathlib.Path(path) / POLICIES
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {POLICIES}")
    data = _load_npz(file, "a policy history")
    params = data.get("params")
    if params is None or params.ndim != 2 or not np.issubdtype(params.dtype, np.floating):
        raise RunDirectoryError(f"{file}: not a policy history (no 2-D float 'params')")
    return params.astype(np.float64)


def transition_file(path, update):
    """The transition log's path of update `update` (1-based) of run `path`."""
    return pathlib.Path(path) / TRANSITIONS / f"update-{update:04d}.npz"


def read_transitions(path, update):
    """The transition log of update `update` (1-based) of run `path`."""
    file = transition_file(path, update)
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {file.relative_to(path)}")
    try:
        return Transitions.load(file)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise RunDirectoryError(f"{file}: not a transition log ({error})") from error


def write_policy(path, policy):
    spec = json.dumps(policy.to_dict())
    write_atomic(pathlib.Path(path) / POLICY,
                 lambda f: np.savez(f, params=policy.params, spec=np.array(spec)))


def write_config(path, config):
    """Writes `config` (a hetpg.pg.Config) as run `path`'s config.json."""
    write_json(pathlib.Path(path) / CONFIG, dataclasses.asdict(config))


def write_policy_history(path, params):
    """Writes policies.npz of run `path`: ``params`` (updates + 1, d)."""
    history = np.asarray(params, dtype=np.float64)
    write_atomic(pathlib.Path(path) / POLICIES, lambda f: np.savez(f, params=history))


def write_metrics(path, rows):
    """Writes metrics.csv of run `path`: one row (dict) per update, columns in first-seen order."""
    write_csv(pathlib.Path(path) / METRICS, rows)


# -- the checkpoint ------------------------------------------------------------------------------


def _split_state(prefix, state, arrays):
    """Arrays of a flat state dict into `arrays` under `prefix`; the rest returned (JSON)."""
    rest = {}
    for key, value in state.items():
        if isinstance(value, np.ndarray):
            arrays[prefix + key] = value
        else:
            rest[key] = value
    return rest


def _write_checkpoint(path, trainer, rows, history):
    arrays = {"params": trainer.policy.params, "history": np.asarray(history, np.float64)}
    for field in TRANSITION_FIELDS:
        arrays["data:" + field] = getattr(trainer.data, field)
    model = None if trainer.model is None else _split_state("model:", trainer.model.state(),
                                                            arrays)
    meta = dict(format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION,
                config=dataclasses.asdict(trainer.config), update=trainer.update, rows=rows,
                model=model)
    arrays["meta"] = np.array(json.dumps(meta))
    write_atomic(pathlib.Path(path) / CHECKPOINT, lambda f: np.savez(f, **arrays))


def _read_checkpoint(path):
    """The checkpoint of run `path` as a dict: config (dict), update, rows, params, history,
    data (Transitions), model (fitted GP or None)."""
    file = pathlib.Path(path) / CHECKPOINT
    arrays = _load_npz(file, "a run checkpoint")
    try:
        meta = json.loads(str(arrays.pop("meta")))
        if meta.get("format") != CHECKPOINT_FORMAT or meta.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"format {meta.get('format')!r} version {meta.get('version')!r}, "
                             f"expected {CHECKPOINT_FORMAT!r} version {CHECKPOINT_VERSION}")
        model = None
        if meta["model"] is not None:
            state = dict(meta["model"])
            state.update({k[len("model:"):]: v for k, v in arrays.items()
                          if k.startswith("model:")})
            model = gp.from_state(state)
        data = Transitions(**{f: arrays["data:" + f] for f in TRANSITION_FIELDS})
        return dict(config=meta["config"], update=int(meta["update"]), rows=meta["rows"],
                    params=arrays["params"], history=list(arrays["history"]), data=data,
                    model=model)
    except (KeyError, ValueError, TypeError, json.JSONDecodeError) as error:
        raise RunDirectoryError(f"{file}: not a valid run checkpoint ({error!r})") from error


# -- locking and clean-up ------------------------------------------------------------------------


class _Lock:
    """An exclusive flock on <folder>/<name> holding the writer's pid; released when closed or
    when the process ends. `shown`: the path the refusal names (default: `folder`)."""

    def __init__(self, folder, name=LOCK, shown=None):
        path = folder if shown is None else shown
        self.fd = None
        self.fd = os.open(pathlib.Path(folder) / name, os.O_RDWR | os.O_CREAT, 0o666)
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


def _remove_stale_temporaries(path):
    """Temporary files a killed writer left (``.NAME.XXXX.tmp``); call while holding the lock."""
    for folder in (path, path / TRANSITIONS):
        if folder.is_dir():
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
        path = pathlib.Path(path)
        trainer = Trainer(config)  # checks every setting before anything is written
        if path.exists() and not path.is_dir():
            raise RunDirectoryError(f"{path} exists and is not a directory")
        path.parent.mkdir(parents=True, exist_ok=True)
        creating = _Lock(path.parent, f".{path.name}{LOCK}", shown=path)
        try:
            if is_run(path):
                _Lock(path).close()  # refuses, naming the pid, while another process writes it
                raise RunDirectoryError(
                    f"{path} already holds a run; pass --resume to continue it")
            if path.is_dir() and any(path.iterdir()):
                raise RunDirectoryError(f"{path} exists and is not empty; choose a new directory")
            for stale in path.parent.glob(f".{path.name}.{'?' * 8}.creating"):
                shutil.rmtree(stale, ignore_errors=True)  # a killed creation's (we hold its lock)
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
        run.path = path
        return run

    @classmethod
    def resume(cls, path, overrides=None):
        """Continues the run in `path`; `overrides` (explicit settings) must agree with it,
        except ``updates``, which may extend the run (not shrink it)."""
        path = pathlib.Path(path)
        written = read_config(path)
        lock = _Lock(path)
        try:
            _remove_stale_temporaries(path)
            state = cls._read_state(path)
            try:
                config = written.resolved()
            except checks.SettingError as error:
                raise RunDirectoryError(f"{path / CONFIG}: {error}") from error
            saved = _config_from_values(state["config"], path / CHECKPOINT)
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
            trainer.policy = trainer.policy.with_params(state["params"])
            trainer.model, trainer.data = state["model"], state["data"]
            trainer.update = state["update"]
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
            return _read_checkpoint(path)
        if (path / PICKLED_CHECKPOINT).is_file():
            raise RunDirectoryError(
                f"{path / PICKLED_CHECKPOINT} is a pickle, which hetpg never reads (a pickle "
                "can run code): the run was written by a hetpg too old to resume")
        raise RunDirectoryError(f"{path} has a config but no {CHECKPOINT}: not resumable")

    def _repair(self):
        """Rewrites every transition log the checkpoint's updates made that is missing or
        damaged (update i's seeds and the policy before it determine it exactly)."""
        for update in range(1, self.trainer.update + 1):
            try:
                read_transitions(self.path, update)
            except RunDirectoryError:
                log = self.trainer.update_transitions(update - 1, self.history[update - 1])
                log.save(transition_file(self.path, update))

    @property
    def done(self):
        return self.trainer.update >= self.trainer.config.updates

    def step(self):
        """One update; all its files written before it returns."""
        row, transitions = self.trainer.step()
        transitions.save(transition_file(self.path, self.trainer.update))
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
        _write_checkpoint(self.path, self.trainer, self.rows, self.history)
