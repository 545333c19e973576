"""The files of a run directory: one schema and one reader (and writer) per file.

    config.json       a JSON object of hetpg.pg.Config fields; settings a run predates are
                      filled by ``LEGACY_SETTINGS``; every value passes Config.check
    metrics.csv       a header naming ``update`` and ``true_return``, then one row per update,
                      updates 0, 1, 2, ... in order; every cell a number or blank; at most
                      ``MAX_METRICS_BYTES``
    policy.npz        ``params`` float64 (d,) and ``spec`` a string: the JSON of
                      ``Policy.to_dict()``, whose policy has d = the domain's parameters and
                      exactly ``params``
    policies.npz      ``params`` float64 (rows, d), rows <= updates + 1 (as many as metrics.csv
                      has, when it is there)
    checkpoint.npz    ``meta``, a string: JSON {format, version, config, update, rows, model};
                      ``params`` float64 (d,) = ``history[-1]``; ``history`` float64
                      (update + 1, d); ``direction`` float64 (d,), the averaged unit
                      gradient (only with momentum > 0, once there is one); ``data:<field>``
                      the kept Transitions (0 rows unless ``accumulate``); ``model:<key>`` the arrays of the model's state
                      (hetpg.gp.state.LAYOUTS, n <= the rows the data allows, d = n_state +
                      n_actions, m = n_state, hyperparameters inside the box the fit searches)
    transitions/update-NNNN.npz   the Transitions fields (hetpg.data), float64 (rows, n), (rows,
                      m), (rows,) and int64 ``episode``, rows <= ``LogShape.rows``

d, n_state and n_actions are the domain's (the config's ``domain``); the rows of one update's
log are at most trajectories x (horizon + 1) (an episode is ``horizon`` steps; runs written
before the time limit was rounded down could take one more). Every ``.npz`` is read through
hetpg.files.NpzArchive: each member's dtype and shape are checked from its header before any
data is read, so a member declaring more than the config allows is refused unread. Every
failure is a RunDirectoryError naming the file.
"""

import csv
import dataclasses
import io
import json
import math
import pathlib
import warnings

import numpy as np

from hetpg import checks, domains, gp
from hetpg.data import FIELDS as TRANSITION_FIELDS
from hetpg.data import Transitions
from hetpg.files import (FileFormatError, NpzArchive, parse_json, read_json, write_atomic,
                         write_csv, write_json)
from hetpg.gp import box
from hetpg.gp.state import DATA_ARRAYS, LAYOUTS  # the keys and axes of every model state
from hetpg.pg import Config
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
MAX_METRICS_BYTES = 64 * 2**20  # a 200-update run's metrics.csv is about 60 kB
_MAX_PARAMS = 10**6  # a policy read without its run's config (a policy.npz alone)
_MAX_HISTORY = 10**6
# How runs written before a setting existed behave: the value that reproduces what the code did
# then. Kept apart from today's defaults (hetpg.domains.Defaults), which may change without
# changing how an old run resumes.
LEGACY_SETTINGS = {"step_rule": "capped", "line_search": 0, "explore": 0.0, "max_iter": 10,
                   "schedule": "fixed", "schedule_decay": 50.0, "search": "full",
                   "estimator": gp.PAPER, "verify": False, "momentum": 0.0}


class RunDirectoryError(ValueError):
    """A directory that is not a run, a damaged file of a run, or a run that does not match
    what was asked. The message names the path."""


def is_run(path):
    return (pathlib.Path(path) / CONFIG).is_file()


@dataclasses.dataclass(frozen=True)
class LogShape:
    """What a run's config allows its files to hold: n_state, n_actions, n_params (d), the
    rows of one update's transition log at most (``rows``), the updates and trajectories."""

    n_state: int
    n_actions: int
    n_params: int
    rows: int
    updates: int
    trajectories: int

    @classmethod
    def of(cls, config):
        """The shapes of a resolved Config's run."""
        domain = domains.get(config.domain)
        policy = domain.make_policy()
        return cls(domain.n_state, policy.n_actions, policy.n_params,
                   config.trajectories * (config.horizon + 1), config.updates,
                   config.trajectories)


def _refused(error, file, what):
    """FileFormatError `error` (which names `file`) as RunDirectoryError '`file`: not `what`
    (why)'."""
    reason = str(error).removeprefix(f"{file}: ")
    return RunDirectoryError(f"{file}: not {what} ({reason})")


# -- config.json ---------------------------------------------------------------------------------


def config_from_values(values, source):
    """Config(**values) with ``LEGACY_SETTINGS`` under it, or RunDirectoryError naming
    `source`."""
    if not isinstance(values, dict):
        raise RunDirectoryError(f"{source} is not a valid run config: expected a JSON object")
    try:
        return Config(**{**LEGACY_SETTINGS, **values})
    except TypeError as error:
        raise RunDirectoryError(f"{source} is not a valid run config: {error}") from error


def resolve(config, source):
    """config.resolved() or RunDirectoryError naming `source` and the setting."""
    try:
        return config.resolved()
    except checks.SettingError as error:
        raise RunDirectoryError(f"{source}: {error}") from error


def read_config(path):
    """The Config of run `path` as written (unset settings None); every value checked."""
    path = pathlib.Path(path)
    if not path.exists():
        raise RunDirectoryError(f"{path} does not exist")
    if not is_run(path):
        raise RunDirectoryError(f"{path} is not a hetpg run directory (no {CONFIG})")
    try:
        values = read_json(path / CONFIG)
    except FileFormatError as error:
        reason = str(error).removeprefix(f"{path / CONFIG}: ")
        raise RunDirectoryError(f"{path / CONFIG} is not a valid run config: {reason}") from None
    config = config_from_values(values, path / CONFIG)
    resolve(config, path / CONFIG)
    return config


def write_config(path, config):
    """Writes `config` (a hetpg.pg.Config) as run `path`'s config.json."""
    write_json(pathlib.Path(path) / CONFIG, dataclasses.asdict(config), root=path)


def _shape_of(path):
    return LogShape.of(resolve(read_config(path), pathlib.Path(path) / CONFIG))


# -- metrics.csv ---------------------------------------------------------------------------------


def _number(text):
    if text == "":
        return np.nan
    if text in ("True", "False"):  # em_converged in runs written before it became 0/1
        return float(text == "True")
    return float(text)


def read_metrics(path):
    """metrics.csv of run `path` as column -> (rows,) float arrays (blank -> NaN).

    Raises RunDirectoryError naming the file for a missing file, one larger than
    ``MAX_METRICS_BYTES``, no rows, a missing ``update`` or ``true_return`` column, a row with
    too few or too many values, a file cut short (the writer ends every row with a newline), a
    value that is not a number, or updates that are not 0, 1, 2, ... in order.
    """
    file = pathlib.Path(path) / METRICS
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {METRICS}")
    try:
        if file.stat().st_size > MAX_METRICS_BYTES:
            raise RunDirectoryError(f"{file}: larger than the {MAX_METRICS_BYTES} bytes a "
                                    "run's metrics may hold")
        text = file.read_text()
    except (OSError, UnicodeDecodeError) as error:
        raise RunDirectoryError(f"{file}: unreadable ({error})") from error
    if text and not text.endswith("\n"):
        raise RunDirectoryError(f"{file}: the last row is cut short (no final newline)")
    try:
        lines = list(csv.reader(io.StringIO(text)))
    except csv.Error as error:
        raise RunDirectoryError(f"{file}: not CSV ({error})") from None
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


def write_metrics(path, rows):
    """Writes metrics.csv of run `path`: one row (dict) per update, columns in first-seen order."""
    write_csv(pathlib.Path(path) / METRICS, rows, root=path)


# -- policy.npz and policies.npz -----------------------------------------------------------------


def _open(file, what):
    try:
        return NpzArchive(file)
    except FileFormatError as error:
        raise _refused(error, file, what) from None


def _members(archive, names, what):
    if set(archive.headers) != set(names):
        raise RunDirectoryError(f"{archive.path}: not {what} (members {sorted(archive.headers)}"
                                f", expected {sorted(names)})")


def read_policy(path):
    """The policy saved in run `path` (or a policy.npz file: then any number of parameters)."""
    path = pathlib.Path(path)
    file = path / POLICY if path.is_dir() else path
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {POLICY}")
    shape = _shape_of(path) if path.is_dir() else None
    d = range(1, _MAX_PARAMS + 1) if shape is None else shape.n_params
    with _open(file, "a saved policy") as archive:
        _members(archive, ("params", "spec"), "a saved policy")
        try:
            archive.check("params", "f", (d,))
            params = archive.read("params")
            spec = parse_json(archive.read_text("spec"), f"{file}: member 'spec'")
        except FileFormatError as error:
            raise _refused(error, file, "a saved policy") from None
    try:
        if not isinstance(spec, dict):
            raise ValueError("spec: expected a JSON object")
        policy = policy_from_dict(spec)
    except (KeyError, ValueError, TypeError, AttributeError) as error:
        raise RunDirectoryError(f"{file}: not a saved policy ({error!r})") from error
    if not np.array_equal(policy.params, params):
        raise RunDirectoryError(f"{file}: not a saved policy (its spec's parameters are not "
                                "its 'params')")
    if shape is not None and policy.n_actions != shape.n_actions:
        raise RunDirectoryError(f"{file}: a policy of {policy.n_actions} actions; the run's "
                                f"domain has {shape.n_actions}")
    return policy


def write_policy(path, policy):
    spec = json.dumps(policy.to_dict())
    write_atomic(pathlib.Path(path) / POLICY,
                 lambda f: np.savez(f, params=policy.params, spec=np.array(spec)), root=path)


def read_policy_history(path):
    """Parameters (updates + 1, d) of run `path` after every update (row 0: the initial)."""
    file = pathlib.Path(path) / POLICIES
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {POLICIES}")
    shape = _shape_of(path)
    with _open(file, "a policy history") as archive:
        _members(archive, ("params",), "a policy history")
        try:
            archive.check("params", "f", (range(1, shape.updates + 2), shape.n_params))
            params = archive.read("params")
        except FileFormatError as error:
            raise _refused(error, file, "a policy history") from None
    if (pathlib.Path(path) / METRICS).is_file():
        rows = len(read_metrics(path)["update"])
        if rows != len(params):
            raise RunDirectoryError(f"{file}: {len(params)} policies for the {rows} rows of "
                                    f"{METRICS} (an interrupted run: --resume rewrites both)")
    return params


def write_policy_history(path, params):
    """Writes policies.npz of run `path`: ``params`` (updates + 1, d)."""
    history = np.asarray(params, dtype=np.float64)
    write_atomic(pathlib.Path(path) / POLICIES, lambda f: np.savez(f, params=history), root=path)


# -- transitions/update-NNNN.npz -----------------------------------------------------------------


def transition_file(path, update):
    """The transition log's path of update `update` (1-based) of run `path`."""
    return pathlib.Path(path) / TRANSITIONS / f"update-{update:04d}.npz"


def read_transitions(path, update, shape=None):
    """The transition log of update `update` (1-based) of run `path`; shape: its LogShape
    (None: read from its config.json)."""
    file = transition_file(path, update)
    if not file.is_file():
        raise RunDirectoryError(f"{path} has no {file.relative_to(path)}")
    shape = _shape_of(path) if shape is None else shape
    try:
        log = Transitions.load(file, shape.n_state, shape.n_actions, shape.rows)
    except FileFormatError as error:
        raise _refused(error, file, "a transition log") from None
    if not all(np.all(np.isfinite(getattr(log, f))) for f in TRANSITION_FIELDS):
        raise RunDirectoryError(f"{file}: not a transition log (NaN or inf)")
    if len(log) and not (0 <= log.episode.min() and log.episode.max() < shape.trajectories
                         and np.all(np.diff(log.episode) >= 0)):
        raise RunDirectoryError(f"{file}: not a transition log (episode indices not in order "
                                f"in [0, {shape.trajectories}))")
    return log


def write_transitions(path, update, log):
    log.save(transition_file(path, update), root=path)


# -- checkpoint.npz ------------------------------------------------------------------------------


def _split_state(prefix, state, arrays):
    """Arrays of a flat state dict into `arrays` under `prefix`; the rest returned (JSON)."""
    rest = {}
    for key, value in state.items():
        if isinstance(value, np.ndarray):
            arrays[prefix + key] = value
        else:
            rest[key] = value
    return rest


def write_checkpoint(path, trainer, rows, history):
    arrays = {"params": trainer.policy.params, "history": np.asarray(history, np.float64)}
    if trainer.direction is not None:
        arrays["direction"] = trainer.direction
    for field in TRANSITION_FIELDS:
        arrays["data:" + field] = getattr(trainer.data, field)
    model = None if trainer.model is None else _split_state("model:", trainer.model.state(),
                                                            arrays)
    meta = dict(format=CHECKPOINT_FORMAT, version=CHECKPOINT_VERSION,
                config=dataclasses.asdict(trainer.config), update=trainer.update, rows=rows,
                model=model)
    arrays["meta"] = np.array(json.dumps(meta))
    write_atomic(pathlib.Path(path) / CHECKPOINT, lambda f: np.savez(f, **arrays), root=path)


def _integer(value):
    return isinstance(value, int) and not isinstance(value, bool)


def _check_meta(meta, file):
    """The checkpoint's meta (a dict) checked against its schema; returns its resolved Config."""
    if not isinstance(meta, dict):
        raise RunDirectoryError(f"{file}: meta: expected a JSON object")
    if meta.get("format") != CHECKPOINT_FORMAT or meta.get("version") != CHECKPOINT_VERSION:
        raise RunDirectoryError(
            f"{file}: not a valid run checkpoint (format {meta.get('format')!r} version "
            f"{meta.get('version')!r}, expected {CHECKPOINT_FORMAT!r} version "
            f"{CHECKPOINT_VERSION})")
    missing = [k for k in ("config", "update", "rows", "model") if k not in meta]
    if missing:
        raise RunDirectoryError(f"{file}: meta: missing {missing}")
    config = resolve(config_from_values(meta["config"], f"{file} (meta.config)"),
                     f"{file} (meta.config)")
    update, rows = meta["update"], meta["rows"]
    if not _integer(update) or not 0 <= update <= config.updates:
        raise RunDirectoryError(f"{file}: meta.update: expected an integer in [0, "
                                f"{config.updates}], got {update!r}")
    if not isinstance(rows, list) or len(rows) != update + 1:
        raise RunDirectoryError(f"{file}: meta.rows: expected a list of {update + 1} metrics "
                                f"rows (updates 0..{update}), got "
                                f"{len(rows) if isinstance(rows, list) else type(rows).__name__}")
    for i, row in enumerate(rows):
        if not (isinstance(row, dict) and row.get("update") == i and _integer(row["update"])
                and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                        for v in row.values())):
            raise RunDirectoryError(f"{file}: meta.rows[{i}]: expected an object of numbers "
                                    f"with update {i}")
    if (meta["model"] is None) != (update == 0) or not (
            meta["model"] is None or isinstance(meta["model"], dict)):
        raise RunDirectoryError(f"{file}: meta.model: expected null at update 0 and a model "
                                f"state (an object) after, got {type(meta['model']).__name__} "
                                f"at update {update}")
    return config


def _model_arrays(archive, config, shape, data_rows):
    """The model arrays of the checkpoint checked against the model's layout: {key: array}."""
    name = "HeteroscedasticGP" if config.model == "het" else "GP"
    layout = LAYOUTS[name]
    keys = [(k, s) for k, s, _ in DATA_ARRAYS + layout.arrays]
    d = shape.n_state + shape.n_actions
    n = (range(2, shape.rows + 1) if not config.accumulate else data_rows)
    dims = {"n": n, "d": d, "m": shape.n_state, "d+1": d + 1, "d+2": d + 2}
    kinds = {k: kind for k, _, kind in layout.arrays}
    expected = {"model:" + k for k, _ in keys}
    present = {k for k in archive.headers if k.startswith("model:")}
    if present != expected:
        raise RunDirectoryError(f"{archive.path}: the model arrays are {sorted(present)}, a "
                                f"{name} state (the config's model) has {sorted(expected)}")
    for key, axes in keys:
        archive.check("model:" + key, "i" if kinds.get(key) == "count" else "f",
                      tuple(dims[a] for a in axes))
    arrays = {key: archive.read("model:" + key) for key, _ in keys}
    if len({len(arrays[k]) for k in ("X", "Y", "z", "z_noise") if k in arrays}) != 1:
        raise RunDirectoryError(f"{archive.path}: the model arrays disagree on n")
    # A fit keeps its hyperparameters inside the box it searches (hetpg.gp.box); outside it a
    # finite value can still overflow the kernel (exp(1e308)).
    # With estimator "leverage" the h-process's last entry is not searched: it records the log
    # root mean square of z's known noise (hetpg.gp.estimators.Leverage.fit_h), which is large
    # on an output with almost no noise, and nothing computes with it; it is only finite.
    boxes = ({"hyperparameters": box.bounds(d, True)} if name == "GP" else
             {"f_hyperparameters": box.bounds(d, False),
              "h_hyperparameters": box.bounds(d, True, box.LOG_H_NOISE_BOUNDS)})
    if name != "GP" and config.estimator == gp.LEVERAGE:
        boxes["h_hyperparameters"] = box.bounds(d, False) + [(-np.inf, np.inf)]
    for key, bounds in boxes.items():
        low, high = np.array(bounds).T
        values = arrays[key]
        if not np.all(np.isfinite(values) & (values >= low - 1e-9) & (values <= high + 1e-9)):
            raise RunDirectoryError(f"{archive.path}: model:{key} lies outside the box a fit "
                                    f"searches (hetpg.gp.box; values from {values.min():.3g} "
                                    f"to {values.max():.3g})")
    return arrays


def _restore_model(state, file):
    """gp.from_state(state), or RunDirectoryError unless the model predicts finite means and
    variances at (the first of) its own training inputs: a state every check passes can still
    be absurd (its overflow warnings are this error, not output)."""
    inputs = state["X"][:8] * state["x_std"] + state["x_mean"]
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        model = gp.from_state(state)
        mean, var = model.predict(inputs)
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)):
        raise RunDirectoryError(f"{file}: the model state does not predict (non-finite or "
                                "negative values at its own training inputs)")
    return model


def read_checkpoint(path):
    """The checkpoint of run `path` as a dict: config (resolved Config), update, rows, params,
    history (list), data (Transitions), model (fitted GP or None). Every member is checked
    against the schema its config gives (module docstring) before it is read."""
    file = pathlib.Path(path) / CHECKPOINT
    with _open(file, "a run checkpoint") as archive:
        try:
            meta = parse_json(archive.read_text("meta"), f"{file}: member 'meta'")
            config = _check_meta(meta, file)
            shape = LogShape.of(config)
            update = meta["update"]
            fixed = {"meta", "params", "history", "direction",
                     *("data:" + f for f in TRANSITION_FIELDS)}
            unexpected = set(archive.headers) - fixed - {k for k in archive.headers
                                                         if k.startswith("model:")}
            if unexpected:
                raise RunDirectoryError(f"{file}: unexpected members {sorted(unexpected)}")
            archive.check("params", "f", (shape.n_params,))
            archive.check("history", "f", (update + 1, shape.n_params))
            bound = update * shape.rows if config.accumulate else 0
            rows = archive.check("data:states", "f", (range(0, bound + 1), shape.n_state))[0]
            widths = {"actions": shape.n_actions, "next_states": shape.n_state,
                      "true_states": shape.n_state, "true_next": shape.n_state}
            for field, width in widths.items():
                archive.check("data:" + field, "f", (rows, width))
            archive.check("data:rewards", "f", (rows,))
            archive.check("data:episode", "i", (rows,))
            params, history = archive.read("params"), archive.read("history")
            direction = None
            if "direction" in archive.headers:
                if not config.momentum:
                    raise RunDirectoryError(f"{file}: a direction member, but the config's "
                                            "momentum is 0 (nothing is averaged)")
                archive.check("direction", "f", (shape.n_params,))
                direction = archive.read("direction")
                if not np.all(np.isfinite(direction)):
                    raise RunDirectoryError(f"{file}: direction holds NaN or inf")
            data = Transitions(**{f: archive.read("data:" + f) for f in TRANSITION_FIELDS})
            if not all(np.all(np.isfinite(getattr(data, f))) for f in TRANSITION_FIELDS):
                raise RunDirectoryError(f"{file}: the kept data hold NaN or inf")
            model = None
            if update > 0:
                state = dict(meta["model"])
                state.update(_model_arrays(archive, config, shape, rows))
                model = _restore_model(state, file)
            elif any(k.startswith("model:") for k in archive.headers):
                raise RunDirectoryError(f"{file}: model arrays at update 0 (no model yet)")
        except FileFormatError as error:
            raise _refused(error, file, "a valid run checkpoint") from None
        except (ValueError, TypeError, KeyError, ArithmeticError) as error:
            if isinstance(error, RunDirectoryError):
                raise
            raise RunDirectoryError(f"{file}: not a valid run checkpoint ({error})") from error
    if not np.array_equal(params, history[-1]):
        raise RunDirectoryError(f"{file}: params is not the last row of history")
    if not all(math.isfinite(v) for v in params) or not np.all(np.isfinite(history)):
        raise RunDirectoryError(f"{file}: params or history hold NaN or inf")
    return dict(config=config, update=update, rows=meta["rows"], params=params,
                history=list(history), data=data, model=model, direction=direction)
