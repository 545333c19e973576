"""The sweep tasks of the paper's experiments (the interface of ``hetpg.sweeps.Point``): a
training run and a Sec. 3.2 model test, each run, judged finished and summarised."""

import dataclasses
import json
import math
import os

import numpy as np

from hetpg import checks, domains, runs, sweeps
from hetpg.files import FileFormatError
from hetpg.sweeps import schema
from hetpg.experiments.model_test import ACTIONS, horizontal, model_test
from hetpg.gp import ESTIMATORS
from hetpg.pg import MODELS, Config


class TrainTask:
    """A training run (hetpg.runs) of ``Config(**settings)`` to its U updates."""

    FILES = (runs.CONFIG, runs.METRICS, runs.POLICIES, runs.POLICY)

    @staticmethod
    def config(settings):
        checks.known_settings(settings, [f.name for f in dataclasses.fields(Config)],
                              "a hetpg.pg.Config setting")
        return Config(**settings).resolved()

    @classmethod
    def check(cls, settings):
        """Raises hetpg.checks.SettingError naming a bad setting."""
        cls.config(settings)

    @classmethod
    def cost(cls, settings):
        """Relative run time, for running the longest first (a fit grows faster than its data)."""
        c = cls.config(settings)
        return c.updates * (c.trajectories * c.horizon) ** 2 * (3.0 if c.model == "het" else 1.0)

    @classmethod
    def run(cls, point, folder, on_update=None):
        """Creates or resumes the run in `folder` and trains it to U updates; its small files.

        on_update(done, total): called after every update (the in-process backend's progress).
        """
        config = cls.config(point.settings)
        if runs.is_run(folder):
            runs.wait_for_writer(folder)
            run = runs.Run.resume(folder, dataclasses.asdict(config))
        else:
            run = runs.Run.create(folder, config)
        with run:
            while not run.done:
                run.step()
                if on_update is not None:
                    on_update(run.trainer.update, run.trainer.config.updates)
        return {name: (folder / name).read_bytes() for name in cls.FILES}

    @classmethod
    def finished(cls, point, folder):
        """True when `folder` (results) holds this run with at least U updates; SweepError when
        it holds a run of other settings."""
        return cls.left_out(point, folder) is None and folder.is_dir()

    @classmethod
    def left_out(cls, point, folder):
        """Why results folder `folder` does not hold this run finished (None when it does, or
        when there is no folder); SweepError when it holds a run of other settings."""
        if not folder.is_dir():
            return None
        if not runs.is_run(folder):
            return f"no {runs.CONFIG}"
        config = cls.config(point.settings)
        try:
            written = runs.read_config(folder).resolved()
        except (runs.RunDirectoryError, ValueError) as error:
            raise sweeps.SweepError(f"{folder}: {error}") from error
        differing = [f.name for f in dataclasses.fields(Config) if f.name != "updates"
                     and getattr(written, f.name) != getattr(config, f.name)]
        if differing:
            name = differing[0]
            raise sweeps.SweepError(
                f"{folder / runs.CONFIG}: {name} is {getattr(written, name)!r} but the sweep "
                f"asks {getattr(config, name)!r}: the folder holds another sweep's run; remove "
                "it or choose another results directory")
        try:
            rows = len(runs.read_metrics(folder)["update"])
        except runs.RunDirectoryError as error:
            return str(error)  # damaged: the run is redone (resumed) and the folder replaced
        if rows < config.updates + 1:
            return (f"{runs.METRICS} holds {rows - 1} updates of the {config.updates} "
                    "asked")
        missing = [f for f in cls.FILES if not (folder / f).is_file()]
        return f"no {missing[0]}" if missing else None

    @staticmethod
    def summary(folder):
        """One line for a commit message: the final true return."""
        metrics = runs.read_metrics(folder)
        return (f"final true return {metrics['true_return'][-1]:.1f} after "
                f"{len(metrics['update']) - 1} updates")


_MODEL_TEST_CHECKS = dict(domain=lambda n, v: checks.choice(n, v, domains.NAMES),
                          model=lambda n, v: checks.choice(n, v, MODELS),
                          trajectories=checks.positive_int, seed=checks.non_negative_int,
                          horizon=checks.positive_int, tol=checks.positive_float,
                          max_iter=checks.positive_int, n_samples=checks.positive_int,
                          estimator=lambda n, v: checks.choice(n, v, ESTIMATORS),
                          actions=lambda n, v: checks.choice(n, v, ACTIONS))


# model-error.json, as ModelErrorTask.run writes it. An error is a number >= 0, or null for an
# infinite one (JSON has no inf; model_test._finite): read it through mse_value.
MSE = schema.optional(schema.SECONDS, "a number >= 0 or null (infinite)")
_ERRORS = ("rollout", "rollout_observed", "one_step", "no_change_rollout")
RESULT = schema.record(
    dict(format=schema.TEXT, version=schema.COUNT, settings=schema.record({}),
         state_names=schema.list_of(schema.TEXT), n_train=schema.COUNT,
         fit_seconds=schema.SECONDS, em_iterations=schema.optional(schema.COUNT),
         em_converged=schema.optional(schema.BOOLEAN), rollout=schema.mapping(MSE),
         rollout_observed=schema.mapping(MSE), one_step=schema.mapping(MSE)),
    dict(em_iterations_per_output=schema.optional(schema.list_of(schema.COUNT)),
         no_change_rollout=schema.mapping(MSE)))


def mse_value(value):
    """A model-error.json error as a float: null is an infinite error (not a missing one)."""
    return math.inf if value is None else float(value)


class ModelErrorTask:
    """One Sec. 3.2 model test (``hetpg.experiments.model_test.model_test(**settings)``), its
    result in model-error.json (no work files: a point is quick and is redone whole when
    interrupted)."""

    FILE = "model-error.json"
    FORMAT = "hetpg.model-error"
    VERSION = 1

    @staticmethod
    def check(settings):
        checks.known_settings(settings, _MODEL_TEST_CHECKS, f"one of {sorted(_MODEL_TEST_CHECKS)}")
        for name, check in _MODEL_TEST_CHECKS.items():
            if name in settings:
                check(name, settings[name])

    @staticmethod
    def cost(settings):
        n = settings["trajectories"] * settings.get("horizon", 20)
        return n**2 * (10.0 if settings["model"] == "het" else 1.0)

    @classmethod
    def run(cls, point, folder, on_update=None):
        result = dict(model_test(**point.settings), format=cls.FORMAT,
                      version=cls.VERSION, settings=point.settings)
        return {cls.FILE: (json.dumps(result, indent=2, sort_keys=True) + "\n").encode()}

    @classmethod
    def read(cls, folder):
        """The result dict of results folder `folder` (SweepError, one line naming the file and
        the field, when it is not a model-test result of this version: ``RESULT``)."""
        path = folder / cls.FILE
        try:
            result = schema.read(path, RESULT)
            if result["format"] != cls.FORMAT or result["version"] != cls.VERSION:
                raise FileFormatError(
                    f"{path}: format {result['format']!r} version {result['version']!r} "
                    f"(this hetpg reads {cls.FORMAT!r} version {cls.VERSION})")
            names = result["state_names"]
            for key in _ERRORS:
                if key in result:
                    schema.check(result[key], schema.mapping(MSE, names), f"{path}: {key}")
            return result
        except FileFormatError as error:
            raise sweeps.SweepError(f"not a model-test result: {error}") from None

    @classmethod
    def finished(cls, point, folder):
        return cls.left_out(point, folder) is None and (folder / cls.FILE).is_file()

    @classmethod
    def left_out(cls, point, folder):
        """Why results folder `folder` does not hold this test finished (None when it does, or
        when there is no folder); SweepError when it holds a test of other settings."""
        if not folder.is_dir():
            return None
        if not os.path.lexists(folder / cls.FILE):
            return f"no {cls.FILE}"
        try:
            result = cls.read(folder)
        except sweeps.SweepError as error:
            return str(error)  # damaged: redone
        if result["settings"] != point.settings:
            raise sweeps.SweepError(
                f"{folder / cls.FILE}: settings {result['settings']} differ from the "
                f"sweep's {point.settings}: remove it or choose another results directory")
        return None

    @classmethod
    def summary(cls, folder):
        result = cls.read(folder)
        names = horizontal(domains.get(result["settings"]["domain"]))
        mse = np.mean([mse_value(result["rollout"][n]) for n in names])
        em = result["em_iterations"]
        return (f"horizontal-position rollout MSE {mse:.3g}"
                + ("" if em is None else f", {em} EM iterations"))
