"""Figures of the paper from run directories: learning curves (Fig. 2), trajectories over the noise
field (Fig. 4), one-step model error against training data (Fig. 3a from training runs) and the
model test of Sec. 3.2 (Fig. 3a from ``hetpg.experiments``).

    from hetpg import plot
    fig = plot.learning_curves_figure(plot.load_runs(["runs/usv-het-n10-s0", ...]))
    plot.save_figure(fig, "fig2.png", pdf=True)

Every ``*_figure`` function returns a matplotlib Figure (nothing is shown; the entry points
choose the Agg backend, ``hetpg.runtime.configure``); the
array-level functions (``learning_curves_from_arrays``, ``model_error_from_arrays``,
``model_test_from_arrays``, ``trajectories_figure``) take plain arrays or policies so that
sweeps can call them directly.
Run-directory problems raise ``hetpg.runs.RunDirectoryError`` naming the path.
"""

import dataclasses
import io
import pathlib

import matplotlib
import matplotlib.colors
import matplotlib.lines
import matplotlib.pyplot as plt
import matplotlib.ticker
import numpy as np

from envs import common
from hetpg import domains
from hetpg.data import episode
from hetpg.files import write_atomic
from hetpg.runs import (METRICS, POLICIES, RunDirectoryError, read_config, read_metrics,
                        read_policy, read_policy_history)

MODEL_LABELS = {"het": "heteroscedastic GP", "gp": "standard GP"}
MODEL_COLOURS = {"het": "tab:red", "gp": "tab:blue"}
VIEW_LIMITS = (-100.0, 250.0)  # [m] the widest trajectory view: the arena and some


@dataclasses.dataclass
class RunData:
    path: pathlib.Path
    config: object  # hetpg.pg.Config as written (config.json)
    metrics: dict  # column -> (rows,) float array


def load_run(path):
    """The config and metrics of run `path` (RunDirectoryError if it is not a run)."""
    path = pathlib.Path(path)
    if not path.is_dir():
        raise RunDirectoryError(f"{path}: no such run directory")
    return RunData(path, read_config(path), read_metrics(path))


def load_runs(paths):
    """``load_run`` of each path; at least one path."""
    paths = list(paths)
    if not paths:
        raise ValueError("paths: expected at least one run directory")
    return [load_run(p) for p in paths]


def save_figure(fig, out, pdf=False):
    """Writes `fig` to `out` (PNG, 150 dpi) and, with `pdf`, to `out` with a .pdf suffix.

    Atomic (hetpg.files.write_atomic); returns the paths written. The figure is closed.
    """
    out = pathlib.Path(out)
    if out.suffix.lower() != ".png":
        raise ValueError(f"out: expected a .png path, got {str(out)!r}")
    written = []
    for path, fmt in [(out, "png")] + ([(out.with_suffix(".pdf"), "pdf")] if pdf else []):
        buffer = io.BytesIO()
        fig.savefig(buffer, format=fmt, dpi=150, bbox_inches="tight")
        write_atomic(path, lambda f: f.write(buffer.getvalue()))
        written.append(path)
    plt.close(fig)
    return written


# -- Fig. 2: learning curves ---------------------------------------------------------------------


BANDS = {"se": "mean ± 1 s.e. over trials", "std": "mean ± 1 s.d. over trials",
         "ci": "mean ± 95 % CI over trials"}


def band_half_width(returns, band="se"):
    """Half-width (U + 1,) of the band around the mean of `returns` (S, U + 1) at each update,
    over the finite values: "se" the standard error sd / sqrt(S) (sd with ddof 1, as the tables'
    ``mean_and_se``; 0 for one trial), "std" sd, "ci" 1.96 sd / sqrt(S)."""
    if band not in BANDS:
        raise ValueError(f"band: expected one of {sorted(BANDS)}, got {band!r}")
    returns = np.atleast_2d(np.asarray(returns, dtype=np.float64))
    finite = np.isfinite(returns)
    count = finite.sum(axis=0)
    values = np.where(finite, returns, 0.0)
    mean = values.sum(axis=0) / np.maximum(count, 1)
    squares = np.where(finite, (values - mean) ** 2, 0.0).sum(axis=0)
    sd = np.sqrt(squares / np.maximum(count - 1, 1))
    if band == "std":
        return sd
    se = sd / np.sqrt(np.maximum(count, 1))
    return 1.96 * se if band == "ci" else se


def learning_curves_from_arrays(panels, band="se", title=None, yscale="linear",
                                references=None, overlay="N"):
    """Fig. 2 as the paper draws it: one panel per (domain, model), one line per N, the mean
    and a band over trials; the heteroscedastic GP's row above the standard GP's (the paper's
    "bottom row"), one column per domain. overlay="model" (Fig. 3b, which compares the models
    on one plot): one panel per (domain, N), one line per model instead; panels are then
    {(domain, N): {model: returns}}.

    Each panel has its own y scale, fitted to its mean curves (and its reference line), not
    to its bands: a trial far off widens its N's band, which may leave the panel, but flattens
    neither the other model's panel nor the other N's curves beyond what it does to its mean.

    panels: {(domain, model): {N: returns (S, U + 1)}} — true return of S trials after each of
    U updates (column 0: the initial policy). band: "se" (default: mean +- one standard error,
    sd / sqrt(S)), "std" (one standard deviation) or "ci" (the 95 % normal interval of the
    mean): ``band_half_width``. yscale: "linear", or "log" (Fig. 3b): the cost -return on a
    log axis, mean and band negated, the band cut where it would cross zero. references:
    {domain: return}, a dashed line in that domain's panels (a hand-made controller's return).
    """
    if band not in BANDS:
        raise ValueError(f"band: expected one of {sorted(BANDS)}, got {band!r}")
    if yscale not in ("linear", "log"):
        raise ValueError(f"yscale: expected 'linear' or 'log', got {yscale!r}")
    if overlay not in ("N", "model"):
        raise ValueError(f"overlay: expected 'N' or 'model', got {overlay!r}")
    if not panels:
        raise ValueError("panels: expected at least one (domain, model) panel")
    sign = -1.0 if yscale == "log" else 1.0
    references = references or {}
    columns = sorted({domain for domain, _ in panels})
    lines = {line for curves in panels.values() for line in curves}
    if overlay == "N":
        rows = sorted({model for _, model in panels}, key=_model_order)
        every_n = sorted(lines)
        colours = dict(zip(every_n, plt.get_cmap("viridis")(np.linspace(0, 0.8, len(every_n)))))
    else:
        rows = sorted({n for _, n in panels})
        colours = {m: MODEL_COLOURS.get(m) for m in lines}
    fig, axes = plt.subplots(len(rows), len(columns), squeeze=False,
                             figsize=(max(5.2 * len(columns), 6.0), 3.3 * len(rows)))
    for row, key in enumerate(rows):
        for column, domain in enumerate(columns):
            ax = axes[row][column]
            curves = panels.get((domain, key))
            if not curves:
                ax.set_visible(False)
                continue
            shown = []  # what the y range covers: the means and the reference
            for line in sorted(curves, key=_model_order if overlay == "model" else None):
                returns = np.atleast_2d(np.asarray(curves[line], dtype=np.float64))
                mean = np.nanmean(returns, axis=0)
                half = band_half_width(returns, band)
                updates = np.arange(returns.shape[1])
                low, high = np.sort([sign * (mean - half), sign * (mean + half)], axis=0)
                if yscale == "log":
                    low = np.where(low > 0, low, np.nan)
                trials = returns.shape[0]
                ax.plot(updates, sign * mean, color=colours[line], linewidth=1.2,
                        label=(f"N = {line}" if overlay == "N" else MODEL_LABELS.get(line, line))
                        + f" ({trials} trial{'s' * (trials > 1)})")
                ax.fill_between(updates, low, high, color=colours[line], alpha=0.2,
                                linewidth=0)
                shown.append(sign * mean)
            if references.get(domain) is not None:
                ax.axhline(sign * references[domain], color="0.3", linestyle="--",
                           linewidth=1.0, label="hand-made controller")
                shown.append([sign * references[domain]])
            ax.set_yscale(yscale)
            _fit_y(ax, np.concatenate([np.ravel(v) for v in shown]), yscale)
            ax.set_title(f"{domain}, {MODEL_LABELS.get(key, key)}" if overlay == "N"
                         else f"{domain}, N = {key} trajectories")
            ax.set_xlabel("policy update")
            ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
            ax.grid(alpha=0.3)
            ax.set_ylabel("true return" if yscale == "linear" else "cost, −true return (log)")
            ax.legend(loc="best", fontsize="small")
    fig.suptitle(title or f"Learning curves ({BANDS[band]})")
    fig.tight_layout()
    return fig


def _model_order(model):
    """Sort key: the heteroscedastic GP first, then the standard GP, then any other."""
    return (list(MODEL_LABELS).index(model) if model in MODEL_LABELS else len(MODEL_LABELS),
            model)


def _fit_y(ax, values, yscale):
    """The y range of `ax`: `values` (its mean curves and reference) with a 5 % margin."""
    values = values[np.isfinite(values) & ((values > 0) if yscale == "log" else True)]
    if values.size == 0:
        return
    low, high = float(values.min()), float(values.max())
    if yscale == "log":
        ratio = (high / low) ** 0.05 if high > low else 1.1
        ax.set_ylim(low / ratio, high * ratio)
    else:
        margin = 0.05 * (high - low) if high > low else max(abs(high), 1.0) * 0.05
        ax.set_ylim(low - margin, high + margin)


def learning_curve_panels(runs):
    """{(domain, model): {N: returns (S, U + 1)}} of loaded runs; trials cut to the shortest
    run of their (domain, model, N)."""
    grouped = {}
    for run in runs:
        key = (run.config.domain, run.config.model)
        grouped.setdefault(key, {}).setdefault(run.config.trajectories, []).append(
            run.metrics["true_return"])
    return {key: {n: stack_curves(c) for n, c in curves.items()}
            for key, curves in grouped.items()}


def stack_curves(curves):
    """(S, U + 1) of S learning curves, each cut to the shortest."""
    length = min(len(c) for c in curves)
    return np.stack([np.asarray(c[:length], dtype=np.float64) for c in curves])


def learning_curves_figure(runs, band="se"):
    """Fig. 2 from loaded runs (``load_runs``)."""
    return learning_curves_from_arrays(learning_curve_panels(runs), band=band)


# -- Fig. 3a: one-step model error ---------------------------------------------------------------


def model_error_from_arrays(n_trajectories, errors, state_names, title=None):
    """Fig. 3a: one-step mean squared error against the number of training trajectories.

    n_trajectories: (K,) training-set sizes N; errors: {model: (K, n) MSE per state variable},
    averaged over whatever the caller averaged (runs, updates). One colour per state variable,
    one line style per model (solid het, dashed gp).
    """
    n_trajectories = np.asarray(n_trajectories, dtype=np.float64).reshape(-1)
    order = np.argsort(n_trajectories)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    styles = {"het": "-", "gp": "--"}
    colours = plt.get_cmap("tab10")
    for model in sorted(errors):
        mse = np.asarray(errors[model], dtype=np.float64)
        if mse.shape != (n_trajectories.size, len(state_names)):
            raise ValueError(f"errors[{model!r}]: expected shape "
                             f"({n_trajectories.size}, {len(state_names)}), got {mse.shape}")
        for j, name in enumerate(state_names):
            values = mse[order, j]
            if not np.any(np.isfinite(values) & (values > 0)):
                continue  # noise-free channels predicted exactly: nothing to show on a log axis
            ax.plot(n_trajectories[order], values, styles.get(model, ":"), marker="o",
                    color=colours(j % 10), label=f"{name} ({MODEL_LABELS.get(model, model)})")
    ax.set_xlabel("training trajectories N")
    ax.set_ylabel("one-step MSE vs true next state")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize="x-small", ncol=2)
    ax.set_title(title or "Model error per state variable")
    fig.tight_layout()
    return fig


def model_test_from_arrays(errors, em_iterations=None, title=None,
                           ylabel="rollout MSE vs true trajectory", references=None):
    """Fig. 3a from a model test (Sec. 3.2): error against the training trajectories N.

    errors: {model: {label: (N (K,), mean (K,), se (K,))}} — the first label of each model is
    the horizontal position (red), the others other state variables (shades of blue); solid
    het, dashed gp, a band of one standard error. em_iterations: {model: (N (K,), mean EM
    iterations (K,))} adds a second panel (the tolerance's iteration count, Sec. 3.2).
    references: {label: (N (K,), mean (K,))}, grey dotted lines (a reference model's error).
    """
    if not errors:
        raise ValueError("errors: expected at least one model")
    panels = 2 if em_iterations else 1
    references = references or {}
    columns = {model: [] for model in sorted(errors)}  # legend: one column per model
    last = list(columns)[-1]
    legend_rows = max(len(errors[m]) + len(references) * (m == last) for m in columns)
    fig, axes = plt.subplots(1, panels, figsize=(6.0 + 3.2 * (panels - 1),
                                                 3.6 + 0.16 * legend_rows), squeeze=False,
                             gridspec_kw={"width_ratios": [2, 1][:panels]})
    ax = axes[0][0]
    styles = {"het": "-", "gp": "--"}
    for model in columns:
        labels = list(errors[model])
        blues = plt.get_cmap("Blues")(np.linspace(0.45, 0.95, max(len(labels) - 1, 1)))
        for k, label in enumerate(labels):
            n, mean, se = (np.asarray(a, dtype=np.float64) for a in errors[model][label])
            if not (n.shape == mean.shape == se.shape and n.ndim == 1):
                raise ValueError(f"errors[{model!r}][{label!r}]: expected three (K,) arrays, "
                                 f"got shapes {n.shape}, {mean.shape}, {se.shape}")
            if not np.any(np.isfinite(mean) & (mean > 0)):
                continue  # predicted exactly: nothing to show on a log axis
            order = np.argsort(n)
            colour = "tab:red" if k == 0 else blues[k - 1]
            (line,) = ax.plot(n[order], mean[order], styles.get(model, ":"), marker="o",
                              markersize=3, color=colour,
                              label=f"{label} ({MODEL_LABELS.get(model, model)})")
            columns[model].append(line)
            low = np.where(mean - se > 0, mean - se, np.nan)[order]
            ax.fill_between(n[order], low, (mean + np.nan_to_num(se))[order], color=colour,
                            alpha=0.15, linewidth=0)
    for label, (n, mean) in references.items():
        n, mean = np.asarray(n, dtype=np.float64), np.asarray(mean, dtype=np.float64)
        order = np.argsort(n)
        (line,) = ax.plot(n[order], mean[order], ":", color="0.35", linewidth=1.5, label=label)
        columns[last].append(line)
    ax.set_yscale("log")
    ax.set_xlabel("training trajectories N")
    ax.set_ylabel(ylabel)
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.grid(alpha=0.3, which="both")
    # Below the panel, so that no curve is hidden (the AUV has 8 state variables per model),
    # one column per model (padded with blank entries; the legend fills column by column);
    # handles long enough to show the dashes.
    rows = max(len(c) for c in columns.values())
    blank = matplotlib.lines.Line2D([], [], linestyle="none", label=" ")
    handles = [h for c in columns.values() for h in c + [blank] * (rows - len(c))]
    ax.legend(handles=handles, labels=[h.get_label() for h in handles], fontsize="x-small",
              ncol=len(columns), loc="upper center", bbox_to_anchor=(0.5, -0.16),
              handlelength=3.5, frameon=False)
    if em_iterations:
        em_ax = axes[0][1]
        for model, (n, mean) in sorted(em_iterations.items()):
            n, mean = np.asarray(n, dtype=np.float64), np.asarray(mean, dtype=np.float64)
            order = np.argsort(n)
            em_ax.plot(n[order], mean[order], styles.get(model, ":"), marker="o", markersize=3,
                       color=MODEL_COLOURS.get(model), label=MODEL_LABELS.get(model, model))
        em_ax.set_xlabel("training trajectories N")
        em_ax.set_ylabel("EM iterations to the tolerance (mean)")
        em_ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
        em_ax.grid(alpha=0.3)
    fig.suptitle(title or "Model error against training data", fontsize="medium")
    fig.tight_layout()
    return fig


def model_errors(runs):
    """(N (K,), {model: MSE (K, n)}, state names) of loaded runs of one domain.

    Each run contributes the mean over its updates of ``mse_<name>`` at N = its ``trajectories``;
    with ``accumulate`` each update is its own point, at N = n_train / horizon. Runs with the same
    N and model are averaged.
    """
    domain_names = {run.config.domain for run in runs}
    if len(domain_names) != 1:
        raise ValueError(f"runs: expected runs of one domain, got {sorted(domain_names)}")
    domain = domains.get(domain_names.pop())
    columns = [f"mse_{name}" for name in domain.state_names]
    points = {}
    for run in runs:
        missing = [c for c in columns if c not in run.metrics]
        if missing:
            raise RunDirectoryError(f"{run.path / METRICS}: missing column(s) {missing}")
        mse = np.stack([run.metrics[c] for c in columns], axis=1)
        rows = np.all(np.isfinite(mse), axis=1)
        if not np.any(rows):
            raise RunDirectoryError(f"{run.path / METRICS}: no update with model errors yet")
        if getattr(run.config, "accumulate", False) and "n_train" in run.metrics:
            horizon = run.config.horizon or domain.horizon
            for n_train, error in zip(run.metrics["n_train"][rows], mse[rows]):
                points.setdefault((run.config.model, round(n_train / horizon)), []).append(error)
        else:
            points.setdefault((run.config.model, run.config.trajectories), []).append(
                mse[rows].mean(axis=0))
    sizes = np.array(sorted({n for _, n in points}), dtype=np.float64)
    errors = {}
    for model in sorted({m for m, _ in points}):
        errors[model] = np.array([
            np.mean(points[(model, int(n))], axis=0) if (model, int(n)) in points
            else np.full(len(columns), np.nan) for n in sizes])
    return sizes, errors, domain.state_names


def model_error_figure(runs):
    """Fig. 3a from loaded runs of one domain."""
    sizes, errors, names = model_errors(runs)
    domain = runs[0].config.domain
    return model_error_from_arrays(sizes, errors, names, title=f"{domain}: one-step model error")


# -- Fig. 4: trajectories over the noise field ---------------------------------------------------


def simulate_paths(domain_name, policies, seed=0):
    """True and measured x-y paths of each policy from the task's fixed start, one episode each.

    policies: {label: policy}. Returns {label: (true (T + 1, 2), measured (T + 1, 2))}; every
    policy sees the same noise stream (environment seed `seed`).
    """
    domain = domains.get(domain_name)
    paths = {}
    for label, policy in policies.items():
        env = domain.make_env("fixed", int(seed))
        true, measured = [], []
        for timestep, _ in episode(env, domain, policy):
            true.append(env.physics.position()[:2])
            measured.append(timestep.observation["usbl"][:2])
        paths[label] = (np.array(true), np.array(measured))
    return paths


def trajectories_figure(domain_name, policies, seed=0, show_measurements=True, title=None):
    """Fig. 4: x-y paths of `policies` ({label: policy}) over sigma(r), goal and beacon marked.

    The background is the USBL noise standard deviation sigma(r) on a grid covering the paths,
    the goal and the beacon (at the origin); the measured positions of the last policy are
    drawn as dots when `show_measurements`.
    """
    if not policies:
        raise ValueError("policies: expected at least one {label: policy}")
    domain = domains.get(domain_name)
    paths = simulate_paths(domain_name, policies, seed)
    goal = np.asarray(domain.goal[:2], dtype=np.float64)
    points = np.vstack([goal[None], np.zeros((1, 2))] +
                       [np.vstack(p) for p in paths.values()])
    low, high = points.min(axis=0), points.max(axis=0)
    margin = 0.08 * np.max(high - low) + 5.0
    # A diverging path leaves the view rather than shrinking the arena to a dot.
    low = np.maximum(low - margin, VIEW_LIMITS[0])
    high = np.minimum(high + margin, VIEW_LIMITS[1])
    xs, ys = np.linspace(low[0], high[0], 200), np.linspace(low[1], high[1], 200)
    gx, gy = np.meshgrid(xs, ys)
    fig, ax = plt.subplots(figsize=(6.2, 5.2))
    alpha_a, alpha_x = common.usbl_noise_parameters(domain.make_env("fixed", int(seed)).physics)
    sigma = common.usbl_noise_sd(np.hypot(gx, gy), alpha_a, alpha_x)
    field = ax.pcolormesh(gx, gy, sigma, cmap="Greys", shading="auto",
                          norm=matplotlib.colors.LogNorm(vmin=sigma.min(), vmax=sigma.max()))
    fig.colorbar(field, ax=ax, label="USBL noise s.d. σ(r) [m] (log scale)")
    colours = plt.get_cmap("viridis")(np.linspace(0.0, 0.9, len(paths)))
    for colour, (label, (true, measured)) in zip(colours, paths.items()):
        ax.plot(true[:, 0], true[:, 1], color=colour, linewidth=2, label=label)
        ax.plot(true[0, 0], true[0, 1], "o", color=colour, markersize=4)
    if show_measurements:
        _, measured = list(paths.values())[-1]
        ax.plot(measured[:, 0], measured[:, 1], ".", color="tab:red", markersize=4, alpha=0.7,
                label=f"USBL measurements ({list(paths)[-1]})")
    ax.plot(*goal, marker="*", color="tab:green", markersize=16, markeredgecolor="k",
            linestyle="none", label="goal")
    ax.plot(0.0, 0.0, marker="^", color="gold", markersize=12, markeredgecolor="k",
            linestyle="none", label="beacon")
    ax.set_xlim(low[0], high[0])
    ax.set_ylim(low[1], high[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper left", fontsize="small", framealpha=0.9)
    ax.set_title(title or f"{domain_name}: true paths over the noise field")
    fig.tight_layout()
    return fig


def run_policies(path, snapshots=4):
    """{label: policy} of run `path`: the initial and final policies, and `snapshots` evenly
    spaced updates in between when the run keeps ``policies.npz`` (``params`` (U + 1, d))."""
    path = pathlib.Path(path)
    config = read_config(path)
    domain = domains.get(config.domain)
    final = read_policy(path)
    file = path / POLICIES
    if file.is_file():
        params = read_policy_history(path)  # (U + 1, d), as many rows as metrics.csv: checked
        rows = np.unique(np.linspace(0, len(params) - 1, snapshots + 2).round().astype(int))
        return {("initial" if i == 0 else f"update {i}"): final.with_params(params[i])
                for i in rows}
    updates = len(read_metrics(path)["update"]) - 1
    return {"initial": domain.make_policy(), f"update {updates} (final)": final}


BASELINE_COLOURS = {"sac-default": "tab:green", "sac-zoo": "tab:olive",
                    "sac-normalized": "tab:cyan", "ppo-default": "tab:purple",
                    "ppo-zoo": "tab:pink", "ppo-normalized": "tab:brown"}


def rolling_success(distance, radius=10.0, window=20):
    """Rule (a) of Fig. 2 after each evaluation k >= 1: the median goal distance of
    evaluations max(1, k - window + 1)..k is within `radius` (NaN at k = 0)."""
    distance = np.asarray(distance, dtype=np.float64)
    out = np.full(distance.shape, np.nan)
    for k in range(1, len(distance)):
        out[k] = float(np.median(distance[max(1, k - window + 1):k + 1]) <= radius)
    return out


def baselines_figure(curves, radius=10.0, window=20, reference=None, title=None):
    """Model-free agents against the model-based learner on one domain: the share of trials
    passing rule (a) (``rolling_success``) against training episodes and against training
    seconds, and the mean cost, -true return (+- one standard error, log scale), against
    training episodes.

    curves: {method: [(episodes, true_return, goal_distance, seconds) per trial, arrays over
    its evaluations]}; the methods "het" and "gp" are the learner's. A method's line is the
    mean over all its trials up to its shortest (solid); where some trials run longer (a 10x
    budget run on fewer seeds), the mean over those goes on, dashed and labelled with their
    count, from the evaluation where the shorter ones end. reference: the hand-made
    controller's return (dashed, grey).
    """
    if not curves:
        raise ValueError("curves: expected at least one method")
    fig, axes = plt.subplots(1, 3, figsize=(16.0, 4.2))
    shown = []
    for method in sorted(curves, key=lambda m: (_model_order(m), m)):
        trials = curves[method]
        colour = MODEL_COLOURS.get(method) or BASELINE_COLOURS.get(method)
        name = MODEL_LABELS.get(method, method)
        start, first = 0, True
        for k in sorted({len(t[0]) for t in trials}):
            # rows start - 1 .. k - 1 of the trials that reach row k - 1 (the row at 0
            # episodes is not drawn: the x axes are logarithmic)
            longer = [t for t in trials if len(t[0]) >= k]
            lo = max(start - 1, 1)
            if k - lo < (1 if first else 2):
                start = k
                continue
            episodes = np.asarray(longer[0][0][lo:k], dtype=np.float64)
            returns = np.stack([np.asarray(t[1][:k], dtype=np.float64) for t in longer])
            share = np.stack([rolling_success(t[2][:k], radius, window)
                              for t in longer])[:, lo:].mean(axis=0)
            seconds = np.nanmean(np.stack([np.asarray(t[3][lo:k], dtype=np.float64)
                                           for t in longer]), axis=0)
            style = dict(color=colour, linewidth=1.2, linestyle="-" if first else "--",
                         label=(f"{name} ({len(trials)})" if first else
                                f"{name}: {len(longer)} of {len(trials)} past "
                                f"{episodes[0]:g} episodes"))
            cost = -np.nanmean(returns, axis=0)[lo:]
            half = band_half_width(returns, "se")[lo:]
            axes[0].plot(episodes, share, **style)
            axes[1].plot(episodes, cost, **style)
            low = np.where(cost - half > 0, cost - half, np.nan)  # the band cut at 0
            axes[1].fill_between(episodes, low, cost + half, color=colour, alpha=0.2,
                                 linewidth=0)
            shown.append(cost)
            axes[2].plot(seconds, share, **style)
            start, first = k, False
    if reference is not None:
        axes[1].axhline(-reference, color="0.3", linestyle="--", linewidth=1.0,
                        label="hand-made controller")
        shown.append([-reference])
    axes[1].set_yscale("log")  # a diverging agent's cost is 100x the others'
    _fit_y(axes[1], np.concatenate([np.ravel(v) for v in shown]), "log")
    axes[0].set_ylabel(f"share of trials: median of the last {window}\nwithin {radius:g} m")
    axes[1].set_ylabel("cost, −true return (log), mean ± 1 s.e.")
    axes[2].set_ylabel(axes[0].get_ylabel())
    for ax, xlabel in zip(axes, ("training episodes", "training episodes",
                                 "training seconds (mean over trials; this machine)")):
        ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    for ax in (axes[0], axes[2]):
        ax.set_ylim(-0.03, 1.03)
    # one legend for the three panels, below them: inside a panel it covers the curves
    handles, labels = axes[1].get_legend_handles_labels()
    rows = -(-len(handles) // 9)
    fig.legend(handles, labels, loc="lower center", ncol=-(-len(handles) // rows),
               fontsize="small", frameon=False)
    fig.suptitle(title or "Model-free baselines")
    fig.tight_layout(rect=(0.0, 0.045 * rows + 0.02, 1.0, 1.0))
    return fig
