"""The sweep tasks of the paper's experiments (the interface of ``hetpg.sweeps.Point``): a
training run and a Sec. 3.2 model test, each run, judged finished and summarised."""

import dataclasses
import json

import numpy as np

from hetpg import checks, domains, runs, sweeps
from hetpg.experiments.model_test import horizontal, model_test
from hetpg.gp import ESTIMATORS
from hetpg.pg import MODELS, Config


class TrainTask:
    """A training run (hetpg.runs) of ``Config(**settings)`` to its U updates."""

    FILES = (runs.CONFIG, runs.METRICS, runs.POLICIES, runs.POLICY)

    @staticmethod
    def config(settings):
        unknown = sorted(set(settings) - {f.name for f in dataclasses.fields(Config)})
        if unknown:
            raise checks.SettingError(unknown[0], "a hetpg.pg.Config setting",
                                      settings[unknown[0]])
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
        if not runs.is_run(folder):
            return False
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
        except runs.RunDirectoryError:
            return False  # damaged: the run is redone (resumed) and the folder replaced
        return rows >= config.updates + 1 and all((folder / f).is_file() for f in cls.FILES)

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
                          estimator=lambda n, v: checks.choice(n, v, ESTIMATORS))


class ModelErrorTask:
    """One Sec. 3.2 model test (``hetpg.experiments.model_test.model_test(**settings)``), its
    result in model-error.json (no work files: a point is quick and is redone whole when
    interrupted)."""

    FILE = "model-error.json"
    FORMAT = "hetpg.model-error"
    VERSION = 1

    @staticmethod
    def check(settings):
        unknown = sorted(set(settings) - set(_MODEL_TEST_CHECKS))
        if unknown:
            raise checks.SettingError(unknown[0], f"one of {sorted(_MODEL_TEST_CHECKS)}",
                                      settings[unknown[0]])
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
        """The result dict of results folder `folder` (SweepError when damaged)."""
        path = folder / cls.FILE
        try:
            result = json.loads(path.read_text())
            if result.get("format") != cls.FORMAT or result.get("version") != cls.VERSION:
                raise ValueError(f"format {result.get('format')!r} version "
                                 f"{result.get('version')!r}")
            return result
        except (ValueError, OSError, AttributeError) as error:
            raise sweeps.SweepError(f"{path}: not a model-test result ({error})") from error

    @classmethod
    def finished(cls, point, folder):
        if not (folder / cls.FILE).is_file():
            return False
        try:
            result = cls.read(folder)
        except sweeps.SweepError:
            return False  # damaged: redone
        if result.get("settings") != point.settings:
            raise sweeps.SweepError(
                f"{folder / cls.FILE}: settings {result.get('settings')} differ from the "
                f"sweep's {point.settings}: remove it or choose another results directory")
        return True

    @classmethod
    def summary(cls, folder):
        result = cls.read(folder)
        names = horizontal(domains.get(result["settings"]["domain"]))
        mse = np.mean([result["rollout"][n] or np.inf for n in names])
        em = result["em_iterations"]
        return (f"horizontal-position rollout MSE {mse:.3g}"
                + ("" if em is None else f", {em} EM iterations"))
