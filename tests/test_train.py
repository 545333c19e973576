"""The HPG loop end to end: improvement, resumption, run-directory checks, the script's CLI."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from hetpg import runs
from hetpg.data import Transitions
from hetpg.pg import Config, Trainer
from helpers import forget_settings

SCRIPT = pathlib.Path(__file__).resolve().parent.parent / "scripts" / "train.py"
TINY = dict(domain="point", trajectories=3, updates=3, seed=4, n_samples=20, max_iter=3)


def _without_times(rows):
    """Metrics rows without the wall-clock columns, which no rerun repeats."""
    return [{k: v for k, v in row.items() if not k.endswith("_time")} for row in rows]


def _finish(run):
    while not run.done:
        run.step()
    return run


def test_resumed_run_equals_uninterrupted(tmp_path):
    whole = _finish(runs.Run.create(tmp_path / "whole", Config(**TINY)))

    killed = runs.Run.create(tmp_path / "killed", Config(**TINY))
    killed.step()
    # An interrupted second update: its transitions were written, its checkpoint was not.
    row, transitions = killed.trainer.step()
    transitions.save(tmp_path / "killed" / "transitions" / "update-0002.npz")
    del killed
    resumed = _finish(runs.Run.resume(tmp_path / "killed"))

    assert _without_times(resumed.rows) == _without_times(whole.rows)
    np.testing.assert_array_equal(resumed.trainer.policy.params, whole.trainer.policy.params)
    np.testing.assert_array_equal(runs.read_policy_history(tmp_path / "killed"),
                                  runs.read_policy_history(tmp_path / "whole"))
    for update in (1, 2, 3):
        a = Transitions.load(runs.transition_file(tmp_path / "killed", update))
        b = Transitions.load(runs.transition_file(tmp_path / "whole", update))
        np.testing.assert_array_equal(a.states, b.states)
        np.testing.assert_array_equal(a.next_states, b.next_states)
    killed_metrics = runs.read_metrics(tmp_path / "killed")
    whole_metrics = runs.read_metrics(tmp_path / "whole")
    for column in whole_metrics:
        if not column.endswith("_time"):
            np.testing.assert_array_equal(killed_metrics[column], whole_metrics[column])


def test_runs_written_before_new_settings_resume_with_their_old_behaviour(tmp_path):
    run = runs.Run.create(tmp_path / "old", Config(**{**TINY, "domain": "usv", "updates": 2}))
    run.step()
    run.close()
    # A run from before step_rule, line_search and explore existed; their behaviour then was
    # capped, no line search, no exploration.
    forget_settings(tmp_path / "old", ("step_rule", "line_search", "explore"))
    resumed = runs.Run.resume(tmp_path / "old")
    cfg = resumed.trainer.config
    assert (cfg.step_rule, cfg.line_search, cfg.explore) == ("capped", 0, 0.0)  # not usv's defaults
    _finish(resumed)


def test_run_directory_contents(tmp_path):
    run = _finish(runs.Run.create(tmp_path / "run", Config(**TINY)))
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["domain"] == "point" and config["trajectories"] == 3
    metrics = runs.read_metrics(tmp_path / "run")
    np.testing.assert_array_equal(metrics["update"], [0, 1, 2, 3])
    for column in ("true_return", "model_return", "grad_norm", "fit_time", "em_iterations",
                   "model_mse", "mse_x", "mse_y_dot"):
        assert column in metrics
    assert np.all(np.isfinite(metrics["true_return"]))
    log = Transitions.load(runs.transition_file(tmp_path / "run", 3))
    assert len(log) == 3 * 20 and log.n_episodes == 3
    policy = runs.read_policy(tmp_path / "run")
    np.testing.assert_array_equal(policy.params, run.trainer.policy.params)


def test_bad_run_directories_are_refused(tmp_path):
    with pytest.raises(runs.RunDirectoryError, match="not a hetpg run directory"):
        runs.Run.resume(tmp_path)
    with pytest.raises(runs.RunDirectoryError, match="nope does not exist"):
        runs.Run.resume(tmp_path / "nope")
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "notes.txt").write_text("hello")
    with pytest.raises(runs.RunDirectoryError, match="not empty"):
        runs.Run.create(tmp_path / "junk", Config(**TINY))
    runs.Run.create(tmp_path / "run", Config(**TINY))
    with pytest.raises(runs.RunDirectoryError, match="already holds a run"):
        runs.Run.create(tmp_path / "run", Config(**TINY))
    with pytest.raises(runs.RunDirectoryError, match="--model gp contradicts"):
        runs.Run.resume(tmp_path / "run", {"model": "gp"})
    (tmp_path / "run" / "config.json").write_text(json.dumps({**TINY, "seed": 5}))
    with pytest.raises(runs.RunDirectoryError, match="does not match the checkpoint"):
        runs.Run.resume(tmp_path / "run")
    (tmp_path / "run" / "config.json").write_text("{not json")
    with pytest.raises(runs.RunDirectoryError, match="not a valid run config"):
        runs.Run.resume(tmp_path / "run")


def test_config_validation_names_the_setting():
    with pytest.raises(ValueError, match="trajectories"):
        Config(domain="point", trajectories=0).resolved()
    with pytest.raises(ValueError, match="model"):
        Config(domain="point", model="mlp").resolved()
    with pytest.raises(ValueError, match="domain"):
        Config(domain="boat").resolved()
    with pytest.raises(ValueError, match="particles"):
        Config(domain="point", rollout="mean", particles=4).resolved()


def test_script_rejects_bad_arguments_and_bad_directories(tmp_path):
    def train(*args):
        return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True,
                              text=True, timeout=120)

    result = train("--out", str(tmp_path / "a"), "--trajectories", "0")
    assert result.returncode == 2 and "--trajectories" in result.stderr
    result = train("--out", str(tmp_path / "a"), "--domain", "boat")
    assert result.returncode == 2 and "invalid choice" in result.stderr
    result = train("--out", str(tmp_path), "--resume")
    assert result.returncode == 2 and "not a hetpg run directory" in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.slow
def test_short_point_training_improves_the_true_return(tmp_path):
    """Fixed seed 0, het model, N = 10, 15 updates: the true return improves on the initial one.

    With the point defaults (sample rollouts, 10 particles, exploration 0.2; data starts from
    the [0, 60]^2, +-10 m/s box of envs/point.py). Measured: -6275 initially, -4005..-4502 over
    the last five updates (mean -4313; the bound is -5773). Seed 1 under the same defaults:
    -6280 -> -2686 at update 200.
    """
    config = Config(domain="point", trajectories=10, updates=15, seed=0)
    run = _finish(runs.Run.create(tmp_path / "run", config))
    returns = np.array([row["true_return"] for row in run.rows])
    assert returns[-5:].mean() > returns[0] + 0.08 * abs(returns[0])


def test_trainer_uses_the_domain_defaults():
    trainer = Trainer(Config(domain="usv"))
    assert trainer.config.horizon == 40 and trainer.config.trajectories == 10
    assert trainer.policy.n_params == 16


def test_rollout_defaults_per_domain():
    point = Config(domain="point").resolved()
    assert (point.rollout, point.particles) == ("sample", 10)
    explicit = Config(domain="point", rollout="mean").resolved()
    assert (explicit.rollout, explicit.particles) == ("mean", 1)
    usv = Config(domain="usv").resolved()
    assert (usv.rollout, usv.particles) == ("mean", 1)
    assert Config(domain="usv", rollout="sample").resolved().particles == 10


def test_usv_default_step_is_normalized_and_line_searched(monkeypatch):
    from hetpg import pg

    config = Config(domain="usv", trajectories=3, updates=1, seed=0, n_samples=20, max_iter=3)
    trainer = Trainer(config)
    assert (trainer.config.step_rule, trainer.config.line_search) == ("normalized", 4)
    searched, real = [], pg.line_search

    def spy(evaluate, theta, step, k):
        searched.append((np.linalg.norm(step), k))
        return real(evaluate, theta, step, k)

    monkeypatch.setattr(pg, "line_search", spy)
    theta = trainer.policy.params
    row, _ = trainer.step()
    # update 0 of the Robbins-Monro schedule: a normalized step of the full max_step went into
    # the line search with k = 4, which kept it or a halving of it.
    assert searched == [(pytest.approx(trainer.config.max_step), 4)]
    lengths = trainer.config.max_step * 0.5 ** np.arange(4)
    change = np.linalg.norm(trainer.policy.params - theta)
    assert np.isclose(change, lengths, rtol=1e-9).any() and change == pytest.approx(row["step_norm"])


def test_exploration_noise_has_the_stated_sd_and_stays_in_bounds():
    import envs
    from hetpg import domains
    from hetpg.data import collect

    domain = domains.get("point")
    policy = domain.make_policy()
    env = envs.load("point", "navigate", task_kwargs={"random": 0, "start": "uniform"})

    def noise_free(log):
        return policy.apply(policy.params[None], log.states[None])[0]

    # sd 0.1 * 10 = 1 per action. Rows whose noise-free action is within 4 of 0 are 6 sd from
    # the bounds (+-10), so clipping touches them with probability < 2e-9 each: their noise is
    # Gaussian. Over >= 700 values the sample sd lies within 15 % of 1 with probability
    # > 1 - 1e-6 (sd of s / sigma is 1 / sqrt(2 * 700) = 0.027: 15 % is 5.6 sd).
    log = collect(env, domain, policy, 20, explore=0.1, rng=np.random.default_rng(0))
    base = noise_free(log)
    inside = np.all(np.abs(base) < 4.0, axis=1)
    values = (log.actions - base)[inside].ravel()
    assert values.size >= 700
    assert abs(values.std() - 1.0) < 0.15 and abs(values.mean()) < 5 / np.sqrt(values.size)
    # sd 3 * 10 = 30: most actions saturate, and every one stays within the spec.
    wild = collect(env, domain, policy, 2, explore=3.0, rng=np.random.default_rng(1))
    assert np.all(np.abs(wild.actions) <= 10.0) and np.mean(np.abs(wild.actions) == 10.0) > 0.5
    quiet = collect(env, domain, policy, 2)
    np.testing.assert_allclose(quiet.actions, noise_free(quiet))
    with pytest.raises(ValueError, match="rng"):
        collect(env, domain, policy, 1, explore=0.1)
    with pytest.raises(ValueError, match="explore"):
        Config(domain="point", explore=-0.1).resolved()
