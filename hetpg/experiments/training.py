"""The training experiments (Fig. 2, Fig. 3b): learning curves of het and gp runs, and their
tables.

Goal region (the tables' "reached" and "converged"): the evaluation episode's closest true
approach to the goal is within ``GOAL_RADIUS`` = 10 m (``closest_distance`` in metrics.csv; the
USV cannot stop, so the closest approach, not the final distance, is what all domains share).
A trial *converges* when its policy is in the goal region at every one of the last
max(1, ceil(U / 10)) updates.

Table columns (one row per model and N, over the finished trials): ``initial_return`` and
``final_return_mean`` / ``_se`` (true return after update 0 and U; SE is the standard deviation
(ddof 1) over sqrt(trials), blank for one trial), ``final_closest_mean`` [m], ``reached_share``
and ``updates_to_goal_mean`` / ``_se`` (over the trials that reached the region),
``converged_share``, ``model_mse_mean`` and ``mse_<variable>`` (one-step MSE against the true
next state, mean over updates and trials), ``em_iterations_mean``, ``run_seconds_mean``
(collection, fit and gradient time of a run, from its metrics), ``sweep_wall_seconds`` (the wall
time of the driver sessions that ran the experiment's runs: shared with the experiments run
alongside) and ``machine`` (where the runs ran). The per-run table (<experiment>-trials.csv):
``trials_table``.

Success, three ways (columns ``success_*``; the goal distance is the evaluation's final distance,
or its closest approach on a robot that cannot stop, ``CANNOT_STOP``: ``goal_distance_column``):
(a) ``success_median``: the median goal distance of the last ``SUCCESS_WINDOW`` = 20 evaluations
(updates U - 19..U) is within GOAL_RADIUS; (b) ``success_within``: at least
``WITHIN_THRESHOLD`` = 90 % of those 20 (18) are; (c) ``success_return``: the final true return
is at least the hand-made controller's (``hetpg.experiments.reference``) less
``RETURN_TOLERANCE`` = 5 % of its magnitude (blank where the domain has none). And
``updates_to_median``: the first update u >= ``MEDIAN_WINDOW`` = 10 at which the median goal
distance of the evaluations of updates u - 9..u is within GOAL_RADIUS; ``first_within``: the
first update u >= 1 whose evaluation's goal distance is within GOAL_RADIUS (per cell
``first_within_share`` of the trials, and the ``_mean`` / ``_se`` / ``_median`` over them).

How a run moved (per-trial columns): ``best_return``, the best true return of updates 1..U;
``last_change``, the last update whose true return differs from the one before by more than
``RETURN_CHANGE`` = 1 (0: it never did); ``steps_accepted``, ``steps_verified`` and
``steps_garbage``, the updates 1..U whose step the model accepted, whose step the true
verification episode confirmed (``--verify``) and whose model was garbage (metrics.csv's
``step_accepted``, ``step_verified`` == 1 and ``step_garbage``; blank for a run without the
column).
"""

import math

import numpy as np

from hetpg import checks, domains, plot, runs, sweeps
from hetpg.experiments.base import GridKind
from hetpg.experiments.reference import reference_return
from hetpg.experiments.tables import (count_of, finished, markdown_table, mean_and_se,
                                      mean_se, number, provenance, read_table)
from hetpg.experiments.tasks import TrainTask
from hetpg.pg import MODELS

GOAL_RADIUS = 10.0  # [m]
CANNOT_STOP = ("usv",)  # robots that pass the goal: judged by the closest approach
SUCCESS_WINDOW = 20  # the last evaluations rules (a) and (b) read
WITHIN_THRESHOLD = 0.9  # rule (b): the share of them within GOAL_RADIUS; half would be rule (a)
RETURN_TOLERANCE = 0.05  # rule (c): of the hand-made controller's |return|
MEDIAN_WINDOW = 10  # the updates-until rule's running median
RETURN_CHANGE = 1.0  # last_change: a true return that moves by more than this has changed


class TrainingFigure(GridKind):
    """A figure of learning curves: het and gp training runs over N x trial, to U updates.

    log_scale: the curves' cost (-return) on a log scale (Fig. 3b's AUV). overlay: "N" (Fig. 2:
    a panel per model, a line per N) or "model" (Fig. 3b: a panel per N, a line per model).
    models: the models it runs (default both). paper_experiment: False for a check beyond the
    paper's figures, which ``hetpg-reproduce all`` leaves out.
    """

    task = TrainTask

    def __init__(self, name, domains, help, paper, quick, log_scale=False, overlay="N",
                 models=MODELS, paper_experiment=True):
        super().__init__(name, domains, help, paper, quick, paper_experiment)
        self.log_scale = log_scale
        self.overlay = overlay
        self.models = tuple(checks.choice("models", m, MODELS) for m in models)

    def tables(self, experiment, results):
        """{"": train_table, "-trials": trials_table} ({} when no run has finished)."""
        table = train_table(experiment, results)
        return {"": table, "-trials": trials_table(experiment, results)} if table else {}

    def figure(self, experiment, results, tables):
        """One panel per model, N = 5/10/20 overlaid (or per N, the models overlaid): the mean
        and one standard error over trials, the hand-made controller's return dashed."""
        panels = {}
        for point in finished(experiment.points, results):
            metrics = _metrics_to(results, point, experiment.updates)
            model, n = point.settings["model"], point.settings["trajectories"]
            panel, line = (model, n) if self.overlay == "N" else (n, model)
            panels.setdefault((experiment.domain, panel), {}).setdefault(line, []).append(
                metrics["true_return"])
        panels = {k: {n: np.stack(c) for n, c in v.items()} for k, v in panels.items()}
        title = (f"{experiment.name}: true return, mean ± 1 s.e. over trials"
                 + ("\n(log scale of the cost, −return)" if self.log_scale else ""))
        return plot.learning_curves_from_arrays(
            panels, band="se", title=title, yscale="log" if self.log_scale else "linear",
            references={experiment.domain: reference_return(experiment.domain)},
            overlay=self.overlay)

    def markdown_rows(self, experiment, rows, results):
        """The per-(model, N) table, then the per-run one when its CSV is there."""
        trials = results / f"{experiment.name}-trials.csv"
        return _train_markdown(rows) + "\n\n" + _success_markdown(rows) + (
            "\n\n" + _trials_markdown(read_table(trials)) if trials.is_file() else "")


def first_in_region(closest, radius=GOAL_RADIUS):
    """The first update (0 = the initial policy) whose evaluation came within `radius` of the
    goal, or None."""
    hits = np.flatnonzero(np.asarray(closest) <= radius)
    return int(hits[0]) if hits.size else None


def converged(closest, updates, radius=GOAL_RADIUS):
    """In the goal region at each of the last max(1, ceil(U / 10)) updates."""
    last = max(1, math.ceil(updates / 10))
    return bool(np.all(np.asarray(closest)[-last:] <= radius))


def goal_distance_column(domain_name):
    """The metrics.csv column the success rules read: the closest approach for a robot that
    cannot stop, else the final distance of the evaluation episode."""
    return "closest_distance" if domain_name in CANNOT_STOP else "final_distance"


def last_evaluations(values, updates, window=SUCCESS_WINDOW):
    """The values of the last `window` evaluations after updates (updates U - window + 1..U;
    1..U when U < window): the initial policy's is never one."""
    values = np.asarray(values, dtype=np.float64)[:updates + 1]
    return values[max(1, updates - window + 1):]


def success_median(distances, updates, radius=GOAL_RADIUS, window=SUCCESS_WINDOW):
    """Rule (a): the median of the last `window` goal distances is within `radius`."""
    return bool(np.median(last_evaluations(distances, updates, window)) <= radius)


def within_share(distances, updates, radius=GOAL_RADIUS, window=SUCCESS_WINDOW):
    """The share of the last `window` goal distances within `radius` (rule (b) reads it)."""
    return float(np.mean(last_evaluations(distances, updates, window) <= radius))


def success_return(final_return, reference, tolerance=RETURN_TOLERANCE):
    """Rule (c): `final_return` is at least `reference` less `tolerance` of its magnitude (a
    trial that beats the controller succeeds); None without a reference."""
    if reference is None:
        return None
    return bool(final_return >= reference - tolerance * abs(reference))


def updates_to_median(distances, updates, radius=GOAL_RADIUS, window=MEDIAN_WINDOW):
    """The first update u >= `window` whose evaluations of updates u - window + 1..u have a
    median goal distance within `radius`, or None."""
    distances = np.asarray(distances, dtype=np.float64)[:updates + 1]
    for u in range(window, len(distances)):
        if np.median(distances[u - window + 1:u + 1]) <= radius:
            return u
    return None


def first_within(distances, updates, radius=GOAL_RADIUS):
    """The first update u in 1..`updates` whose goal distance is within `radius` (the initial
    policy's, update 0, never counts), or None."""
    first = first_in_region(np.asarray(distances, dtype=np.float64)[1:updates + 1], radius)
    return None if first is None else first + 1


def last_change(returns, updates, change=RETURN_CHANGE):
    """The last update u in 1..`updates` whose return differs from update u - 1's by more
    than `change`, or 0 when none does."""
    moved = np.flatnonzero(np.abs(np.diff(np.asarray(returns, dtype=np.float64)[:updates + 1]))
                           > change)
    return int(moved[-1]) + 1 if moved.size else 0


def count_updates(metrics, column, updates, value=1):
    """How many of updates 1..`updates` have `column` == `value` in a run's metrics (NaN
    when the run's metrics.csv has no such column)."""
    if column not in metrics:
        return math.nan
    return int(np.sum(np.asarray(metrics[column], dtype=np.float64)[1:updates + 1] == value))


def _movement(metrics, updates):
    """The how-a-run-moved columns of one trial (``trials_table``)."""
    returns = np.asarray(metrics["true_return"], dtype=np.float64)
    return dict(best_return=float(np.max(returns[1:updates + 1])),
                last_change=last_change(returns, updates),
                steps_accepted=count_updates(metrics, "step_accepted", updates),
                steps_verified=count_updates(metrics, "step_verified", updates),
                steps_garbage=count_updates(metrics, "step_garbage", updates))


def _success(metrics, domain_name, updates):
    """The success columns of one trial (``trials_table``)."""
    distances = metrics[goal_distance_column(domain_name)]
    by_return = success_return(float(metrics["true_return"][updates]),
                               reference_return(domain_name))
    to_median = updates_to_median(distances, updates)
    first = first_within(distances, updates)
    return dict(last_median_distance=float(np.median(last_evaluations(distances, updates))),
                last_within_share=within_share(distances, updates),
                success_median=int(success_median(distances, updates)),
                success_within=int(within_share(distances, updates) >= WITHIN_THRESHOLD),
                success_return=math.nan if by_return is None else int(by_return),
                updates_to_median=math.nan if to_median is None else to_median,
                first_within=math.nan if first is None else first)


def train_table(experiment, results):
    """Rows per (model, N) of a training experiment's finished runs (at its U updates)."""
    done = finished(experiment.points, results)
    wall, machine = provenance(results, experiment.points)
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
        success = [_success(m, experiment.domain, u) for m in metrics]
        reference = reference_return(experiment.domain)
        to_median = [s["updates_to_median"] for s in success
                     if not math.isnan(s["updates_to_median"])]
        to_median_mean, to_median_se = mean_and_se(to_median)
        within = [s["first_within"] for s in success if not math.isnan(s["first_within"])]
        within_mean, within_se = mean_and_se(within)
        row.update(success_distance=goal_distance_column(experiment.domain),
                   success_window=SUCCESS_WINDOW,
                   success_median_share=np.mean([s["success_median"] for s in success]),
                   within_threshold=WITHIN_THRESHOLD,
                   last_within_share_mean=np.mean([s["last_within_share"] for s in success]),
                   success_within_share=np.mean([s["success_within"] for s in success]),
                   reference_return=math.nan if reference is None else reference,
                   return_tolerance=RETURN_TOLERANCE,
                   success_return_share=(math.nan if reference is None else
                                         np.mean([s["success_return"] for s in success])),
                   median_window=MEDIAN_WINDOW,
                   median_reached_share=len(to_median) / len(points),
                   updates_to_median_mean=to_median_mean, updates_to_median_se=to_median_se,
                   updates_to_median_median=(float(np.median(to_median)) if to_median
                                             else math.nan),
                   first_within_share=len(within) / len(points),
                   first_within_mean=within_mean, first_within_se=within_se,
                   first_within_median=float(np.median(within)) if within else math.nan)
        rows.append(row)
    return rows


def trial_checkpoints(updates):
    """The updates a per-trial table shows: 0, U/8, U/4, U/2, 3U/4 and U (rounded, each once;
    0, 25, 50, 100, 150, 200 for U = 200)."""
    return sorted({round(updates * f) for f in (0, 0.125, 0.25, 0.5, 0.75, 1)})


def trials_table(experiment, results):
    """One row per finished run of a training experiment: its true return at
    ``trial_checkpoints(U)``, its evaluation's final and closest distance to the goal at U, when
    it first came within GOAL_RADIUS (closest approach), whether it converged, its seconds, and
    the success columns (the module's docstring): ``last_median_distance`` and
    ``last_within_share`` of the last SUCCESS_WINDOW evaluations, ``success_median``,
    ``success_within``, ``success_return`` (1 or 0), ``updates_to_median`` and
    ``first_within``; then how it moved: ``best_return``, ``last_change``, ``steps_accepted``,
    ``steps_verified`` and ``steps_garbage``."""
    u = experiment.updates
    rows = []
    done = sorted(finished(experiment.points, results), key=lambda p: (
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
        row.update(_success(m, experiment.domain, u))
        row.update(_movement(m, u))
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


def _train_markdown(rows):
    radius = number(rows[0]["goal_radius"], "{:g}")
    return markdown_table(
        ["model", "N", "trials", "initial return", "final return, mean ± se", "median",
         "final closest approach [m], mean", f"came within {radius} m",
         "updates until then, mean ± se", "converged", "run s"],
        [[r["model"], r["N"], r["trials"], number(r["initial_return"], "{:.0f}"),
          mean_se(r["final_return_mean"], r["final_return_se"], "{:.0f}"),
          number(r["final_return_median"], "{:.0f}"), number(r["final_closest_mean"], "{:.1f}"),
          count_of(r["reached_share"], r["trials"]),
          mean_se(r["updates_to_goal_mean"], r["updates_to_goal_se"], "{:.1f}"),
          count_of(r["converged_share"], r["trials"]), number(r["run_seconds_mean"], "{:.0f}")]
         for r in rows])


def _success_markdown(rows):
    """Rules (a)-(c) and the updates until the running median is in the region, per model
    and N, headed by their definitions."""
    first = rows[0]
    radius = number(first["goal_radius"], "{:g}")
    window = first["success_window"]
    distance = ("closest approach" if first["success_distance"] == "closest_distance"
                else "final distance")
    reference = number(first["reference_return"], "{:.0f}")
    tolerance = number(float(first["return_tolerance"]) * 100, "{:g}")
    share = round(float(first["within_threshold"]) * int(window))
    return markdown_table(
        ["model", "N", "trials",
         f"(a) median {distance} of the last {window} evaluations within {radius} m",
         f"(b) at least {share} of the last {window} within {radius} m",
         f"(c) final return within {tolerance} % of the hand-made controller's ({reference})",
         f"updates until the {first['median_window']}-update median is within {radius} m: "
         "mean ± se (median; trials)"],
        [[r["model"], r["N"], r["trials"], count_of(r["success_median_share"], r["trials"]),
          count_of(r["success_within_share"], r["trials"]),
          count_of(r["success_return_share"], r["trials"]),
          mean_se(r["updates_to_median_mean"], r["updates_to_median_se"], "{:.1f}")
          + f" ({number(r['updates_to_median_median'], '{:.0f}')}; "
          + f"{count_of(r['median_reached_share'], r['trials'])})"]
         for r in rows])


def _trials_markdown(rows):
    checkpoints = [c[len("return_at_"):] for c in rows[0] if c.startswith("return_at_")]

    def yes(cell):
        return "-" if cell in ("", None) else ("yes" if cell == "1" else "no")

    return markdown_table(
        ["model", "N", "trial", "true return after " + " / ".join(checkpoints),
         "closest approach at U [m]", "first in the goal region (update)", "converged",
         f"median of the last {SUCCESS_WINDOW} [m]",
         f"last {SUCCESS_WINDOW} within {GOAL_RADIUS:g} m", "(a) / (b) / (c)",
         f"{MEDIAN_WINDOW}-update median within {GOAL_RADIUS:g} m (update)", "run s"],
        [[r["model"], r["N"], r["trial"],
          " / ".join(number(r[f"return_at_{c}"], "{:.0f}") for c in checkpoints),
          number(r["closest_distance"], "{:.1f}"), number(r["first_in_region"], "{:.0f}"),
          yes(r["converged"]), number(r["last_median_distance"], "{:.1f}"),
          number(float(r["last_within_share"]) * 100, "{:.0f}") + " %",
          " / ".join(yes(r[c]) for c in ("success_median", "success_within", "success_return")),
          number(r["updates_to_median"], "{:.0f}"), number(r["run_seconds"], "{:.0f}")]
         for r in rows])
