"""The paper's experiments (Sec. 3.2-3.6) as sweeps, and their tables and figures.

    fig2   point / usv: het and gp, N = 5, 10, 20, 10 trials, U = 200 (learning curves)
    fig3a  point / usv / auv: Sec. 3.2's model test, N = 1..20 random-policy trajectories of
           T = 20, 10 trials (model error against N)
    fig3b  auv, T = 100, N = 5, het and gp, 10 trials, U = 200 (learning curves, log scale)
    fig4   point / usv: paths of one fig2 run's policies as they improve, over the noise field

``build`` makes an experiment's points (``hetpg.sweeps``); ``summarise`` reads its finished
results (``results/<experiment>/``, never the work directories, so a fresh clone can do it) and
writes ``results/<experiment>.csv`` and ``results/<experiment>.png``; ``markdown`` formats those
CSVs as Markdown tables for docs/results.md. Quick experiments (``quick=True``: a few runs of a
few updates with cheap model settings) are named ``<experiment>-quick`` so that they never mix
with the paper-scale ones.

Goal region (the tables' "reached" and "converged"): the evaluation episode's closest true
approach to the goal is within ``GOAL_RADIUS`` = 10 m (``closest_distance`` in metrics.csv; the
USV cannot stop, so the closest approach, not the final distance, is what all domains share).
A trial *converges* when its policy is in the goal region at every one of the last
max(1, ceil(U / 10)) updates.

Table columns (training experiments, one row per model and N, over the finished trials):
``initial_return`` and ``final_return_mean`` / ``_se`` (true return after update 0 and U; SE is
the standard deviation (ddof 1) over sqrt(trials), blank for one trial), ``final_closest_mean``
[m], ``reached_share`` and ``updates_to_goal_mean`` / ``_se`` (over the trials that reached the
region), ``converged_share``, ``model_mse_mean`` and ``mse_<variable>`` (one-step MSE against
the true next state, mean over updates and trials), ``em_iterations_mean``,
``run_seconds_mean`` (collection, fit and gradient time of a run, from its metrics),
``sweep_wall_seconds`` (the wall time of the driver sessions that ran the experiment's runs:
shared with the experiments run alongside) and ``machine`` (where the runs ran).
Fig. 3a: ``horizontal_mse_mean`` / ``_se`` / ``_median`` (the rollout MSE of x and y
averaged; the median because one trial whose random actions drove the robot far from the
beacon, where the USBL noise explodes, can outweigh all the others),
``rollout_mse_<variable>_mean`` / ``_se`` (against the true test trajectory),
``one_step_mse_<variable>_mean``, ``em_iterations_mean`` / ``_max``, ``em_under_10_share``
(the paper: "most of the time ... less than 10 iterations"), ``em_converged_share`` (the
tolerance met within max_iter), ``fit_seconds_mean``, and ``no_change_horizontal_mse_mean`` /
``_se``: the reference of a model that predicts no change (``NoChange``: the rollout stays at
the true start), on the same trials' test trajectories. ``model_test`` records it
(``no_change_rollout``); for results written before it did, the test trajectory is regenerated
from its seed (``random_policy_data`` is deterministic, so this holds while the domain's
dynamics are unchanged).
"""

import csv
import dataclasses
import json
import math
import pathlib
import time
import warnings

import numpy as np

from hetpg import checks, domains, plot, runs, sweeps
from hetpg.data import collect, next_state_from_target
from hetpg.files import write_csv
from hetpg.gp import ESTIMATORS, GP, ConvergenceWarning, HeteroscedasticGP
from hetpg.pg import LEARNER_ESTIMATOR, MODELS

FIGURES = ("fig2", "fig3a", "fig3b", "fig4")
FIGURE_DOMAINS = {"fig2": ("point", "usv"), "fig3a": ("point", "usv", "auv"),
                  "fig3b": ("auv",), "fig4": ("point", "usv")}
GOAL_RADIUS = 10.0  # [m]
FIG4_TRAJECTORIES = 10  # N of the fig2 run whose policies Fig. 4 shows (the paper does not say)


@dataclasses.dataclass(frozen=True)
class Scale:
    """How big an experiment is: N values, trials, U (training experiments) and fixed
    settings."""

    trajectories: tuple
    trials: int
    updates: int = None
    fixed: dict = dataclasses.field(default_factory=dict)


PAPER = {
    "fig2": Scale((5, 10, 20), 10, 200),
    # Sec. 3.2: HeteroscedasticGP(tol=1e-4) with its default max_iter and M.
    "fig3a": Scale(tuple(range(1, 21)), 10, None,
                   dict(horizon=20, tol=1e-4, max_iter=1000, n_samples=100)),
    # The paper does not state U for the AUV (Fig. 3b): 200 as for Fig. 2, an option.
    "fig3b": Scale((5,), 10, 200, dict(horizon=100)),
}
QUICK = {
    "fig2": Scale((2,), 2, 3, dict(n_samples=10, max_iter=2)),
    "fig3a": Scale((1, 2, 4), 2, None, dict(horizon=20, tol=1e-4, max_iter=3, n_samples=10)),
    "fig3b": Scale((1,), 2, 2, dict(horizon=100, n_samples=10, max_iter=2)),
}


@dataclasses.dataclass
class Experiment:
    """figure, domain; name: results/<name>.csv and .png; points: its sweep (Fig. 4: the one
    fig2 point it shows, which lives in that fig2 experiment); updates: U of its training runs."""

    figure: str
    domain: str
    name: str
    points: list
    updates: int = None


def experiment_name(figure, domain, quick=False):
    return f"{figure}-{domain}" + ("-quick" if quick else "")


def build(figure, domain=None, quick=False, trials=None, updates=None, trajectories=None,
          models=None):
    """The experiments of `figure` (one per domain; `domain` picks one), at the paper's scale or
    `quick`, with trials, U, the N values or the models (of ``hetpg.pg.MODELS``) overridden when
    given."""
    checks.choice("figure", figure, FIGURES)
    names = FIGURE_DOMAINS[figure]
    if domain is not None:
        checks.choice("domain", domain, names)
        names = (domain,)
    if trials is not None:
        checks.positive_int("trials", trials)
    if updates is not None:
        checks.positive_int("updates", updates)
    if trajectories is not None:
        trajectories = tuple(checks.positive_int("trajectories", n) for n in trajectories)
        if not trajectories:
            raise checks.SettingError("trajectories", "at least one N", trajectories)
    if models is not None:
        models = tuple(checks.choice("models", m, MODELS) for m in models)
        if not models:
            raise checks.SettingError("models", "at least one model", models)
        if figure == "fig4" and models != ("het",):
            raise checks.SettingError("models", "het for fig4 (it shows a het run)",
                                      list(models))
    models = [m for m in MODELS if m in models] if models else list(MODELS)
    return [_experiment(figure, d, quick, trials, updates, trajectories, models)
            for d in names]


def _experiment(figure, domain, quick, trials, updates, trajectories, models):
    name = experiment_name(figure, domain, quick)
    if figure == "fig4":
        scale = (QUICK if quick else PAPER)["fig2"]
        if trajectories is not None and len(trajectories) != 1:
            raise checks.SettingError("trajectories", "one N for fig4 (it shows one run)",
                                      list(trajectories))
        n = trajectories[0] if trajectories else (
            FIG4_TRAJECTORIES if FIG4_TRAJECTORIES in scale.trajectories
            else scale.trajectories[-1])
        u = updates or scale.updates
        (point,) = sweeps.grid(experiment_name("fig2", domain, quick), [domain], ["het"], [n],
                               1, updates=u, **scale.fixed)
        return Experiment(figure, domain, name, [point], u)
    scale = (QUICK if quick else PAPER)[figure]
    ns = trajectories or scale.trajectories
    count = trials or scale.trials
    if figure == "fig3a":
        points = sweeps.grid(name, [domain], models, ns, count, task=ModelErrorTask,
                             **scale.fixed)
        return Experiment(figure, domain, name, points)
    u = updates or scale.updates
    points = sweeps.grid(name, [domain], models, ns, count, updates=u, **scale.fixed)
    return Experiment(figure, domain, name, points, u)


def covering(experiment, quick=False):
    """`experiment` with the points of its figure's whole grid (``PAPER``, or ``QUICK`` when
    `quick`, at the experiment's U) added after its own: the tables of a sweep run on part of a
    grid (fewer trials, some N, one model) then cover every finished run of the experiment, not
    that part alone. Fig. 4 shows one chosen run and is returned as it is."""
    if experiment.figure == "fig4":
        return experiment
    (whole,) = build(experiment.figure, experiment.domain, quick=quick,
                     updates=experiment.updates)
    own = {p.key for p in experiment.points}
    return dataclasses.replace(experiment, points=experiment.points + [
        p for p in whole.points if p.key not in own])


def points_of(experiments):
    """The points of `experiments`, each once (fig4 shares its point with fig2)."""
    unique = {}
    for experiment in experiments:
        for point in experiment.points:
            unique.setdefault(point.key, point)
    return list(unique.values())


# -- Fig. 3a: the model test of Sec. 3.2 ----------------------------------------------------------


class UniformActions:
    """The random policy of Sec. 3.2: actions uniform within the bounds (low, high: (m,))."""

    def __init__(self, low, high, rng):
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.rng = rng

    def __call__(self, state):
        return self.rng.uniform(self.low, self.high)


def _seed(seed, stream):
    return int(np.random.SeedSequence([seed, stream]).generate_state(1)[0])


def random_policy_data(domain, trajectories, seed, horizon, stream):
    """`trajectories` episodes of uniform random actions from uniform starts (as Alg. 2
    collects: ``make_env("uniform", ...)``); streams 0 (training) and 1 (test) are independent,
    and the first k training trajectories are the same for every N >= k."""
    env = domain.make_env("uniform", _seed(seed, 2 * stream), horizon)
    spec = env.action_spec()
    actions = UniformActions(spec.minimum, spec.maximum,
                             np.random.default_rng(_seed(seed, 2 * stream + 1)))
    return collect(env, domain, actions, trajectories)


def trajectory_errors(model, log, target="delta"):
    """Errors of `model` on one test trajectory `log` (hetpg.data.Transitions, one episode).

    The model is rolled forward by its predictive mean from the test trajectory's true start,
    with the trajectory's actions. Returns (n,) arrays per state variable:
    rollout: MSE over the T steps against the TRUE states; rollout_observed: against the
    observed (USBL) states; one_step: MSE of the one-step prediction from each observed state
    against the true next state (what metrics.csv records).
    """
    state = log.true_states[0]
    predicted = np.empty_like(log.true_next)
    for t, action in enumerate(log.actions):
        mean, _ = model.predict(np.concatenate([state, action])[None])
        state = next_state_from_target(state, np.asarray(mean).reshape(-1), target)
        predicted[t] = state
    mean, _ = model.predict(log.inputs())
    one_step = next_state_from_target(log.states, np.asarray(mean).reshape(log.states.shape),
                                      target)
    return dict(rollout=np.mean((predicted - log.true_next) ** 2, axis=0),
                rollout_observed=np.mean((predicted - log.next_states) ** 2, axis=0),
                one_step=np.mean((one_step - log.true_next) ** 2, axis=0))


class NoChange:
    """The reference model of the Fig. 3a table: it predicts a zero change of every variable,
    so its rollout stays at the test trajectory's true start (what ``trajectory_errors`` of a
    model that learnt nothing but the mean of zero would score)."""

    def __init__(self, n_outputs):
        self.n_outputs = n_outputs

    def predict(self, X):
        zeros = np.zeros((np.asarray(X).shape[0], self.n_outputs))
        return zeros, zeros


def no_change_errors(domain, seed, horizon=20, test=None):
    """``trajectory_errors`` of ``NoChange`` on trial `seed`'s test trajectory (the one
    ``model_test`` tests every N and model of that trial on; `test`: that trajectory when the
    caller has it): a dict of (n,) arrays."""
    spec = domains.get(domain)
    if test is None:
        test = random_policy_data(spec, 1, seed, horizon, stream=1)
    return trajectory_errors(NoChange(len(spec.state_names)), test)


def model_test(domain, model, trajectories, seed, horizon=20, tol=1e-4, max_iter=1000,
               n_samples=100, estimator=LEARNER_ESTIMATOR):
    """Sec. 3.2 for one (domain, model, N, trial): fit on N random-policy trajectories of
    `horizon` steps, test on a fresh one (``trajectory_errors``). A JSON-ready dict.
    estimator: the HeteroscedasticGP's (default Alg. 1 as the paper writes it)."""
    spec = domains.get(domain)
    train = random_policy_data(spec, trajectories, seed, horizon, stream=0)
    test = random_policy_data(spec, 1, seed, horizon, stream=1)
    fitted = (HeteroscedasticGP(tol=tol, max_iter=max_iter, n_samples=n_samples,
                                seed=_seed(seed, 4), estimator=estimator)
              if model == "het" else GP(seed=_seed(seed, 4)))
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # recorded below
        fitted.fit(train.inputs(), train.targets("delta"))
    fit_seconds = time.perf_counter() - start
    errors = trajectory_errors(fitted, test)
    errors["no_change_rollout"] = no_change_errors(domain, seed, horizon, test)["rollout"]
    names = spec.state_names
    het = model == "het"
    return dict(
        format=ModelErrorTask.FORMAT, version=ModelErrorTask.VERSION,
        state_names=list(names), n_train=len(train), fit_seconds=round(fit_seconds, 4),
        em_iterations=int(fitted.n_iter_) if het else None,
        em_iterations_per_output=fitted.n_iter_per_output_.tolist() if het else None,
        em_converged=bool(fitted.converged_) if het else None,
        **{key: {n: _finite(v) for n, v in zip(names, values)}
           for key, values in errors.items()})


def _finite(value):
    value = float(value)
    return value if math.isfinite(value) else None  # JSON has no inf


_MODEL_TEST_CHECKS = dict(domain=lambda n, v: checks.choice(n, v, domains.NAMES),
                          model=lambda n, v: checks.choice(n, v, MODELS),
                          trajectories=checks.positive_int, seed=checks.non_negative_int,
                          horizon=checks.positive_int, tol=checks.positive_float,
                          max_iter=checks.positive_int, n_samples=checks.positive_int,
                          estimator=lambda n, v: checks.choice(n, v, ESTIMATORS))


class ModelErrorTask:
    """A sweeps task: one Sec. 3.2 model test, its result in model-error.json (no work files:
    a point is quick and is redone whole when interrupted)."""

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
        result = dict(model_test(**point.settings), settings=point.settings)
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
        names = _horizontal(domains.get(result["settings"]["domain"]))
        mse = np.mean([result["rollout"][n] or np.inf for n in names])
        em = result["em_iterations"]
        return (f"horizontal-position rollout MSE {mse:.3g}"
                + ("" if em is None else f", {em} EM iterations"))


def _horizontal(domain):
    """Names of the horizontal position variables (x, y): the USBL-corrupted ones."""
    return [domain.state_names[i] for i in domain.position_index[:2]]


# -- tables --------------------------------------------------------------------------------------


def mean_and_se(values):
    """(mean, standard error of the mean: sd with ddof 1 over sqrt(n)) of the finite values;
    NaN where undefined (no values; one value has no SE)."""
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return math.nan, math.nan
    se = values.std(ddof=1) / math.sqrt(values.size) if values.size > 1 else math.nan
    return float(values.mean()), float(se)


def write_table(path, rows):
    """Writes `rows` (dicts, columns in first-seen order) as CSV atomically; NaN is blank."""
    return write_csv(path, rows, _cell)


def _cell(value):
    if isinstance(value, float):
        return "" if math.isnan(value) else f"{value:.8g}"
    return value


def _provenance(results, points):
    """(wall seconds of the sessions that ran these points' experiment, the machines their runs
    ran on)."""
    experiments = {p.experiment for p in points}
    wall = sum(s.get("wall_seconds", 0.0) for e in sorted(experiments)
               for s in sweeps.read_sessions(results, e) if s.get("finished", 0) > 0)
    machines = sorted({sweeps.read_run_info(sweeps.results_folder(results, p)).get("machine")
                       for p in points} - {None})
    return wall, "; ".join(machines)


def _finished(points, results):
    return [p for p in points if p.task.finished(p, sweeps.results_folder(results, p))]


def first_in_region(closest, radius=GOAL_RADIUS):
    """The first update (0 = the initial policy) whose evaluation came within `radius` of the
    goal, or None."""
    hits = np.flatnonzero(np.asarray(closest) <= radius)
    return int(hits[0]) if hits.size else None


def converged(closest, updates, radius=GOAL_RADIUS):
    """In the goal region at each of the last max(1, ceil(U / 10)) updates."""
    last = max(1, math.ceil(updates / 10))
    return bool(np.all(np.asarray(closest)[-last:] <= radius))


def train_table(experiment, results):
    """Rows per (model, N) of a training experiment's finished runs (at its U updates)."""
    done = _finished(experiment.points, results)
    wall, machine = _provenance(results, experiment.points)
    names = domains.get(experiment.domain).state_names
    groups = {}
    for point in done:
        key = (point.settings["model"], point.settings["trajectories"])
        groups.setdefault(key, []).append(point)
    rows = []
    for (model, n), points in sorted(groups.items(), key=lambda item: (
            MODELS.index(item[0][0]), item[0][1])):
        u = experiment.updates
        metrics = [_metrics_to(results, p, u) for p in points]
        final = [m["true_return"][u] for m in metrics]
        first = [first_in_region(m["closest_distance"]) for m in metrics]
        reached = [f for f in first if f is not None]
        final_mean, final_se = mean_and_se(final)
        to_goal_mean, to_goal_se = mean_and_se(reached)
        final_distance = np.array([m["final_distance"][u] for m in metrics])
        row = dict(domain=experiment.domain, model=model, N=n, trials=len(points), updates=u,
                   initial_return=mean_and_se([m["true_return"][0] for m in metrics])[0],
                   final_return_mean=final_mean, final_return_se=final_se,
                   final_return_median=float(np.median(final)),
                   final_closest_mean=mean_and_se([m["closest_distance"][u]
                                                   for m in metrics])[0],
                   final_distance_median=float(np.median(final_distance)),
                   goal_radius=GOAL_RADIUS,
                   ends_in_region_share=float(np.mean(final_distance <= GOAL_RADIUS)),
                   reached_share=len(reached) / len(points),
                   updates_to_goal_mean=to_goal_mean, updates_to_goal_se=to_goal_se,
                   converged_share=np.mean([converged(m["closest_distance"], u)
                                            for m in metrics]),
                   model_mse_mean=_mean_over_updates(metrics, "model_mse"))
        row.update({f"mse_{v}": _mean_over_updates(metrics, f"mse_{v}") for v in names})
        row.update(em_iterations_mean=_mean_over_updates(metrics, "em_iterations"),
                   run_seconds_mean=mean_and_se([_run_seconds(m) for m in metrics])[0],
                   sweep_wall_seconds=wall, machine=machine)
        rows.append(row)
    return rows


def trial_checkpoints(updates):
    """The updates a per-trial table shows: 0, U/8, U/4, U/2, 3U/4 and U (rounded, each once;
    0, 25, 50, 100, 150, 200 for U = 200)."""
    return sorted({round(updates * f) for f in (0, 0.125, 0.25, 0.5, 0.75, 1)})


def trials_table(experiment, results):
    """One row per finished run of a training experiment: its true return at
    ``trial_checkpoints(U)``, its evaluation's final and closest distance to the goal at U, when
    it first came within GOAL_RADIUS (closest approach), whether it converged, its seconds."""
    u = experiment.updates
    rows = []
    done = sorted(_finished(experiment.points, results), key=lambda p: (
        MODELS.index(p.settings["model"]), p.settings["trajectories"], p.settings["seed"]))
    for point in done:
        m = _metrics_to(results, point, u)
        row = dict(run=point.key, model=point.settings["model"],
                   N=point.settings["trajectories"], trial=point.settings["seed"], updates=u)
        row.update({f"return_at_{c}": float(m["true_return"][c]) for c in trial_checkpoints(u)})
        first = first_in_region(m["closest_distance"])
        row.update(final_distance=float(m["final_distance"][u]),
                   closest_distance=float(m["closest_distance"][u]),
                   first_in_region=math.nan if first is None else first,
                   converged=int(converged(m["closest_distance"], u)),
                   run_seconds=_run_seconds(m))
        rows.append(row)
    return rows


def _metrics_to(results, point, updates):
    """The metrics of finished run `point`, updates 0..`updates` (a run may have gone on)."""
    metrics = runs.read_metrics(sweeps.results_folder(results, point))
    return {k: v[:updates + 1] for k, v in metrics.items()}


def _run_seconds(metrics):
    """A run's collection, fit and gradient seconds, summed over its updates."""
    return float(sum(np.nansum(metrics.get(c, [])) for c in
                     ("collect_time", "fit_time", "gradient_time")))


def _mean_over_updates(metrics, column):
    """Mean over trials of each trial's mean over updates 1..U of `column` (NaN if absent)."""
    per_trial = [np.nanmean(m[column][1:]) if column in m and np.any(np.isfinite(m[column][1:]))
                 else math.nan for m in metrics]
    return mean_and_se(per_trial)[0]


def model_error_table(experiment, results):
    """Rows per (model, N) of a fig3a experiment's finished model tests."""
    done = _finished(experiment.points, results)
    wall, machine = _provenance(results, experiment.points)
    domain = domains.get(experiment.domain)
    horizontal = _horizontal(domain)
    groups = {}
    for point in done:
        key = (point.settings["model"], point.settings["trajectories"])
        groups.setdefault(key, []).append(
            ModelErrorTask.read(sweeps.results_folder(results, point)))
    regenerated = {}  # (seed, horizon) -> NoChange's rollout MSE, for results without it

    def reference(result):
        """The NoChange reference's horizontal rollout MSE on `result`'s test trajectory."""
        errors = result.get("no_change_rollout")
        if errors is None:
            settings = result["settings"]
            key = (settings["seed"], settings.get("horizon", 20))
            if key not in regenerated:
                regenerated[key] = dict(zip(domain.state_names, no_change_errors(
                    experiment.domain, *key)["rollout"]))
            errors = regenerated[key]
        return float(np.mean([_nan(errors[v]) for v in horizontal]))

    rows = []
    for (model, n), results_ in sorted(groups.items(), key=lambda item: (
            MODELS.index(item[0][0]), item[0][1])):
        row = dict(domain=experiment.domain, model=model, N=n, trials=len(results_),
                   horizon=results_[0]["settings"].get("horizon"))
        per_trial = [_nan(np.mean([_nan(r["rollout"][v]) for v in horizontal]))
                     for r in results_]
        mean, se = mean_and_se(per_trial)
        row.update(horizontal_mse_mean=mean, horizontal_mse_se=se,
                   horizontal_mse_median=float(np.median(per_trial)))
        for v in domain.state_names:
            mean, se = mean_and_se([_nan(r["rollout"][v]) for r in results_])
            row.update({f"rollout_mse_{v}_mean": mean, f"rollout_mse_{v}_se": se})
        for v in domain.state_names:
            row[f"one_step_mse_{v}_mean"] = mean_and_se([_nan(r["one_step"][v])
                                                         for r in results_])[0]
        em = np.array([_nan(r["em_iterations"]) for r in results_])
        converged_ = [r["em_converged"] for r in results_ if r["em_converged"] is not None]
        row.update(em_iterations_mean=mean_and_se(em)[0],
                   em_iterations_max=float(np.nanmax(em)) if np.any(np.isfinite(em)) else math.nan,
                   em_under_10_share=(float(np.mean(em[np.isfinite(em)] < 10))
                                      if np.any(np.isfinite(em)) else math.nan),
                   em_converged_share=float(np.mean(converged_)) if converged_ else math.nan,
                   fit_seconds_mean=mean_and_se([r["fit_seconds"] for r in results_])[0])
        mean, se = mean_and_se([reference(r) for r in results_])
        row.update(no_change_horizontal_mse_mean=mean, no_change_horizontal_mse_se=se,
                   sweep_wall_seconds=wall, machine=machine)
        rows.append(row)
    return rows


def _nan(value):
    return math.nan if value is None else float(value)


# -- figures and files ---------------------------------------------------------------------------


def summarise(experiment, results="results"):
    """Writes results/<experiment>.csv (per model and N), for training experiments
    <experiment>-trials.csv (per run), and .png from the finished results; the paths written
    ([] when nothing is finished yet)."""
    results = pathlib.Path(results)
    if experiment.figure == "fig4":
        return _summarise_fig4(experiment, results)
    table = (model_error_table if experiment.figure == "fig3a" else train_table)(
        experiment, results)
    if not table:
        return []
    written = [write_table(results / f"{experiment.name}.csv", table)]
    if experiment.figure != "fig3a":
        written.append(write_table(results / f"{experiment.name}-trials.csv",
                                   trials_table(experiment, results)))
    figure = (_model_error_figure if experiment.figure == "fig3a" else _learning_curves)(
        experiment, results)
    written += plot.save_figure(figure, results / f"{experiment.name}.png")
    return written


def _learning_curves(experiment, results):
    panels = {}
    for point in _finished(experiment.points, results):
        metrics = _metrics_to(results, point, experiment.updates)
        key = (experiment.domain, point.settings["trajectories"])
        panels.setdefault(key, {}).setdefault(point.settings["model"], []).append(
            metrics["true_return"])
    panels = {k: {m: np.stack(c) for m, c in v.items()} for k, v in panels.items()}
    log = experiment.figure == "fig3b"
    title = (f"{experiment.name}: true return, mean ± 1 s.d. over trials"
             + ("\n(log scale of the cost, −return)" if log else ""))
    return plot.learning_curves_from_arrays(panels, band="std", title=title,
                                            yscale="log" if log else "linear")


def _model_error_figure(experiment, results):
    domain = domains.get(experiment.domain)
    horizontal = _horizontal(domain)
    table = model_error_table(experiment, results)
    errors, em = {}, {}
    for model in MODELS:
        rows = [r for r in table if r["model"] == model]
        if not rows:
            continue
        ns = np.array([r["N"] for r in rows], dtype=np.float64)
        lines = {f"horizontal position ({', '.join(horizontal)})": (
            ns, np.array([r["horizontal_mse_mean"] for r in rows]),
            np.array([r["horizontal_mse_se"] for r in rows]))}
        for v in domain.state_names:
            if v not in horizontal:
                lines[v] = (ns, np.array([r[f"rollout_mse_{v}_mean"] for r in rows]),
                            np.array([r[f"rollout_mse_{v}_se"] for r in rows]))
        errors[model] = lines
        if model == "het":
            em[model] = (ns, np.array([r["em_iterations_mean"] for r in rows]))
    trials = max(r["trials"] for r in table)
    widest = _widest_rows(table)  # the reference over the most trials at each N
    references = {"horizontal position, no-change reference": (
        np.array(list(widest), dtype=np.float64),
        np.array([float(r["no_change_horizontal_mse_mean"]) for r in widest.values()]))}
    return plot.model_test_from_arrays(
        errors, em_iterations=em or None, references=references,
        title=f"{experiment.name}: rollout MSE against the true test trajectory "
              f"(T = {table[0]['horizon']}, mean ± s.e. over up to {trials} trials)")


def _summarise_fig4(experiment, results):
    (point,) = experiment.points
    folder = sweeps.results_folder(results, point)
    if not point.task.finished(point, folder):
        return []
    policies = plot.run_policies(folder)
    figure = plot.trajectories_figure(
        experiment.domain, policies,
        title=f"{experiment.name}: {point.key}\ntrue paths as the policy improves")
    written = plot.save_figure(figure, results / f"{experiment.name}.png")
    goal = domains.get(experiment.domain).goal[:2]
    metrics = runs.read_metrics(folder)
    rows = []
    for label, (true, _) in plot.simulate_paths(experiment.domain, policies).items():
        update = 0 if label == "initial" else int(label.split()[1])
        distance = np.linalg.norm(true - goal, axis=1)
        rows.append(dict(run=point.key, policy=label, update=update,
                         true_return=float(metrics["true_return"][update]),
                         path_final_distance=float(distance[-1]),
                         path_closest_distance=float(distance.min())))
    return [write_table(results / f"{experiment.name}.csv", rows)] + written


# -- Markdown (the tables of docs/results.md) ----------------------------------------------------


def markdown(experiment, results="results"):
    """`experiment`'s tables as Markdown (for docs/results.md), read from the CSVs ``summarise``
    wrote: results/<experiment>.csv and, for training experiments, -trials.csv when it is
    there. "" when there is no table yet."""
    results = pathlib.Path(results)
    path = results / f"{experiment.name}.csv"
    if not path.is_file():
        return ""
    rows = _read_table(path)
    if experiment.figure == "fig3a":
        return _model_error_markdown(rows, domains.get(experiment.domain))
    if experiment.figure == "fig4":
        return _markdown_table(
            ["policy", "update", "true return", "final distance [m]", "closest approach [m]"],
            [[r["policy"], r["update"], _number(r["true_return"], "{:.0f}"),
              _number(r["path_final_distance"], "{:.1f}"),
              _number(r["path_closest_distance"], "{:.1f}")] for r in rows])
    trials = results / f"{experiment.name}-trials.csv"
    return _train_markdown(rows) + (
        "\n\n" + _trials_markdown(_read_table(trials)) if trials.is_file() else "")


def _read_table(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _markdown_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(["---"] * len(header)) + " |"]
    return "\n".join(lines + ["| " + " | ".join(map(str, row)) + " |" for row in rows])


def _number(cell, fmt):
    """A CSV cell formatted with `fmt`; "-" when blank (NaN); never "-0"."""
    if cell in ("", None):
        return "-"
    text = fmt.format(float(cell))
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text


def _mean_se(mean, se, fmt):
    return _number(mean, fmt) + ("" if se in ("", None) else " ± " + _number(se, fmt))


def _of(share, n):
    """The count "k / n" of a share of n trials."""
    return "-" if share in ("", None) else f"{round(float(share) * int(n))} / {n}"


def _train_markdown(rows):
    radius = _number(rows[0]["goal_radius"], "{:g}")
    return _markdown_table(
        ["model", "N", "trials", "initial return", "final return, mean ± se", "median",
         "final closest approach [m], mean", f"came within {radius} m",
         "updates until then, mean ± se", "converged", "run s"],
        [[r["model"], r["N"], r["trials"], _number(r["initial_return"], "{:.0f}"),
          _mean_se(r["final_return_mean"], r["final_return_se"], "{:.0f}"),
          _number(r["final_return_median"], "{:.0f}"), _number(r["final_closest_mean"], "{:.1f}"),
          _of(r["reached_share"], r["trials"]),
          _mean_se(r["updates_to_goal_mean"], r["updates_to_goal_se"], "{:.1f}"),
          _of(r["converged_share"], r["trials"]), _number(r["run_seconds_mean"], "{:.0f}")]
         for r in rows])


def _trials_markdown(rows):
    checkpoints = [c[len("return_at_"):] for c in rows[0] if c.startswith("return_at_")]
    return _markdown_table(
        ["model", "N", "trial", "true return after " + " / ".join(checkpoints),
         "closest approach at U [m]", "first in the goal region (update)", "converged",
         "run s"],
        [[r["model"], r["N"], r["trial"],
          " / ".join(_number(r[f"return_at_{c}"], "{:.0f}") for c in checkpoints),
          _number(r["closest_distance"], "{:.1f}"), _number(r["first_in_region"], "{:.0f}"),
          "yes" if r["converged"] == "1" else "no", _number(r["run_seconds"], "{:.0f}")]
         for r in rows])


def _widest_rows(rows):
    """{N: the row with the most trials at that N} of fig3a table rows (dicts or CSV rows), N
    ascending: the no-change reference shown for N is over those trials."""
    widest = {}
    for row in rows:
        n = int(row["N"])
        if n not in widest or int(row["trials"]) > int(widest[n]["trials"]):
            widest[n] = row
    return dict(sorted(widest.items()))


def _model_error_markdown(rows, domain):
    """Per N, the models side by side (horizontal rollout MSE, EM iterations), then the rollout
    MSE of every state variable per model and N."""
    models = [m for m in MODELS if any(r["model"] == m for r in rows)]
    by = {(r["model"], int(r["N"])): r for r in rows}
    with_em = [m for m in models if any(by[k]["em_iterations_mean"] for k in by if k[0] == m)]
    header = ["N", "no-change reference: horizontal MSE, mean ± se"]
    for m in models:
        header += [f"{m}: horizontal MSE, mean ± se", f"{m}: median"]
    for m in with_em:
        header += [f"{m}: EM iterations, mean (max)", f"{m}: fits under 10 iterations"]
    header += [f"{m}: fit s" for m in models]
    table = []
    for n in sorted({n for _, n in by}):
        cells = {m: by.get((m, n)) for m in models}
        widest = _widest_rows(r for r in cells.values() if r is not None)[n]
        row = [n, _mean_se(widest.get("no_change_horizontal_mse_mean", ""),
                           widest.get("no_change_horizontal_mse_se", ""), "{:.3g}")]
        for m in models:
            r = cells[m]
            row += (["-", "-"] if r is None else
                    [_mean_se(r["horizontal_mse_mean"], r["horizontal_mse_se"], "{:.3g}"),
                     _number(r["horizontal_mse_median"], "{:.3g}")])
        for m in with_em:
            r = cells[m]
            row += (["-", "-"] if r is None or not r["em_iterations_mean"] else
                    [f"{_number(r['em_iterations_mean'], '{:.0f}')} "
                     f"({_number(r['em_iterations_max'], '{:.0f}')})",
                     _of(r["em_under_10_share"], r["trials"])])
        row += [_number(cells[m]["fit_seconds_mean"], "{:.1f}") if cells[m] else "-"
                for m in models]
        table.append(row)
    names = domain.state_names
    per_variable = _markdown_table(
        ["model", "N", "trials"] + [f"{v}: rollout MSE" for v in names],
        [[r["model"], r["N"], r["trials"]]
         + [_number(r[f"rollout_mse_{v}_mean"], "{:.2g}") for v in names] for r in rows])
    return _markdown_table(header, table) + "\n\n" + per_variable
