"""Run directories: config, metrics, policy, per-update transition logs and a resumable checkpoint.

    <run>/config.json              every setting (hetpg.pg.Config), written once
    <run>/metrics.csv              one row per update (row 0: the initial policy)
    <run>/policy.npz               the latest policy: ``params`` and its ``spec`` (JSON)
    <run>/policies.npz             ``params`` (updates + 1, d): row i after update i, row 0 initial
    <run>/checkpoint.pkl           trainer state after the last completed update
    <run>/transitions/update-NNNN.npz   the true-environment transitions of update NNNN

Every file is written atomically (hetpg.data.write_atomic). The checkpoint is written after the
update's transitions, so a run killed at any point resumes at the first update whose checkpoint
is missing and re-creates exactly the files that update writes: nothing logged is lost and the
resumed run ends with the numbers of an uninterrupted one.
"""

import csv
import dataclasses
import io
import json
import pathlib
import pickle
import zipfile

import numpy as np

from hetpg import checks
from hetpg.data import write_atomic, write_json
from hetpg.pg import Config, Trainer
from hetpg.policy import policy_from_dict

CONFIG = "config.json"
METRICS = "metrics.csv"
POLICY = "policy.npz"
POLICIES = "policies.npz"
CHECKPOINT = "checkpoint.pkl"
TRANSITIONS = "transitions"
_CHECKPOINT_VERSION = 1
# How runs written before a setting existed behave: the value that reproduces what the code did
# then. Kept apart from today's defaults (hetpg.domains.Defaults), which may change without
# changing how an old run resumes.
LEGACY_SETTINGS = {"step_rule": "capped", "line_search": 0, "explore": 0.0, "max_iter": 10,
                   "schedule": "fixed", "schedule_decay": 50.0}


class RunDirectoryError(ValueError):
    """A directory that is not a run, or a run that does not match what was asked."""


def is_run(path):
    return (pathlib.Path(path) / CONFIG).is_file()


def _with_legacy_defaults(values):
    """A saved config with the settings it predates filled by what those runs did
    (``LEGACY_SETTINGS``), not by today's domain defaults."""
    return {**LEGACY_SETTINGS, **values}


def read_config(path):
    path = pathlib.Path(path)
    if not is_run(path):
        raise RunDirectoryError(f"{path} is not a hetpg run directory (no {CONFIG})")
    try:
        values = json.loads((path / CONFIG).read_text())
        return Config(**_with_legacy_defaults(values))
    except (json.JSONDecodeError, TypeError) as error:
        raise RunDirectoryError(f"{path / CONFIG} is not a valid run config: {error}") from error


def _number(text):
    if text in ("", None):
        return np.nan
    if text in ("True", "False"):  # em_converged in runs written before it became 0/1
        return float(text == "True")
    return float(text)


def read_metrics(path):
    """metrics.csv of run `path` as column -> (rows,) float arrays (blank -> NaN).

    Raises RunDirectoryError naming the file for a missing file, no rows, a missing ``update``
    or ``true_return`` column, or a value that is not a number.
    """
    file = pathlib.Path(path) / METRICS
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {METRICS}")
    with open(file, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise RunDirectoryError(f"{file} holds no rows")
    missing = [c for c in ("update", "true_return") if c not in rows[0]]
    if missing:
        raise RunDirectoryError(f"{file}: missing column(s) {missing}")
    columns = {}
    for column in rows[0]:
        values = []
        for i, row in enumerate(rows):
            try:
                values.append(_number(row[column]))
            except (TypeError, ValueError):
                raise RunDirectoryError(
                    f"{file}: row {i + 1}, column {column!r}: {row[column]!r} is not a number"
                ) from None
        columns[column] = np.array(values)
    return columns


def read_policy(path):
    """The policy saved in run `path` (or a policy.npz file)."""
    path = pathlib.Path(path)
    file = path / POLICY if path.is_dir() else path
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {POLICY}")
    with np.load(file) as data:
        spec = json.loads(str(data["spec"]))
    return policy_from_dict(spec)


def read_policy_history(path):
    """Parameters (updates + 1, d) of run `path` after every update (row 0: the initial)."""
    file = pathlib.Path(path) / POLICIES
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {POLICIES}")
    try:
        with np.load(file) as data:
            return np.asarray(data["params"], dtype=np.float64)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as error:
        raise RunDirectoryError(f"{file}: not a policy history ({error})") from error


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
    columns = list(dict.fromkeys(key for row in rows for key in row))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(pathlib.Path(path) / METRICS, lambda f: f.write(buffer.getvalue().encode()))


class Run:
    """A training run bound to its directory."""

    def __init__(self, path, trainer, rows, history):
        self.path = pathlib.Path(path)
        self.trainer = trainer
        self.rows = rows
        self.history = history  # policy parameters after each update, row 0 the initial

    @classmethod
    def create(cls, path, config):
        """A new run in `path`, which must not already hold a run."""
        path = pathlib.Path(path)
        if is_run(path):
            raise RunDirectoryError(f"{path} already holds a run; pass --resume to continue it")
        if path.exists() and any(path.iterdir()):
            raise RunDirectoryError(f"{path} exists and is not empty; choose a new directory")
        trainer = Trainer(config)
        path.mkdir(parents=True, exist_ok=True)
        write_config(path, trainer.config)
        run = cls(path, trainer, [trainer.initial_row()], [trainer.policy.params])
        run._save()
        return run

    @classmethod
    def resume(cls, path, overrides=None):
        """Continues the run in `path`; `overrides` (explicit settings) must agree with it."""
        path = pathlib.Path(path)
        try:
            config = read_config(path).resolved()
        except checks.SettingError as error:
            raise RunDirectoryError(f"{path / CONFIG}: {error}") from error
        for key, value in (overrides or {}).items():
            if key == "updates":
                continue  # a resumed run may be extended
            if getattr(config, key) != value:
                raise RunDirectoryError(
                    f"{path}: --{key.replace('_', '-')} {value} contradicts the run's "
                    f"config.json ({key} = {getattr(config, key)!r})")
        checkpoint = path / CHECKPOINT
        if not checkpoint.is_file():
            raise RunDirectoryError(f"{path} has a config but no {CHECKPOINT}: not resumable")
        with open(checkpoint, "rb") as f:
            state = pickle.load(f)
        if state.get("version") != _CHECKPOINT_VERSION:
            raise RunDirectoryError(f"{checkpoint}: unknown checkpoint version")
        if _with_legacy_defaults(state["config"]) != dataclasses.asdict(config):
            raise RunDirectoryError(f"{path}: config.json does not match the checkpoint's config")
        if overrides and "updates" in overrides and overrides["updates"] != config.updates:
            config = dataclasses.replace(config, updates=overrides["updates"])
            write_config(path, config)
        trainer = Trainer(config)
        trainer.policy = trainer.policy.with_params(state["params"])
        trainer.model, trainer.data, trainer.update = state["model"], state["data"], state["update"]
        return cls(path, trainer, state["rows"], state["history"])

    @property
    def done(self):
        return self.trainer.update >= self.trainer.config.updates

    def step(self):
        """One update; all its files written before it returns."""
        row, transitions = self.trainer.step()
        transitions.save(self.path / TRANSITIONS / f"update-{self.trainer.update:04d}.npz")
        self.rows.append(row)
        self.history.append(self.trainer.policy.params)
        self._save()
        return row

    def _save(self):
        trainer = self.trainer
        state = dict(version=_CHECKPOINT_VERSION, config=dataclasses.asdict(trainer.config),
                     update=trainer.update, params=trainer.policy.params, model=trainer.model,
                     data=trainer.data, rows=self.rows, history=self.history)
        write_atomic(self.path / CHECKPOINT, lambda f: pickle.dump(state, f))
        write_metrics(self.path, self.rows)
        write_policy(self.path, trainer.policy)
        write_policy_history(self.path, self.history)
