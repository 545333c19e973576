"""Figures from tiny run directories written in the documented format (hetpg/runs.py)."""

import subprocess
import sys
import pathlib

import imageio.v2 as imageio
import numpy as np
import pytest

from hetpg import domains, plot
from hetpg.commands import plot as plot_command
from hetpg.pg import Config
from hetpg.runs import (RunDirectoryError, write_config, write_metrics, write_policy,
                        write_policy_history)

SCRIPT = pathlib.Path(__file__).resolve().parent.parent / "scripts" / "plot.py"
UPDATES = 3


def make_run(path, model="het", seed=0, trajectories=2, domain="point", history=True):
    """A run directory as hetpg.runs writes it, with made-up numbers (no training)."""
    rng = np.random.default_rng([seed, trajectories, len(model)])
    config = Config(domain=domain, model=model, trajectories=trajectories, updates=UPDATES,
                    seed=seed).resolved()
    write_config(path, config)
    names = domains.get(domain).state_names
    rows = [dict(update=0, true_return=-14400.0)]
    for i in range(1, UPDATES + 1):
        row = dict(update=i, true_return=-14400.0 + 3000 * i + rng.normal(0, 300),
                   model_return=-12000.0, grad_norm=1.0, em_converged=True, model_mse=1.0,
                   n_train=trajectories * 20)
        row.update({f"mse_{n}": float(rng.uniform(1, 3) / trajectories) for n in names})
        rows.append(row)
    write_metrics(path, rows)
    initial = domains.get(domain).make_policy()
    params = np.array([initial.params - 0.05 * i for i in range(UPDATES + 1)])
    write_policy(path, initial.with_params(params[-1]))
    if history:
        write_policy_history(path, params)
    return path


@pytest.fixture
def runs(tmp_path):
    made = []
    for model in ("het", "gp"):
        for n in (2, 4):
            for seed in (0, 1):
                made.append(make_run(tmp_path / f"point-{model}-n{n}-s{seed}", model, seed, n))
    return made


def _check_png(path):
    image = imageio.imread(path)
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 200
    # Not a blank canvas: a figure has many distinct colours.
    assert len(np.unique(image.reshape(-1, image.shape[-1]), axis=0)) > 20


def test_learning_curves_one_panel_per_model_with_n_overlaid_and_pdf(runs, tmp_path):
    panels = plot.learning_curve_panels(plot.load_runs(runs))
    assert sorted(panels) == [("point", "gp"), ("point", "het")]
    assert sorted(panels[("point", "het")]) == [2, 4]
    assert panels[("point", "het")][2].shape == (2, UPDATES + 1)  # 2 seeds, U + 1 points
    fig = plot.learning_curves_figure(plot.load_runs(runs))
    assert [ax.get_title() for ax in fig.axes] == ["point, heteroscedastic GP",
                                                    "point, standard GP"]
    for ax in fig.axes:
        assert [line.get_label() for line in ax.lines] == ["N = 2 (2 trials)", "N = 4 (2 trials)"]
    written = plot.save_figure(fig, tmp_path / "fig2.png", pdf=True)
    _check_png(written[0])
    assert written[1].read_bytes().startswith(b"%PDF")


def _band(ax, index=0):
    """(lower, upper) edges of the index-th fill_between band of `ax`, per update."""
    vertices = ax.collections[index].get_paths()[0].vertices  # the polygon around the band
    x, y = vertices[:, 0], vertices[:, 1]
    updates = np.unique(x)
    return (np.array([y[x == u].min() for u in updates]),
            np.array([y[x == u].max() for u in updates]))


def test_the_band_is_one_standard_error_of_the_mean():
    rng = np.random.default_rng(5)
    returns = rng.normal(-1000.0, 300.0, size=(7, 6))
    fig = plot.learning_curves_from_arrays({("usv", "het"): {10: returns}})
    (ax,) = fig.axes
    (line,) = ax.lines
    np.testing.assert_allclose(line.get_ydata(), returns.mean(axis=0))
    low, high = _band(ax)
    # the independent truth: the sample sd (ddof 1) over sqrt(7), not the sd itself
    se = np.array([np.std(column, ddof=1) for column in returns.T]) / np.sqrt(7)
    np.testing.assert_allclose((high - low) / 2, se, rtol=1e-9)
    np.testing.assert_allclose((high + low) / 2, returns.mean(axis=0), rtol=1e-9)
    # one trial: no spread to show, a band of width 0
    fig = plot.learning_curves_from_arrays({("usv", "het"): {10: returns[:1]}})
    low, high = _band(fig.axes[0])
    np.testing.assert_allclose(high - low, 0.0)


def test_other_bands_and_a_bad_band():
    returns = np.array([[0.0, 1.0, 2.0], [2.0, 3.0, 6.0]])
    sd = np.array([np.sqrt(2.0), np.sqrt(2.0), np.sqrt(8.0)])  # ddof 1
    np.testing.assert_allclose(plot.band_half_width(returns, "std"), sd)
    np.testing.assert_allclose(plot.band_half_width(returns, "ci"), 1.96 * sd / np.sqrt(2))
    np.testing.assert_allclose(plot.band_half_width(returns), sd / np.sqrt(2))
    with_nan = np.array([[0.0, np.nan], [2.0, 4.0], [4.0, 8.0]])  # NaN: that trial is left out
    np.testing.assert_allclose(plot.band_half_width(with_nan),
                               [2.0 / np.sqrt(3), np.sqrt(8.0) / np.sqrt(2)])
    with pytest.raises(ValueError, match="band"):
        plot.learning_curves_from_arrays({("usv", "het"): {10: returns}}, band="iqr")


def test_each_panel_has_its_own_y_scale_and_the_reference_line():
    updates = np.arange(11)
    het = {n: np.stack([-1000.0 + 50 * updates + k for k in range(3)]) for n in (5, 10, 20)}
    gp = {5: np.stack([-1000.0 - 1e5 * updates, -1000.0 + 0 * updates])}  # one trial diverges
    fig = plot.learning_curves_from_arrays({("point", "het"): het, ("point", "gp"): gp},
                                           references={"point": -600.0})
    het_ax, gp_ax = fig.axes
    assert het_ax.get_title() == "point, heteroscedastic GP"
    # the het panel spans its own curves (about -1000..-500), untouched by gp's -5e5
    low, high = het_ax.get_ylim()
    assert -1200 < low < -1000 and -500 < high < 0
    assert gp_ax.get_ylim()[0] < -4e5
    assert [line.get_label() for line in het_ax.lines] == [
        "N = 5 (3 trials)", "N = 10 (3 trials)", "N = 20 (3 trials)", "hand-made controller"]
    np.testing.assert_allclose(het_ax.lines[-1].get_ydata(), [-600.0, -600.0])
    colours = {tuple(line.get_color()) for line in het_ax.lines[:3]}
    assert len(colours) == 3  # N told apart by colour
    # as the paper: the standard GP's row below the heteroscedastic GP's, a column per domain
    fig = plot.learning_curves_from_arrays({(d, m): het for d in ("point", "usv")
                                            for m in ("gp", "het")})
    assert [ax.get_title() for ax in fig.axes] == [
        "point, heteroscedastic GP", "usv, heteroscedastic GP", "point, standard GP",
        "usv, standard GP"]
    assert fig.axes[0].get_position().y0 > fig.axes[2].get_position().y1


def test_model_error_and_trajectories(runs, tmp_path):
    sizes, errors, names = plot.model_errors(plot.load_runs(runs))
    np.testing.assert_array_equal(sizes, [2, 4])
    assert errors["het"].shape == (2, 4) and names == ("x", "x_dot", "y", "y_dot")
    _check_png(plot.save_figure(plot.model_error_figure(plot.load_runs(runs)),
                                tmp_path / "fig3a.png")[0])

    policies = plot.run_policies(runs[0], snapshots=1)
    assert list(policies)[0] == "initial" and len(policies) == 3  # 0, a middle update, U
    _check_png(plot.save_figure(plot.trajectories_figure("point", policies),
                                tmp_path / "fig4.png")[0])
    without = make_run(tmp_path / "no-history", history=False)
    assert list(plot.run_policies(without)) == ["initial", f"update {UPDATES} (final)"]


def test_model_test_legend_has_one_column_per_model_below_the_panel(tmp_path):
    n = np.arange(1, 4)
    line = (n, 10.0 / n, np.ones(3))
    errors = {"het": {"horizontal": line, "a": line, "b": line}, "gp": {"horizontal": line}}
    fig = plot.model_test_from_arrays(errors, references={"no change": (n, np.ones(3))})
    (legend,) = [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    labels = [t.get_text() for t in legend.get_texts()]
    # filled column by column: gp's entry padded to het's 3 + the reference
    assert labels == ["horizontal (standard GP)", " ", " ", " ", "horizontal (heteroscedastic GP)",
                      "a (heteroscedastic GP)", "b (heteroscedastic GP)", "no change"]
    fig.canvas.draw()  # lays the legend out
    renderer = fig.canvas.get_renderer()
    left = [t.get_window_extent(renderer).x0 for t in legend.get_texts()]
    assert max(left[:4]) < min(left[4:])  # two columns: gp's, then het's
    box = legend.get_window_extent(renderer)
    assert box.y1 <= fig.axes[0].get_window_extent().y0  # below the axes: hides no curve
    _check_png(plot.save_figure(fig, tmp_path / "fig3a.png")[0])


def test_paths_start_at_the_task_start():
    paths = plot.simulate_paths("point", {"initial": domains.get("point").make_policy()})
    true, measured = paths["initial"]
    assert true.shape == (domains.get("point").horizon + 1, 2)
    np.testing.assert_allclose(true[0], [40.0, 40.0])
    assert not np.allclose(measured, true)  # USBL noise


def test_missing_and_malformed_runs_name_the_path(tmp_path):
    with pytest.raises(RunDirectoryError, match="nowhere"):
        plot.load_run(tmp_path / "nowhere")
    run = make_run(tmp_path / "broken")
    (run / "metrics.csv").write_text("update,true_return\n0,-1\n1,oops\n")
    with pytest.raises(RunDirectoryError, match=r"broken.*metrics\.csv.*'oops'"):
        plot.load_run(run)
    (run / "metrics.csv").write_text("update,other\n0,1\n")
    with pytest.raises(RunDirectoryError, match="true_return"):
        plot.load_run(run)
    (run / "config.json").write_text("{not json")
    with pytest.raises(RunDirectoryError, match="config.json"):
        plot.load_run(run)


def test_script_errors_without_traceback(tmp_path):
    result = subprocess.run(
        [sys.executable, str(SCRIPT), "curves", str(tmp_path / "nowhere"), "--out",
         str(tmp_path / "x.png")], capture_output=True, text=True)
    assert result.returncode == 2
    assert f"argument RUN: {tmp_path / 'nowhere'} does not exist" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("args, message", [
    (["curves", "{tmp}/nowhere", "--out", "{tmp}/x.png"],
     "argument RUN: {tmp}/nowhere does not exist"),
    (["model-error", "{tmp}/empty", "{tmp}/nowhere", "--out", "{tmp}/x.png"],
     "argument RUN: {tmp}/nowhere does not exist"),
    (["curves", "{tmp}/empty", "--out", "{tmp}/x.svg"], "argument --out: expected a .png path"),
    (["curves", "{tmp}/empty", "--out", "{tmp}/x.png"], "{tmp}/empty is not a hetpg run directory"),
])
def test_command_errors_name_the_argument(tmp_path, capsys, args, message):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit) as exit:
        plot_command.main([a.format(tmp=tmp_path) for a in args])
    assert exit.value.code == 2
    assert message.format(tmp=tmp_path) in capsys.readouterr().err
    assert [p.name for p in tmp_path.iterdir()] == ["empty"]


def test_model_errors_name_the_file_when_columns_are_missing(tmp_path):
    run = make_run(tmp_path / "run")
    text = (run / "metrics.csv").read_text().splitlines()
    keep = [i for i, c in enumerate(text[0].split(",")) if not c.startswith("mse_")]
    (run / "metrics.csv").write_text(
        "\n".join(",".join(line.split(",")[i] for i in keep) for line in text) + "\n")
    with pytest.raises(RunDirectoryError, match=r"metrics\.csv: missing column\(s\)"):
        plot.model_errors(plot.load_runs([run]))


def test_models_overlaid_one_panel_per_n_for_fig3b():
    returns = np.array([[-5.0, -4.0, -3.0], [-7.0, -6.0, -3.0]])
    fig = plot.learning_curves_from_arrays(
        {("auv", 5): {"gp": returns, "het": returns - 1.0}}, overlay="model", yscale="log")
    (ax,) = fig.axes
    assert ax.get_title() == "auv, N = 5 trajectories"
    assert [line.get_label() for line in ax.lines] == ["heteroscedastic GP (2 trials)",
                                                       "standard GP (2 trials)"]
    np.testing.assert_allclose(ax.lines[1].get_ydata(), [6.0, 5.0, 3.0])  # the cost, -mean
    with pytest.raises(ValueError, match="overlay"):
        plot.learning_curves_from_arrays({("auv", 5): {"gp": returns}}, overlay="trials")


def test_baseline_trials_run_longer_go_on_dashed_as_the_mean_of_those_only():
    # two trials to 3 rows (0, 10, 20 episodes) and one to 6 (to 50): the solid line is the
    # mean of all three over rows 1-2, the dashed one the long trial's rows 2-5 alone
    episodes = 10.0 * np.arange(6)
    long = (episodes, -np.array([100.0, 90, 80, 70, 60, 50]), np.array([50.0, 5, 5, 5, 50, 50]),
            np.arange(6.0))
    short = [(episodes[:3], -np.array([100.0, 60, 40]), np.array([50.0, 50, 50]),
              np.arange(3.0) * s) for s in (2.0, 4.0)]
    fig = plot.baselines_figure({"sac-normalized": [long, *short]}, window=2)
    share_ax, cost_ax, seconds_ax = fig.axes
    solid, dashed = cost_ax.lines
    assert solid.get_label() == "sac-normalized (3)" and solid.get_linestyle() == "-"
    assert dashed.get_label() == "sac-normalized: 1 of 3 past 20 episodes"
    assert dashed.get_linestyle() == "--"
    np.testing.assert_allclose(solid.get_xdata(), [10.0, 20.0])
    np.testing.assert_allclose(solid.get_ydata(), [(90 + 60 + 60) / 3, (80 + 40 + 40) / 3])
    np.testing.assert_allclose(dashed.get_xdata(), [20.0, 30.0, 40.0, 50.0])
    np.testing.assert_allclose(dashed.get_ydata(), [80.0, 70.0, 60.0, 50.0])
    # rule (a) over a window of 2: the long trial passes at rows 1-3 (medians 5, 5, 5; then
    # 27.5 and 50)
    np.testing.assert_allclose(share_ax.lines[0].get_ydata(), [1 / 3, 1 / 3])
    np.testing.assert_allclose(share_ax.lines[1].get_ydata(), [1.0, 1.0, 0.0, 0.0])
    np.testing.assert_allclose(seconds_ax.lines[0].get_xdata(), [(1 + 2 + 4) / 3, 14 / 3])
    np.testing.assert_allclose(seconds_ax.lines[1].get_xdata(), [2.0, 3.0, 4.0, 5.0])
    # trials of one length: one solid line each, nothing dashed
    fig = plot.baselines_figure({"ppo-zoo": short, "het": short})
    assert [l.get_linestyle() for l in fig.axes[1].lines] == ["-", "-"]
