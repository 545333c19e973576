"""The model-error experiment (Fig. 3a): Sec. 3.2's model test over N = 1..20 random-policy
trajectories, its table, figure and Markdown.

Table columns (one row per model and N): ``horizontal_mse_mean`` / ``_se`` / ``_median`` (the
rollout MSE of x and y averaged; the median because one trial whose random actions drove the
robot far from the beacon, where the USBL noise explodes, can outweigh all the others),
``rollout_mse_<variable>_mean`` / ``_se`` (against the true test trajectory),
``one_step_mse_<variable>_mean``, ``em_iterations_mean`` / ``_max``, ``em_under_10_share``
(the paper: "most of the time ... less than 10 iterations"), ``em_converged_share`` (the
tolerance met within max_iter), ``fit_seconds_mean``, ``no_change_horizontal_mse_mean`` /
``_se``: the reference of a model that predicts no change (``model_test.NoChange``: the rollout
stays at the true start), on the same trials' test trajectories, and ``sweep_wall_seconds``,
``machine`` as the training tables. ``model_test`` records the reference
(``no_change_rollout``); for results written before it did, the test trajectory is regenerated
from its seed (``random_policy_data`` is deterministic, so this holds while the domain's
dynamics are unchanged).

An error model-error.json stores as null is infinite (JSON has no inf; a rollout that diverged):
a mean over trials with one is infinite ("inf" in the CSV, its SE blank), not a mean over the
others.
"""

import math

import numpy as np

from hetpg import domains, plot, sweeps
from hetpg.experiments.base import GridKind
from hetpg.experiments.model_test import horizontal, no_change_errors
from hetpg.experiments.tables import (count_of, finished, markdown_table, mean_and_se,
                                      mean_se, number, provenance)
from hetpg.experiments.tasks import ModelErrorTask, mse_value
from hetpg.pg import MODELS


class ModelErrorFigure(GridKind):
    """Model error against N: one model test per model x N x trial (no training runs)."""

    task = ModelErrorTask
    trains = False

    def tables(self, experiment, results):
        table = model_error_table(experiment, results)
        return {"": table} if table else {}

    def figure(self, experiment, results, tables):
        domain = domains.get(experiment.domain)
        planar = horizontal(domain)
        table = tables[""]
        errors, em = {}, {}
        for model in MODELS:
            rows = [r for r in table if r["model"] == model]
            if not rows:
                continue
            ns = np.array([r["N"] for r in rows], dtype=np.float64)
            lines = {f"horizontal position ({', '.join(planar)})": (
                ns, np.array([r["horizontal_mse_mean"] for r in rows]),
                np.array([r["horizontal_mse_se"] for r in rows]))}
            for v in domain.state_names:
                if v not in planar:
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

    def markdown_rows(self, experiment, rows, results):
        return _model_error_markdown(rows, domains.get(experiment.domain))


def model_error_table(experiment, results):
    """Rows per (model, N) of a fig3a experiment's finished model tests."""
    done = finished(experiment.points, results)
    wall, machine = provenance(results, experiment.points)
    domain = domains.get(experiment.domain)
    planar = horizontal(domain)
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
        return float(np.mean([mse_value(errors[v]) for v in planar]))

    rows = []
    for (model, n), results_ in sorted(groups.items(), key=lambda item: (
            MODELS.index(item[0][0]), item[0][1])):
        row = dict(domain=experiment.domain, model=model, N=n, trials=len(results_),
                   horizon=results_[0]["settings"].get("horizon"))
        per_trial = [float(np.mean([mse_value(r["rollout"][v]) for v in planar]))
                     for r in results_]
        mean, se = error_mean_and_se(per_trial)
        row.update(horizontal_mse_mean=mean, horizontal_mse_se=se,
                   horizontal_mse_median=float(np.median(per_trial)))
        for v in domain.state_names:
            mean, se = error_mean_and_se([mse_value(r["rollout"][v]) for r in results_])
            row.update({f"rollout_mse_{v}_mean": mean, f"rollout_mse_{v}_se": se})
        for v in domain.state_names:
            row[f"one_step_mse_{v}_mean"] = error_mean_and_se([mse_value(r["one_step"][v])
                                                               for r in results_])[0]
        em = np.array([_nan(r["em_iterations"]) for r in results_])
        converged_ = [r["em_converged"] for r in results_ if r["em_converged"] is not None]
        row.update(em_iterations_mean=mean_and_se(em)[0],
                   em_iterations_max=float(np.nanmax(em)) if np.any(np.isfinite(em)) else math.nan,
                   em_under_10_share=(float(np.mean(em[np.isfinite(em)] < 10))
                                      if np.any(np.isfinite(em)) else math.nan),
                   em_converged_share=float(np.mean(converged_)) if converged_ else math.nan,
                   fit_seconds_mean=mean_and_se([r["fit_seconds"] for r in results_])[0])
        mean, se = error_mean_and_se([reference(r) for r in results_])
        row.update(no_change_horizontal_mse_mean=mean, no_change_horizontal_mse_se=se,
                   sweep_wall_seconds=wall, machine=machine)
        rows.append(row)
    return rows


def _nan(value):
    return math.nan if value is None else float(value)


def error_mean_and_se(errors):
    """``mean_and_se`` of errors, where an infinite error (a rollout that diverged) makes the
    mean infinite and the SE undefined instead of leaving the mean."""
    if np.any(np.isinf(errors)):
        return math.inf, math.nan
    return mean_and_se(errors)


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
        row = [n, mean_se(widest.get("no_change_horizontal_mse_mean", ""),
                          widest.get("no_change_horizontal_mse_se", ""), "{:.3g}")]
        for m in models:
            r = cells[m]
            row += (["-", "-"] if r is None else
                    [mean_se(r["horizontal_mse_mean"], r["horizontal_mse_se"], "{:.3g}"),
                     number(r["horizontal_mse_median"], "{:.3g}")])
        for m in with_em:
            r = cells[m]
            row += (["-", "-"] if r is None or not r["em_iterations_mean"] else
                    [f"{number(r['em_iterations_mean'], '{:.0f}')} "
                     f"({number(r['em_iterations_max'], '{:.0f}')})",
                     count_of(r["em_under_10_share"], r["trials"])])
        row += [number(cells[m]["fit_seconds_mean"], "{:.1f}") if cells[m] else "-"
                for m in models]
        table.append(row)
    names = domain.state_names
    per_variable = markdown_table(
        ["model", "N", "trials"] + [f"{v}: rollout MSE" for v in names],
        [[r["model"], r["N"], r["trials"]]
         + [number(r[f"rollout_mse_{v}_mean"], "{:.2g}") for v in names] for r in rows])
    return markdown_table(header, table) + "\n\n" + per_variable
