"""hetpg-reproduce and hetpg.experiments: clear refusals, tables of hand-made results against
hand-computed statistics, the Sec. 3.2 model test's plumbing against an exact model."""

import csv
import importlib.util
import json
import math
import pathlib
import shutil
import subprocess
import sys
import tempfile

import numpy as np
import pytest

from hetpg import domains, sweeps
from hetpg.data import episode
from hetpg.commands import reproduce
from hetpg.experiments import registry
from hetpg.experiments.base import Scale, grid, points_of
from hetpg.experiments.model_test import (model_test, no_change_errors, random_policies,
                                          random_policy_data, trajectory_errors)
from hetpg.experiments.tasks import ModelErrorTask, TrainTask
from hetpg.experiments.reference import reference_controller, reference_return
from hetpg.experiments.training import (TrainingFigure, first_within, goal_distance_column,
                                        last_change, last_evaluations, success_median,
                                        success_return,
                                        trial_checkpoints, updates_to_median, within_share)
from hetpg.pg import Config
from hetpg.runs import write_config, write_metrics, write_policy, write_policy_history

ROOT = pathlib.Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("args, message", [
    (["fig5"], "argument {fig2,fig2-paper,fig2-seeds,fig3a,fig3a-policy,fig3b,fig4,baselines,all}: invalid choice: 'fig5'"),
    (["fig2", "--trajectories", "5", "0"],
     "argument --trajectories: expected a positive integer, got 0"),
    (["fig3a", "--trajectories", "x"], "argument --trajectories: expected a positive integer"),
    (["fig2", "--trials", "0"], "argument --trials: expected a positive integer, got 0"),
    (["fig2", "--trials", "99999999999999999999", "--aggregate-only"],
     "argument --trials: expected at most 10000, got 99999999999999999999"),
    (["fig3a", "--trials", "10000", "--trajectories", *map(str, range(1, 60))],
     "argument --trials: expected a grid of at most 1000000 points per domain (models x N x "
     "trials is 1180000), got 10000"),
    (["all", "--trials", "-3"], "argument --trials: expected a positive integer, got -3"),
    (["fig4", "--trajectories", "5", "10"],
     "argument --trajectories: expected one N for fig4 (it shows one run)"),
    (["fig2", "--domain", "auv"], "argument --domain: invalid choice: 'auv'"),
    (["fig2", "--models", "het", "lgp"], "argument --models: invalid choice: 'lgp'"),
    (["fig4", "--models", "gp"], "argument --models: expected het for fig4 (it shows a het run)"),
    (["fig3b", "--domain", "usv"], "unrecognized arguments: --domain usv"),
    (["fig2", "--ray", "not an address"],
     "argument --ray: expected 'auto', HOST:PORT or ray://HOST:PORT (port 1-65535), got "
     "'not an address'"),
    (["fig2", "--ray", "head:70000"], "argument --ray: expected 'auto', HOST:PORT"),
    pytest.param(["fig2", "--ray", "127.0.0.1:9"],  # nothing listens on the discard port
                 "argument --ray: cannot reach the Ray cluster at 127.0.0.1:9",
                 marks=pytest.mark.skipif(not importlib.util.find_spec("ray"),
                                          reason="Ray is not installed: pip install '.[test]'")),
])
def test_bad_arguments_fail_with_a_clear_message(args, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exit_:
        reproduce.main([*args, "--results", str(tmp_path / "r"), "--work", str(tmp_path / "w")]
                       if args[0] != "fig5" else args)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "r").exists() and not (tmp_path / "w").exists()


def test_the_script_is_the_console_command():
    command = shutil.which("hetpg-reproduce", path=str(pathlib.Path(sys.executable).parent))
    if command is None:
        pytest.skip("hetpg-reproduce is not installed (pip install . puts it beside python)")
    installed = subprocess.run([command, "fig2", "--help"], capture_output=True, text=True,
                               timeout=120)
    script = subprocess.run([sys.executable, str(ROOT / "scripts" / "reproduce.py"), "fig2",
                             "--help"], capture_output=True, text=True, timeout=120)
    assert installed.returncode == 0 and script.returncode == 0, installed.stderr + script.stderr
    assert installed.stdout.startswith("usage: hetpg-reproduce fig2")
    assert installed.stdout == script.stdout


def test_the_subcommands_come_from_the_registry(monkeypatch, capsys):
    kind = TrainingFigure(
        "figx", ("point", "usv"), help="a kind of this test only",
        paper=Scale((3,), 1, 2), quick=Scale((1,), 1, 1))
    monkeypatch.setitem(registry.KINDS, "figx", kind)
    p = reproduce.parser()
    assert ("{fig2,fig2-paper,fig2-seeds,fig3a,fig3a-policy,fig3b,fig4,baselines,figx,all}"
            in p.format_help())
    assert "a kind of this test only" in p.format_help()
    (experiment,) = reproduce.build_experiments(p.parse_args(["figx", "--domain", "usv",
                                                              "--quick"]))
    assert experiment.kind is kind and experiment.name == "figx-usv-quick"
    assert [(q.key, q.settings["updates"]) for q in experiment.points] == [
        ("figx-usv-quick/usv-het-n1-t0", 1), ("figx-usv-quick/usv-gp-n1-t0", 1)]
    every = reproduce.build_experiments(p.parse_args(["all"]))
    assert [e.name for e in every][-2:] == ["figx-point", "figx-usv"]
    with pytest.raises(SystemExit):
        p.parse_args(["figx", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "a kind of this test only. The paper's grid: N = 3; 1 trials; U = 2 (--quick: N = 1; " \
           "1 trials; U = 1)." in text
    assert "U of the training runs (fig2, fig2-paper, fig2-seeds, fig3b, fig4, figx)" in text
    with pytest.raises(SystemExit):
        p.parse_args(["figx", "--domain", "auv"])
    assert "argument --domain: invalid choice: 'auv'" in capsys.readouterr().err


def test_quick_results_go_under_runs_unless_results_says_otherwise(tmp_path, monkeypatch,
                                                                    capsys):
    monkeypatch.chdir(tmp_path)
    one = ["fig3a", "--domain", "point", "--models", "gp", "--trajectories", "1", "--trials", "1",
           "--workers", "1", "--no-progress", "--quick"]
    assert reproduce.main(one) == 0
    quick = pathlib.Path("runs", "results-quick")
    assert (quick / "fig3a-point-quick" / "point-gp-n1-t0" / "model-error.json").is_file()
    out = capsys.readouterr().out
    assert f"fig3a-point-quick: wrote {quick / 'fig3a-point-quick.csv'}, " in out
    assert not pathlib.Path("results").exists()
    assert reproduce.main([*one, "--aggregate-only", "--results", "elsewhere"]) == 0
    assert "fig3a-point-quick: no finished runs yet in elsewhere\n" in capsys.readouterr().out
    assert reproduce.main(["fig4", "--domain", "usv", "--aggregate-only"]) == 0  # paper scale
    assert "fig4-usv: no finished runs yet in results\n" in capsys.readouterr().out
    if (ROOT / ".git").exists():  # and this checkout's git ignores the quick folder, not results/
        ignored = [subprocess.run(["git", "-C", str(ROOT), "check-ignore", "-q", str(path)]
                                  ).returncode for path in (quick / "a.csv", "results/a.csv")]
        assert ignored == [0, 1]


def test_the_tasks_import_without_the_figures():
    # A sweep's worker unpickles its task: it needs the training code, not matplotlib.
    code = "import sys, hetpg.experiments.tasks\nprint(' '.join(sys.modules))"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120, cwd=tempfile.gettempdir(), check=True).stdout.split()
    assert "hetpg.pg" in loaded and "hetpg.runs" in loaded
    assert not {"matplotlib", "hetpg.plot", "hetpg.experiments.registry"} & set(loaded)


def test_grid_names_runs_deterministically_and_trial_t_is_seed_t():
    points = grid("fig2-usv", TrainTask, ["usv"], ["het", "gp"], [5, 10],
                              3, updates=7)
    assert len(points) == 12 and len({p.key for p in points}) == 12
    point = next(p for p in points if p.name == "usv-gp-n10-t2")
    assert point.settings == dict(domain="usv", model="gp", trajectories=10, seed=2, updates=7)
    assert point.key == "fig2-usv/usv-gp-n10-t2" and point.task is TrainTask


def test_paper_and_quick_grids():
    fig2 = registry.get("fig2").build()
    assert [e.name for e in fig2] == ["fig2-point", "fig2-usv"]
    assert len(points_of(fig2)) == 120  # 2 domains x 2 models x 3 N x 10 trials
    assert {p.settings["updates"] for p in points_of(fig2)} == {200}
    (fig3a,) = registry.get("fig3a").build("auv")
    assert len(fig3a.points) == 2 * 20 * 10
    assert fig3a.points[0].settings == dict(domain="auv", model="het", trajectories=1, seed=0,
                                            horizon=20, tol=1e-4, max_iter=1000, n_samples=100)
    assert {p.task for p in fig3a.points} == {ModelErrorTask}
    (fig3b,) = registry.get("fig3b").build(updates=50)
    assert {(p.settings["trajectories"], p.settings["horizon"], p.settings["updates"])
            for p in fig3b.points} == {(5, 100, 50)}
    (gp_only,) = registry.get("fig3b").build(models=["gp"])
    assert [p.key for p in gp_only.points] == [f"fig3b-auv/auv-gp-n5-t{t}" for t in range(10)]
    assert [p.key for p in gp_only.kind.covering(gp_only).points] == [
        p.key for p in gp_only.points] + [f"fig3b-auv/auv-het-n5-t{t}" for t in range(10)]
    (fig4,) = registry.get("fig4").build("usv")
    assert [p.key for p in fig4.points] == ["fig2-usv/usv-het-n10-t0"]
    quick = registry.get("fig2").build(quick=True)
    assert all(e.name.endswith("-quick") for e in quick)
    every = [e for kind in registry.paper_kinds() for e in kind.build(quick=True)]
    assert len(points_of(every)) == 64  # fig4 shares fig2's runs
    # the other estimator beside Fig. 2: its het runs at N = 10 with fig2's settings otherwise
    other = registry.get("fig2-paper").build()
    assert [e.name for e in other] == ["fig2-paper-point", "fig2-paper-usv"]
    assert [p.key for p in other[1].points] == [
        f"fig2-paper-usv/usv-het-n10-t{t}" for t in range(10)]
    assert other[0].points[3].settings == dict(domain="point", model="het", trajectories=10,
                                              seed=3, updates=200, estimator="paper")
    with pytest.raises(ValueError, match="models: expected one of \\('het',\\)"):
        registry.get("fig2-paper").build(models=["gp"])
    # fig2's grid on the seeds after its own: trial t is seed t, 10-19, fig2's settings
    held_out = registry.get("fig2-seeds").build("usv")[0]
    fig2_usv = registry.get("fig2").build("usv")[0]
    assert [p.key for p in held_out.points] == [
        f"fig2-seeds-usv/usv-{m}-n{n}-t{t}" for m in ("het", "gp") for n in (5, 10, 20)
        for t in range(10, 20)]
    assert [p.settings for p in held_out.points] == [
        dict(p.settings, seed=p.settings["seed"] + 10) for p in fig2_usv.points]
    (few,) = registry.get("fig2-seeds").build("point", trials=3, trajectories=[10])
    assert [p.settings["seed"] for p in few.points] == [10, 11, 12] * 2
    assert [p.key for p in few.kind.covering(few).points][:6] == [p.key for p in few.points]
    assert len(few.kind.covering(few).points) == 60
    assert registry.get("fig2-seeds") not in registry.paper_kinds()
    assert registry.get("fig2-paper") in registry.paper_kinds()
    assert "N = 5, 10, 20; 10 trials (seeds 10-19); U = 200" in registry.get(
        "fig2-seeds").scale_text()
    (policy,) = registry.get("fig3a-policy").build()
    assert len(policy.points) == 2 * 20 * 10 and policy.name == "fig3a-policy-point"
    assert policy.points[0].settings == dict(
        domain="point", model="het", trajectories=1, seed=0, horizon=20, tol=1e-4,
        max_iter=1000, n_samples=100, actions="policy")
    with pytest.raises(ValueError, match="figure: expected one of"):
        registry.get("fig5")


# -- tables of hand-made results -------------------------------------------------------------------

U = 4


def make_run(folder, model, trial, returns, closest, mse, trajectories=5, steps=None):
    """A finished run as hetpg.runs writes it, with chosen numbers (no training). steps: the
    U rows' step columns (a dict of column -> U values), or none."""
    config = Config(domain="usv", model=model, trajectories=trajectories, updates=U,
                    seed=trial).resolved()
    write_config(folder, config)
    rows = [dict(update=0, true_return=returns[0], final_distance=closest[0] + 1,
                 closest_distance=closest[0])]
    for i in range(1, U + 1):
        row = dict(update=i, true_return=returns[i], final_distance=closest[i] + 1,
                   closest_distance=closest[i], model_return=0.0, collect_time=0.5,
                   fit_time=1.0, gradient_time=0.5, em_iterations=3, em_converged=1,
                   model_mse=mse)
        row.update({f"mse_{v}": mse for v in domains.get("usv").state_names})
        row.update({column: values[i - 1] for column, values in (steps or {}).items()})
        rows.append(row)
    write_metrics(folder, rows)
    policy = domains.get("usv").make_policy()
    write_policy(folder, policy)
    write_policy_history(folder, np.tile(policy.params, (U + 1, 1)))


def test_the_fig2_table_of_hand_made_runs(tmp_path):
    (experiment,) = registry.get("fig2").build("usv", trials=3, updates=U, trajectories=[5])
    results = tmp_path / "results"
    far = [50.0] * (U + 1)
    het = {0: ([-900, -500, -300, -200, -100], [60, 40, 8, 9, 5]),     # reached at 2, stays
           1: ([-900, -600, -400, -300, -200], [60, 40, 30, 6, 7]),    # reached at 3, stays
           2: ([-900, -700, -500, -400, -300], [60, 40, 9, 30, 20])}   # reached at 2, leaves
    steps = {0: dict(step_accepted=[1, 1, 0, 1], step_verified=[1, 0, -1, 1],
                     step_garbage=[0, 0, 1, 0]),
             1: dict(step_accepted=[0] * U, step_verified=[-1] * U, step_garbage=[0] * U),
             2: dict(step_accepted=[1] * U, step_verified=[0] * U, step_garbage=[0] * U)}
    for trial, (returns, closest) in het.items():
        make_run(results / "fig2-usv" / f"usv-het-n5-t{trial}", "het", trial, returns, closest,
                 mse=float(trial + 1), steps=steps[trial])
    # no step columns (as learner-v1's runs); the return moves by 0.5 at update 2, 0 at 4
    make_run(results / "fig2-usv" / "usv-gp-n5-t0", "gp", 0, [-900, -800, -799.5, -700, -700],
             far, mse=10.0)
    # a gp run cut short (3 updates of 4): not finished, not in the table
    short = results / "fig2-usv" / "usv-gp-n5-t1"
    make_run(short, "gp", 1, [-900] * (U + 1), far, mse=10.0)
    lines = (short / "metrics.csv").read_text().splitlines(keepends=True)
    (short / "metrics.csv").write_text("".join(lines[:-1]))
    written = experiment.kind.summarise(experiment, results)
    assert [p.name for p in written] == ["fig2-usv.csv", "fig2-usv-trials.csv", "fig2-usv.png"]
    with open(results / "fig2-usv.csv") as f:
        het_row, gp_row = list(csv.DictReader(f))
    # final returns -100, -200, -300: mean -200, sd 100, SE 100 / sqrt(3)
    assert (het_row["model"], het_row["N"], het_row["trials"]) == ("het", "5", "3")
    assert float(het_row["final_return_mean"]) == pytest.approx(-200.0)
    assert float(het_row["final_return_se"]) == pytest.approx(100 / math.sqrt(3), rel=1e-6)
    # goal region (closest approach <= 10 m) first reached at updates 2, 3, 2: mean 7/3,
    # SE = sd([2, 3, 2]) / sqrt(3) = (1 / sqrt(3)) / sqrt(3) = 1 / 3
    assert float(het_row["reached_share"]) == 1.0
    assert float(het_row["updates_to_goal_mean"]) == pytest.approx(7 / 3)
    assert float(het_row["updates_to_goal_se"]) == pytest.approx(1 / 3, rel=1e-6)
    # converged: in the region at the last ceil(4 / 10) = 1 update: trials 0 and 1
    assert float(het_row["converged_share"]) == pytest.approx(2 / 3)
    assert float(het_row["model_mse_mean"]) == pytest.approx(2.0)  # mse 1, 2, 3
    assert float(het_row["final_closest_mean"]) == pytest.approx((5 + 7 + 20) / 3)
    assert float(het_row["final_return_median"]) == -200.0
    # final distances (closest + 1 here) 6, 8, 21: median 8, two of three end within 10 m
    assert float(het_row["final_distance_median"]) == 8.0
    assert float(het_row["ends_in_region_share"]) == pytest.approx(2 / 3)
    assert float(het_row["run_seconds_mean"]) == pytest.approx(4 * 2.0)
    assert (gp_row["model"], gp_row["trials"]) == ("gp", "1")
    assert float(gp_row["final_return_mean"]) == -700.0 and gp_row["final_return_se"] == ""
    assert float(gp_row["reached_share"]) == 0.0 and gp_row["updates_to_goal_mean"] == ""
    with open(results / "fig2-usv-trials.csv") as f:
        trials = list(csv.DictReader(f))
    # one row per finished run, het before gp, by trial; the cut-short gp run is left out
    assert [r["run"] for r in trials] == [f"fig2-usv/usv-het-n5-t{t}" for t in range(3)] + [
        "fig2-usv/usv-gp-n5-t0"]
    assert trial_checkpoints(U) == [0, 1, 2, 3, 4]
    assert trial_checkpoints(200) == [0, 25, 50, 100, 150, 200]
    assert [float(trials[2][f"return_at_{u}"]) for u in range(U + 1)] == het[2][0]
    assert [(r["first_in_region"], r["converged"], r["final_distance"], r["closest_distance"])
            for r in trials] == [("2", "1", "6", "5"), ("3", "1", "8", "7"),
                                 ("2", "0", "21", "20"), ("", "0", "51", "50")]
    assert float(trials[0]["run_seconds"]) == pytest.approx(4 * 2.0)
    # the docs' Markdown tables show the same numbers (SE 100 / sqrt(3) = 57.7; closest 32 / 3)
    text = experiment.kind.markdown(experiment, results)
    assert ("| het | 5 | 3 | -900 | -200 ± 58 | -200 | 10.7 | 3 / 3 | 2.3 ± 0.3 | 2 / 3 | 8 |"
            in text)
    assert "| gp | 5 | 1 | -900 | -700 | -700 | 50.0 | 0 / 1 | - | 0 / 1 | 8 |" in text
    assert "true return after 0 / 1 / 2 / 3 / 4 |" in text
    # success (usv: the closest approach) over the last 20 evaluations, here updates 1-4:
    # trial 0 40, 8, 9, 5 (median 8.5, 3 of 4 within), trial 1 40, 30, 6, 7 (median 18.5, 2 of
    # 4), trial 2 40, 9, 30, 20 (median 25, 1 of 4); every final return is far above the
    # heading controller's -9000 or so
    assert [(r["last_median_distance"], r["last_within_share"], r["success_median"],
             r["success_within"], r["success_return"]) for r in trials] == [
        ("8.5", "0.75", "1", "0", "1"), ("18.5", "0.5", "0", "0", "1"),
        ("25", "0.25", "0", "0", "1"), ("50", "0", "0", "0", "1")]
    assert [r["updates_to_median"] for r in trials] == [""] * 4  # U = 4 < the 10-update window
    # the first evaluation within 10 m (the closest approach here): updates 2, 3, 2, never
    assert [r["first_within"] for r in trials] == ["2", "3", "2", ""]
    assert float(het_row["first_within_share"]) == 1.0 and gp_row["first_within_share"] == "0"
    assert float(het_row["first_within_mean"]) == pytest.approx(7 / 3)
    assert float(het_row["first_within_se"]) == pytest.approx(1 / 3, rel=1e-6)
    assert float(het_row["first_within_median"]) == 2.0 and gp_row["first_within_mean"] == ""
    # how each run moved: the best return of updates 1-4, the last update whose return moved
    # by more than 1 (gp: 3, as 0.5 does not count), and the step counts (blank without them)
    assert [(r["best_return"], r["last_change"], r["steps_accepted"], r["steps_verified"],
             r["steps_garbage"]) for r in trials] == [
        ("-100", "4", "3", "2", "1"), ("-200", "4", "0", "0", "0"), ("-300", "4", "4", "0", "0"),
        ("-700", "3", "", "", "")]
    assert float(het_row["success_median_share"]) == pytest.approx(1 / 3)
    assert float(het_row["last_within_share_mean"]) == pytest.approx(0.5)
    assert float(het_row["success_within_share"]) == 0.0
    assert het_row["success_distance"] == "closest_distance"
    assert -9600 < float(het_row["reference_return"]) < -9000
    assert ("| het | 5 | 2 | -900 / -700 / -500 / -400 / -300 | 20.0 | 2 | no | 25.0 | 25 % | "
            "no / no / yes | - | 8 |") in text
    assert "| het | 5 | 3 | 1 / 3 | 0 / 3 | 3 / 3 | - (-; 0 / 3) |" in text
    assert "(a) median closest approach of the last 20 evaluations within 10 m" in text
    (results / "fig2-usv-trials.csv").unlink()  # without the per-run CSV: the tables alone
    assert experiment.kind.markdown(experiment, results) == "\n\n".join(text.split("\n\n")[:2])


def test_a_table_cell_keeps_the_digits_its_markdown_rounds(tmp_path):
    from hetpg.experiments.tables import number, read_table, write_table
    write_table(tmp_path / "t.csv", [dict(initial_return=-18037.499999999898)])
    (row,) = read_table(tmp_path / "t.csv")
    assert number(row["initial_return"], "{:.0f}") == "-18037"  # not -18037.5, then -18038


def test_the_success_rules_on_hand_made_distances():
    # U = 30: the last 20 evaluations are updates 11-30; update 0 never counts
    distances = np.full(31, 50.0)
    distances[11:21] = 5.0  # 10 of the 20 within 10 m, the other 10 at 50 m: median 27.5
    assert last_evaluations(distances, 30).tolist() == distances[11:].tolist()
    assert not success_median(distances, 30) and within_share(distances, 30) == 0.5
    distances[21] = 10.0  # 11 of 20, the boundary counts as within: median 10
    assert success_median(distances, 30) and within_share(distances, 30) == 0.55
    distances[22:30] = 1.0  # 19 of 20 (rule (b) asks 18)
    assert within_share(distances, 30) == 0.95
    # the table's U cuts the run: U = 20 reads updates 1-20 (10 at 50 m, 10 at 5 m: median
    # 27.5), U = 21 updates 2-21 (9 at 50 m: median 7.5)
    assert not success_median(distances, 20) and success_median(distances, 21)
    assert last_evaluations(distances, 4).tolist() == [50.0] * 4  # U < 20: updates 1..U
    # the running 10-update median: updates 11-20 at 5 m; the window ending at u holds
    # u - 10 of them, a majority (median <= 10) from u = 16 on
    assert updates_to_median(distances, 30) == 16
    assert updates_to_median(np.full(31, 50.0), 30) is None
    assert updates_to_median(np.zeros(31), 30) == 10  # the first full window: updates 1-10
    # the first evaluation within 10 m: update 11; the initial policy's (update 0) never
    # counts, and the table's U cuts the run
    assert first_within(distances, 30) == 11 and first_within(distances, 10) is None
    assert first_within(np.zeros(31), 30) == 1 and first_within(np.full(31, 50.0), 30) is None
    assert first_within([50.0, 10.0], 1) == 1  # the boundary counts as within
    # rule (c): at least the controller's return less 5 % of its magnitude; beating it counts
    assert success_return(-1050.0, -1000.0) and not success_return(-1050.1, -1000.0)
    assert success_return(-500.0, -1000.0) and success_return(-1.0, None) is None
    assert [goal_distance_column(d) for d in ("point", "usv", "auv")] == [
        "final_distance", "closest_distance", "final_distance"]
    # last_change: a move of more than 1 counts, of exactly 1 not; none at all gives 0; U cuts
    assert last_change([-5.0, -5.0, -5.0], 2) == 0
    assert last_change([-9.0, -5.0, -4.0, -4.0], 3) == 1
    assert last_change([-9.0, -5.0, -3.0, 0.0], 2) == 2


def test_the_hand_made_controllers_reach_the_goal():
    for name in ("point", "usv"):
        domain = domains.get(name)
        env = domain.make_env("fixed", 0)
        positions = [env.physics.state()[list(domain.position_index)]
                     for _ in episode(env, domain, reference_controller(name))]
        distance = np.linalg.norm(np.array(positions) - domain.goal, axis=1)
        # the point robot stops at the goal; the USV, which cannot stop, passes close to it
        assert (distance[-1] if name == "point" else distance.min()) < 5.0
    # the yardstick is a true return, far above the initial policies' -6300 and -18000
    assert -2000 < reference_return("point") < -1700
    assert -9500 < reference_return("usv") < -9000
    assert reference_controller("auv") is None and reference_return("auv") is None


def test_a_sweep_of_part_of_a_grid_tabulates_every_finished_run(tmp_path, capsys):
    # finished: het N = 5 trials 0-2 and het N = 10 trial 0; the command asks for N = 5 trial 0
    results = tmp_path / "results"
    for trial in range(3):
        make_run(results / "fig2-usv" / f"usv-het-n5-t{trial}", "het", trial,
                 [-900, -500, -300, -200, -100 * (trial + 1)], [50.0] * (U + 1), mse=1.0)
    make_run(results / "fig2-usv" / "usv-het-n10-t0", "het", 0, [-900, -400, -300, -200, -50],
             [50.0] * (U + 1), mse=1.0, trajectories=10)
    assert reproduce.main(["fig2", "--domain", "usv", "--updates", str(U), "--trials", "1",
                           "--trajectories", "5", "--aggregate-only", "--markdown", "--results",
                           str(results), "--work", str(tmp_path / "w")]) == 0
    assert "| het | 10 | 1 | -900 | -50 | -50 |" in capsys.readouterr().out  # --markdown
    with open(results / "fig2-usv.csv") as f:
        rows = [(r["model"], r["N"], r["trials"], float(r["final_return_mean"]))
                for r in csv.DictReader(f)]
    assert rows == [("het", "5", "3", -200.0), ("het", "10", "1", -50.0)]
    with open(results / "fig2-usv-trials.csv") as f:
        assert len(list(csv.DictReader(f))) == 4
    # the library call tabulates the experiment it is given: the part alone
    (part,) = registry.get("fig2").build("usv", trials=1, updates=U, trajectories=[5])
    part.kind.summarise(part, results)
    with open(results / "fig2-usv.csv") as f:
        assert [r["trials"] for r in csv.DictReader(f)] == ["1"]


def test_the_fig3a_table_of_hand_made_model_tests(tmp_path):
    (experiment,) = registry.get("fig3a").build("point", trials=2, trajectories=[1, 3])
    results = tmp_path / "results"
    names = domains.get("point").state_names
    for point in experiment.points:
        t, n, gp = (point.settings["seed"], point.settings["trajectories"],
                    point.settings["model"] == "gp")
        if gp and (n == 3 or t == 1):
            continue  # the gp's N = 3 tests and its trial 1 have not run
        base = {"x": 4.0 + 2 * t, "x_dot": 0.5, "y": 2.0 + 2 * t, "y_dot": 0.25}
        base = {k: v * (2 if gp else 1) for k, v in base.items()}
        em = None if gp else [8, 12][t]
        result = dict(format=ModelErrorTask.FORMAT,
                      version=ModelErrorTask.VERSION, settings=point.settings,
                      state_names=list(names), n_train=20 * n, fit_seconds=1.0,
                      em_iterations=em, em_iterations_per_output=None,
                      em_converged=None if em is None else True,
                      rollout={k: v / n for k, v in base.items()},
                      rollout_observed=base, one_step=base)
        if n == 3:  # recorded by model_test; older results are regenerated from the seed
            result["no_change_rollout"] = {"x": 100.0, "x_dot": 1.0, "y": 300.0, "y_dot": 1.0}
        sweeps.write_results(sweeps.results_folder(results, point), {
            ModelErrorTask.FILE: json.dumps(result).encode()})
    written = experiment.kind.summarise(experiment, results)
    assert [p.name for p in written] == ["fig3a-point.csv", "fig3a-point.png"]
    with open(results / "fig3a-point.csv") as f:
        rows = {(r["model"], r["N"]): r for r in csv.DictReader(f)}
    row = rows[("het", "3")]
    # horizontal MSE per trial: mean(x, y) / 3 = (3 + 2t) / 3 -> 1 and 5/3: mean 4/3, SE 1/3
    assert float(row["horizontal_mse_mean"]) == pytest.approx(4 / 3)
    assert float(row["horizontal_mse_se"]) == pytest.approx(1 / 3, rel=1e-6)
    assert float(row["horizontal_mse_median"]) == pytest.approx(4 / 3)
    assert float(row["rollout_mse_x_dot_mean"]) == pytest.approx(0.5 / 3)
    assert float(row["em_iterations_mean"]) == 10.0 and float(row["em_iterations_max"]) == 12
    assert float(row["em_under_10_share"]) == 0.5
    assert rows[("gp", "1")]["em_iterations_mean"] == ""
    # the no-change reference: each trial's test trajectory (regenerated from its seed) against
    # its true start, x and y averaged; the same for every N and model
    stay = []
    for t in (0, 1):
        log = random_policy_data(domains.get("point"), 1, seed=t, horizon=20, stream=1)
        stay.append(np.mean((log.true_next[:, [0, 2]] - log.true_states[0, [0, 2]]) ** 2))
    reference = (np.mean(stay), abs(stay[0] - stay[1]) / 2)  # SE of two values: |a - b| / 2
    het_1, het_3, gp_1 = rows[("het", "1")], rows[("het", "3")], rows[("gp", "1")]
    assert float(het_1["no_change_horizontal_mse_mean"]) == pytest.approx(reference[0])
    assert float(het_1["no_change_horizontal_mse_se"]) == pytest.approx(reference[1])
    assert float(gp_1["no_change_horizontal_mse_mean"]) == pytest.approx(stay[0])  # trial 0
    assert gp_1["no_change_horizontal_mse_se"] == ""
    assert float(het_3["no_change_horizontal_mse_mean"]) == 200.0  # recorded: (100 + 300) / 2
    ref = f"{reference[0]:.3g} ± {reference[1]:.3g}"
    # Markdown: per N the reference (over the most trials: het's) and both models side by side
    # (het's EM 8 and 12: mean 10, max 12, 1 of 2 under 10; gp's errors twice het's, trial 0
    # only; no gp at N = 3), then each variable's rollout MSE (het N = 3: x (4 + 2t) / 3 ->
    # mean 5 / 3; gp N = 1: x 2 * 4)
    text = experiment.kind.markdown(experiment, results)
    assert f"| 1 | {ref} | 4 ± 1 | 4 | 6 | 6 | 10 (12) | 1 / 2 | 1.0 | 1.0 |" in text
    assert "| 3 | 200 ± 0 | 1.33 ± 0.333 | 1.33 | - | - | 10 (12) | 1 / 2 | 1.0 | - |" in text
    assert "| het | 3 | 2 | 1.7 | 0.17 | 1 | 0.083 |" in text
    assert "| gp | 1 | 1 | 8 | 1 | 4 | 0.5 |" in text


def test_fig4_draws_a_fig2_runs_policy_history(tmp_path):
    (experiment,) = registry.get("fig4").build("usv", updates=U, trajectories=[5])
    results = tmp_path / "results"
    (point,) = experiment.points
    make_run(sweeps.results_folder(results, point), "het", 0, [-900, -500, -300, -200, -100],
             [60, 40, 8, 9, 5], mse=1.0)
    written = experiment.kind.summarise(experiment, results)
    assert [p.name for p in written] == ["fig4-usv.csv", "fig4-usv.png"]
    with open(results / "fig4-usv.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["policy"] for r in rows][0] == "initial" and rows[-1]["update"] == str(U)
    assert [float(r["true_return"]) for r in rows][-1] == -100.0
    text = experiment.kind.markdown(experiment, results).splitlines()
    assert text[2].startswith("| initial | 0 | -900 |") and f"| {U} | -100 |" in text[-1]


# -- the model test (Sec. 3.2) --------------------------------------------------------------------


class ExactModel:
    """Predicts the test trajectory's true next state from the row its action identifies."""

    def __init__(self, log):
        self.log = log

    def predict(self, X):
        n = self.log.states.shape[1]
        rows = [int(np.flatnonzero(np.all(self.log.actions == x[n:], axis=1))[0]) for x in X]
        return self.log.true_next[rows] - X[:, :n], np.zeros((len(X), n))


def test_an_exact_model_rolls_out_the_true_trajectory():
    domain = domains.get("point")
    log = random_policy_data(domain, 1, seed=3, horizon=20, stream=1)
    spec = domain.make_env().action_spec()
    assert log.actions.shape == (20, 2)
    assert np.all(log.actions >= spec.minimum) and np.all(log.actions <= spec.maximum)
    errors = trajectory_errors(ExactModel(log), log)
    np.testing.assert_allclose(errors["rollout"], 0.0, atol=1e-20)
    np.testing.assert_allclose(errors["one_step"], 0.0, atol=1e-20)
    np.testing.assert_allclose(errors["rollout_observed"],
                               np.mean((log.next_states - log.true_next) ** 2, axis=0), atol=1e-20)
    assert errors["rollout_observed"][0] > 0.1  # x is observed through the USBL's noise


def test_the_no_change_reference_stays_at_the_true_start():
    log = random_policy_data(domains.get("auv"), 1, seed=2, horizon=20, stream=1)
    errors = no_change_errors("auv", seed=2, horizon=20)
    np.testing.assert_allclose(errors["rollout"],
                               np.mean((log.true_next - log.true_states[0]) ** 2, axis=0),
                               rtol=1e-12, atol=1e-300)
    assert errors["rollout"][0] > 0  # the vehicle moves, if only by centimetres


def test_training_sets_grow_by_trajectories_and_the_test_trajectory_is_apart():
    domain = domains.get("usv")
    two = random_policy_data(domain, 2, seed=5, horizon=20, stream=0)
    three = random_policy_data(domain, 3, seed=5, horizon=20, stream=0)
    test = random_policy_data(domain, 1, seed=5, horizon=20, stream=1)
    np.testing.assert_array_equal(three.states[:40], two.states)
    assert not np.allclose(test.states[0], three.states[[0, 20, 40]])


def test_random_policy_trajectories_follow_their_own_drawn_policy():
    # actions="policy" (the other reading of Sec. 3.2's "random policy"): episode i is the
    # policy of the domain's class with the i-th drawn parameters, acting on what it observes
    domain = domains.get("usv")
    params = random_policies(domain, 3, seed=4, stream=0)
    assert params.shape == (3, 16) and np.std(params) == pytest.approx(0.5, rel=0.5)
    log = random_policy_data(domain, 3, seed=4, horizon=20, stream=0, actions="policy")
    assert log.n_episodes == 3
    for i in range(3):
        rows = log.episode == i
        policy = domain.make_policy(params[i])
        np.testing.assert_allclose(log.actions[rows],
                                   [policy(state) for state in log.states[rows]])
    # the same starts as the uniform-action reading (one environment stream), other actions
    uniform = random_policy_data(domain, 3, seed=4, horizon=20, stream=0)
    np.testing.assert_array_equal(log.true_states[::20], uniform.true_states[::20])
    assert not np.allclose(log.actions, uniform.actions)
    with pytest.raises(ValueError, match="actions: expected one of"):
        random_policy_data(domain, 1, seed=4, horizon=20, stream=0, actions="random")


def test_one_model_test_point_records_its_em_iterations(tmp_path):
    result = model_test("point", "het", 2, seed=0, horizon=20, max_iter=3, n_samples=10)
    assert 1 <= result["em_iterations"] <= 3 and result["n_train"] == 40
    assert set(result["rollout"]) == set(domains.get("point").state_names)
    assert all(v is None or v >= 0 for v in result["rollout"].values())
    # the no-change reference on the same test trajectory, recorded with the result
    reference = no_change_errors("point", seed=0, horizon=20)["rollout"]
    assert list(result["no_change_rollout"].values()) == pytest.approx(reference.tolist())


@pytest.mark.slow
def test_all_quick_completes_on_a_pool(tmp_path):
    assert reproduce.main(["all", "--quick", "--workers", "2", "--no-progress", "--results",
                           str(tmp_path / "results"), "--work", str(tmp_path / "runs")]) == 0
    for name in ("fig2-point", "fig2-usv", "fig3a-point", "fig3a-usv", "fig3a-auv",
                 "fig3b-auv", "fig4-point", "fig4-usv"):
        assert (tmp_path / "results" / f"{name}-quick.csv").is_file()
        assert (tmp_path / "results" / f"{name}-quick.png").is_file()


# -- what an aggregate leaves out, it names (issue 26) -------------------------------------------


def test_an_aggregate_names_the_runs_it_leaves_out(tmp_path, capsys):
    results = tmp_path / "results"
    folder = results / "fig2-usv"
    for trial in range(4):
        make_run(folder / f"usv-het-n5-t{trial}", "het", trial,
                 [-900, -500, -300, -200, -100 * (trial + 1)], [50.0] * (U + 1), mse=1.0)
    metrics = folder / "usv-het-n5-t3" / "metrics.csv"
    metrics.write_bytes(metrics.read_bytes()[:-7])  # cut mid-row, as a full disk leaves it
    short = folder / "usv-het-n5-t2" / "metrics.csv"
    short.write_text("".join(short.read_text().splitlines(keepends=True)[:-1]))
    make_run(folder / "usv-het-n5-t99", "het", 99, [-900] * (U + 1), [50.0] * (U + 1), mse=1.0)
    (folder / "usv-het-n5-t1" / "config.json").unlink()
    args = ["fig2", "--domain", "usv", "--updates", str(U), "--trials", "4", "--trajectories",
            "5", "--models", "het", "--aggregate-only", "--results", str(results)]
    assert reproduce.main(args) == 0
    out = capsys.readouterr().out.splitlines()
    left = [line for line in out if " left out " in line]
    assert left[0] == "fig2-usv: left out fig2-usv/usv-het-n5-t1: no config.json"
    assert left[1] == ("fig2-usv: left out fig2-usv/usv-het-n5-t2: metrics.csv holds 3 "
                       "updates of the 4 asked")
    assert left[2].startswith(f"fig2-usv: left out fig2-usv/usv-het-n5-t3: {metrics}")
    assert left[3] == ("fig2-usv: left out fig2-usv/usv-het-n5-t99: not a run of the grid "
                       "tabulated")
    assert len(left) == 4 and any(line.startswith("fig2-usv: wrote ") for line in out)
    with open(results / "fig2-usv.csv") as f:
        assert [r["trials"] for r in csv.DictReader(f)] == ["1"]


def model_error_file(folder, point, diverged=None, **changes):
    """A model-error.json of `point` with chosen horizontal errors (no model test)."""
    names = domains.get(point.settings["domain"]).state_names
    errors = {v: 1.0 for v in names}
    result = dict(format=ModelErrorTask.FORMAT, version=ModelErrorTask.VERSION,
                  settings=point.settings, state_names=list(names), n_train=20,
                  fit_seconds=1.0, em_iterations=None, em_iterations_per_output=None,
                  em_converged=None, rollout=dict(errors, **(diverged or {})),
                  rollout_observed=errors, one_step=errors,
                  no_change_rollout={v: 5.0 for v in names})
    result.update(changes)
    for key in [k for k, v in changes.items() if v is KeyError]:
        del result[key]
    sweeps.write_results(folder, {ModelErrorTask.FILE: json.dumps(result).encode()})


def test_an_infinite_rollout_error_makes_an_infinite_mean(tmp_path):
    (experiment,) = registry.get("fig3a").build("point", trials=3, trajectories=[1],
                                                models=["gp"])
    results = tmp_path / "results"
    for point in experiment.points:  # trial 2's rollout diverged: x is stored as null
        model_error_file(sweeps.results_folder(results, point), point,
                         diverged={"x": None} if point.settings["seed"] == 2 else {})
    assert ModelErrorTask.summary(sweeps.results_folder(results, experiment.points[2])) == (
        "horizontal-position rollout MSE inf")
    experiment.kind.summarise(experiment, results)
    with open(results / "fig3a-point.csv") as f:
        (row,) = csv.DictReader(f)
    assert row["trials"] == "3"
    assert (row["horizontal_mse_mean"], row["horizontal_mse_se"]) == ("inf", "")
    assert row["horizontal_mse_median"] == "1"  # per trial 1, 1, inf
    assert (row["rollout_mse_x_mean"], row["rollout_mse_y_mean"]) == ("inf", "1")
    assert "| 1 | 5 ± 0 | inf | 1 |" in experiment.kind.markdown(experiment, results)


@pytest.mark.parametrize("changes, why", [
    (dict(version=2), "format 'hetpg.model-error' version 2 (this hetpg reads "
                      "'hetpg.model-error' version 1)"),
    (dict(rollout=None), "rollout: expected an object of a number >= 0 or null (infinite), "
                         "got None"),
    (dict(rollout=[1]), "rollout: expected an object of a number >= 0 or null (infinite), "
                        "got [1]"),
    (dict(rollout={}), "rollout: expected an object of a number >= 0 or null (infinite) with "
                       "keys ['x', 'x_dot', 'y', 'y_dot'], got {}"),
    (dict(one_step=KeyError), "one_step: missing (expected an object of a number >= 0 or "
                              "null (infinite))"),
    (dict(rollout={"x": "1"}), "rollout.x: expected a number >= 0 or null (infinite), got '1'"),
    (None, "not valid JSON (nested too deep)"),
])
def test_a_damaged_model_test_is_left_out_by_name(tmp_path, capsys, changes, why):
    (experiment,) = registry.get("fig3a").build("point", trials=2, trajectories=[1],
                                                models=["gp"])
    results = tmp_path / "results"
    good, bad = experiment.points
    model_error_file(sweeps.results_folder(results, good), good)
    folder = sweeps.results_folder(results, bad)
    path = folder / ModelErrorTask.FILE
    if changes is None:
        folder.mkdir(parents=True)
        path.write_text("[" * 100000 + "]" * 100000)
    else:
        model_error_file(folder, bad, **changes)
    assert reproduce.main(["fig3a", "--domain", "point", "--trials", "2", "--trajectories", "1",
                           "--models", "gp", "--aggregate-only", "--results",
                           str(results)]) == 0
    out = capsys.readouterr().out
    assert (f"fig3a-point: left out {bad.key}: not a model-test result: {path}: {why}\n"
            in out)
    with open(results / "fig3a-point.csv") as f:
        assert [r["trials"] for r in csv.DictReader(f)] == ["1"]


@pytest.mark.parametrize("name, text, message", [
    (sweeps.SWEEP_LOG, '{"sessions": 5}', "sessions: expected a list of an object, got 5"),
    (sweeps.SWEEP_LOG, '{"sessions": [{"wall_seconds": "abc", "finished": 1}]}',
     "sessions[0].wall_seconds: expected a finite number >= 0, got 'abc'"),
    (f"point-gp-n1-t0/{sweeps.RUN_INFO}", '{"machine": 5, "seconds": 1.0}',
     "machine: expected a string, got 5"),
    (f"point-gp-n1-t0/{sweeps.RUN_INFO}", "[" * 100000, "not valid JSON (nested too deep)"),
])
def test_a_damaged_sweep_record_fails_the_aggregate_in_one_line(tmp_path, capsys, name, text,
                                                               message):
    (experiment,) = registry.get("fig3a").build("point", trials=1, trajectories=[1],
                                                models=["gp"])
    results = tmp_path / "results"
    (point,) = experiment.points
    model_error_file(sweeps.results_folder(results, point), point)
    (results / "fig3a-point" / name).write_text(text)
    with pytest.raises(SystemExit) as exit_:
        reproduce.main(["fig3a", "--domain", "point", "--trials", "1", "--trajectories", "1",
                        "--models", "gp", "--aggregate-only", "--results", str(results)])
    assert exit_.value.code == 1
    err = capsys.readouterr().err
    assert err.endswith(f"{results / 'fig3a-point' / name}: {message}\n")
    assert err.count("\n") == 1 and "Traceback" not in err


def test_commit_also_commits_the_tables_and_the_session_log(tmp_path, monkeypatch):
    # --commit: one commit per finished run as it finishes, then one for the tables, the
    # figure and sweep.json's final record, so the results folder is left clean; a second
    # --aggregate-only --commit has nothing new to commit and succeeds
    repo = tmp_path / "repo"
    repo.mkdir()
    for key in ("GIT_AUTHOR_NAME", "GIT_COMMITTER_NAME"):
        monkeypatch.setenv(key, "t")
    for key in ("GIT_AUTHOR_EMAIL", "GIT_COMMITTER_EMAIL"):
        monkeypatch.setenv(key, "t@example.com")
    subprocess.run(["git", "-C", str(repo), "init", "-q"], check=True)
    args = ["fig2", "--quick", "--domain", "usv", "--models", "het", "--trials", "1",
            "--updates", "1", "--workers", "1", "--no-progress", "--commit",
            "--results", str(repo / "results"), "--work", str(tmp_path / "work")]
    assert reproduce.main(args) == 0
    git = lambda *a: subprocess.run(["git", "-C", str(repo), *a], capture_output=True,
                                    text=True, check=True).stdout
    log = git("log", "--format=%s").splitlines()
    assert log[0] == "results: fig2-usv-quick tables and figure"
    assert log[1].startswith("results: fig2-usv-quick/usv-het-n2-t0: final true return")
    assert sorted(git("show", "--name-only", "--format=", "HEAD").split()) == [
        "results/fig2-usv-quick-trials.csv", "results/fig2-usv-quick.csv",
        "results/fig2-usv-quick.png", "results/fig2-usv-quick/sweep.json"]
    assert git("status", "--porcelain", "--untracked-files=all") == ""
    assert reproduce.main([*args, "--aggregate-only"]) == 0
    assert len(git("log", "--format=%s").splitlines()) == len(log)
