"""The HPG loop end to end: improvement, resumption, run-directory checks, the script's CLI."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from hetpg import runs
from hetpg.data import Transitions
from hetpg.checks import SettingError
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
    # A run from before step_rule, line_search, verify and explore existed; their behaviour
    # then was capped, no line search, no verification, no exploration.
    forget_settings(tmp_path / "old", ("step_rule", "line_search", "verify", "explore",
                                       "momentum"))
    resumed = runs.Run.resume(tmp_path / "old")
    cfg = resumed.trainer.config
    assert (cfg.step_rule, cfg.line_search, cfg.verify, cfg.explore, cfg.momentum) == (
        "capped", 0, False, 0.0, 0.0)  # not usv's defaults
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
    for name in ("point", "usv", "auv"):
        config = Config(domain=name).resolved()
        assert (config.rollout, config.particles) == ("mean", 1), name
    assert Config(domain="point", rollout="sample").resolved().particles == 10
    assert Config(domain="usv", rollout="sample", particles=3).resolved().particles == 3


def test_momentum_is_the_trust_rules_and_checked():
    assert Config(domain="point").resolved().momentum == 0.5
    # the paper's Eq. 5 has no direction to average: no --momentum 0 needed beside it
    assert Config(domain="point", step_rule="capped").resolved().momentum == 0.0
    for bad in (1.0, -0.1, float("nan")):
        with pytest.raises(SettingError, match="^momentum: expected"):
            Config(domain="usv", momentum=bad).resolved()
    with pytest.raises(SettingError, match="^momentum: expected 0 unless step_rule is 'trust'"):
        Config(domain="usv", step_rule="capped", momentum=0.5).resolved()


def test_every_domains_default_step_is_the_trust_rule(monkeypatch):
    from hetpg import pg

    for name in ("point", "usv", "auv"):
        config = Config(domain=name).resolved()
        assert (config.step_rule, config.line_search) == ("trust", 4), name
    config = Config(domain="usv", trajectories=3, updates=1, seed=0, n_samples=20, max_iter=3)
    trainer = Trainer(config)
    calls, real = [], pg.trust_region_step

    def spy(*args):
        decision = real(*args)
        calls.append((args[4], args[5], args[6], decision))
        return decision

    monkeypatch.setattr(pg, "trust_region_step", spy)
    theta = trainer.policy.params
    row, _ = trainer.step()
    # update 0 of the Robbins-Monro schedule: the radius is the full max_step, 4 lengths tried;
    # the policy moved by the decision's step, which the metrics row records
    [(radius, max_radius, k, decision)] = calls
    assert (radius, max_radius, k) == (trainer.config.max_step, trainer.config.max_step, 4)
    np.testing.assert_array_equal(trainer.policy.params, theta + decision.step)
    assert row["step_norm"] == pytest.approx(np.linalg.norm(decision.step))
    assert (row["step_accepted"], row["trust_radius"]) == (decision.accepted, decision.radius)
    lengths = trainer.config.max_step * 0.5 ** np.arange(4)
    assert (np.isclose(row["step_norm"], lengths, rtol=1e-9).any() if decision.accepted
            else row["step_norm"] == 0)


def test_verified_steps_never_lose_on_the_verification_episode():
    # --verify: a step the model accepted is taken only if the new policy's return on the
    # verification episode (fixed start, fixed noise) is no lower; recomputed here from the
    # policy history with a fresh trainer, so the cached value cannot hide a wrong comparison.
    config = Config(domain="usv", trajectories=2, updates=6, seed=3, n_samples=10, max_iter=2,
                    verify=True)
    trainer = Trainer(config)
    judge = Trainer(config)
    history, rows = [trainer.policy.params], []
    for _ in range(6):
        row, _ = trainer.step()
        rows.append(row)
        history.append(trainer.policy.params)
    outcomes = {row["step_verified"] for row in rows}
    assert outcomes <= {-1, 0, 1} and 1 in outcomes and 0 in outcomes, outcomes
    for before, after, row, previous in zip(history, history[1:], rows, [None] + rows):
        if row["step_verified"] == 1:
            assert judge.verification_return(after) >= judge.verification_return(before)
            assert row["verified_return"] == judge.verification_return(after)
        else:  # refused by the model or the true episode: the policy is kept
            np.testing.assert_array_equal(after, before)
        if row["step_verified"] == 0:  # refuted: half the radius this update tried
            tried = config.resolved().max_step if previous is None else previous["trust_radius"]
            assert row["trust_radius"] == pytest.approx(max(
                0.5 * min(tried, row["beta"] / config.resolved().beta
                          * config.resolved().max_step), 1e-3 * config.resolved().max_step))
    with pytest.raises(Exception, match="verify"):
        Config(domain="usv", step_rule="normalized", verify=True).resolved()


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
