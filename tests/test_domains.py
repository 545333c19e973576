"""The one-owner pieces: domain facts read from the task, typed defaults, the episode loop,
the process settings and validation before anything is written."""

import dataclasses
import json
import subprocess
import sys
import tempfile

import numpy as np
import pytest

from hetpg import checks, domains, runs, runtime
from hetpg.data import collect, episode
from hetpg.pg import Config, setting_default
from hetpg.commands import train
from helpers import forget_settings

# Subprocesses run outside the checkout, so that they import the installed package (with its
# built plugin library), not the source folders a cwd of the checkout would put first.
OUTSIDE = tempfile.gettempdir()


@pytest.mark.parametrize("name", domains.NAMES)
def test_goal_and_start_are_the_tasks(name):
    domain = domains.get(name)
    env = domain.make_env("fixed", 0)
    env.reset()
    # The environment's own reward is zero exactly at the domain's goal position, and the start
    # the environment resets to is the domain's start state.
    np.testing.assert_array_equal(domain.true_state(env.physics.state()), domain.start_state)
    # The goal the learner rewards is where the simulated goal site stands.
    goal = domain.goal_state[list(domain.position_index)]
    np.testing.assert_array_equal(env.physics.goal_position()[:goal.size], goal)
    assert domain.reward(domain.goal_state[None])[0] == 0.0


@pytest.mark.parametrize("name", domains.NAMES)
def test_policies_act_relative_to_the_tasks_goal(name):
    """At the goal state every linear or tile feature is zero, so the action is zero."""
    domain = domains.get(name)
    policy = domain.make_policy()
    np.testing.assert_array_equal(policy(domain.goal_state), np.zeros(policy.n_actions))
    assert np.any(policy(domain.start_state + 1.0) != 0.0)


@pytest.mark.parametrize("name", domains.NAMES)
def test_make_env_runs_episodes_of_the_given_horizon(name):
    domain = domains.get(name)
    for horizon in (1, 3, 7, domain.horizon):
        env = domain.make_env("uniform", 1, horizon)
        steps = [action for _, action in episode(env, domain, domain.make_policy())]
        assert steps[0] is None and len(steps) == horizon + 1


def test_collect_equals_a_hand_written_loop():
    domain = domains.get("usv")
    policy = domain.make_policy()
    log = collect(domain.make_env("uniform", 3), domain, policy, 2)
    env = domain.make_env("uniform", 3)
    states, rewards = [], []
    for _ in range(2):
        timestep = env.reset()
        while not timestep.last():
            state = domain.observe(timestep.observation)
            timestep = env.step(policy(state))
            states.append(state)
            rewards.append(timestep.reward)
    np.testing.assert_array_equal(log.states, np.array(states))
    np.testing.assert_array_equal(log.rewards, np.array(rewards))
    np.testing.assert_array_equal(log.episode, np.repeat([0, 1], domain.horizon))


def test_defaults_are_typed_config_fields():
    config_fields = {f.name for f in dataclasses.fields(Config)}
    for name in domains.NAMES:
        defaults = domains.get(name).defaults
        assert isinstance(defaults, domains.Defaults)
        for field in dataclasses.fields(defaults):
            assert field.name in config_fields or field.name == "sample_particles"
    with pytest.raises(TypeError):
        domains.Defaults(trajectories=1, updates=1, beta=1.0, max_step=1.0, dtheta=1.0,
                         step_rules="capped")  # a mistyped setting is refused, not ignored


def test_resolved_config_takes_each_domains_defaults():
    for name in domains.NAMES:
        domain = domains.get(name)
        config = Config(domain=name).resolved()
        for field in dataclasses.fields(domain.defaults):
            if field.name != "sample_particles":
                assert getattr(config, field.name) == getattr(domain.defaults, field.name)
        assert config.horizon == domain.horizon


def test_changing_a_default_does_not_change_how_an_old_run_resumes(tmp_path, monkeypatch):
    run = runs.Run.create(tmp_path / "old", Config(domain="usv", trajectories=2, updates=1,
                                                   n_samples=10, max_iter=2))
    run.close()
    # A run written before schedule_decay existed ran with the then-fixed decay of 50 ...
    forget_settings(tmp_path / "old", ("schedule_decay",))
    # ... and keeps it, whatever today's default is.
    usv = domains.get("usv")
    changed = dataclasses.replace(usv, defaults=dataclasses.replace(usv.defaults,
                                                                    schedule_decay=7.0))
    monkeypatch.setitem(domains.DOMAINS, "usv", changed)
    assert Config(domain="usv").resolved().schedule_decay == 7.0
    assert runs.Run.resume(tmp_path / "old").trainer.config.schedule_decay == 50.0


def test_help_shows_the_defaults_that_are_used():
    text = train.parser().format_help()
    flat = " ".join(text.split())
    for name in ("max_iter", "explore", "trajectories", "horizon"):
        per_domain = ", ".join(f"{d} {getattr(domains.get(d).defaults, name, None)}"
                               if name != "horizon" else f"{d} {domains.get(d).horizon}"
                               for d in domains.NAMES)
        assert f"(default: {per_domain})" in flat, name
    assert setting_default("tol") == "0.0001" and "(default: 0.0001)" in flat


@pytest.mark.parametrize("settings, name", [
    (dict(target="relative"), "target"), (dict(h_optimize="never"), "h_optimize"),
    (dict(seed=-1), "seed"), (dict(seed=1.5), "seed"), (dict(beta="abc"), "beta"),
    (dict(accumulate="yes"), "accumulate"), (dict(gamma=1.5), "gamma"),
    (dict(explore=float("nan")), "explore"), (dict(line_search=True), "line_search"),
    (dict(h_optimize="every"), "search"),  # a carried search needs h_optimize "first"
])
def test_every_setting_is_checked_before_anything_is_written(tmp_path, settings, name):
    with pytest.raises(checks.SettingError, match=f"^{name}: expected") as error:
        runs.Run.create(tmp_path / "run", Config(domain="point", **settings))
    assert error.value.name == name
    assert not (tmp_path / "run").exists()


def test_command_line_errors_name_the_option(tmp_path):
    script = [sys.executable, "-m", "hetpg.commands.train", "--out", str(tmp_path / "r")]
    for args, option in ((["--seed", "-1"], "--seed"), (["--gamma", "2"], "--gamma"),
                         (["--explore", "nan"], "--explore")):
        result = subprocess.run(script + args, capture_output=True, cwd=OUTSIDE, text=True,
                                timeout=120)
        assert result.returncode == 2, result.stderr
        assert f"argument {option}: expected" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "r").exists()


def test_runtime_defaults_yield_to_the_users_settings():
    assert runtime.configure({}) == {"OPENBLAS_NUM_THREADS": "1", "MUJOCO_GL": "egl",
                                     "MPLBACKEND": "Agg"}
    with_display = runtime.configure({"DISPLAY": ":0"})
    assert "MUJOCO_GL" not in with_display  # a display: mujoco's own default (GLFW)
    mine = {"MUJOCO_GL": "osmesa", "OPENBLAS_NUM_THREADS": "2", "MPLBACKEND": "pdf"}
    assert runtime.configure(dict(mine)) == mine


def test_importing_the_library_changes_no_process_settings():
    code = ("import os, json; before = dict(os.environ); import envs, hetpg.pg, hetpg.plot, "
            "hetpg.render, hetpg.runs; changed = {k: os.environ.get(k) for k in "
            "set(os.environ) ^ set(before)}; import matplotlib; "
            "print(json.dumps([changed, matplotlib.get_backend()]))")
    env = {k: v for k, v in __import__("os").environ.items()
           if k not in ("MUJOCO_GL", "MPLBACKEND", "OPENBLAS_NUM_THREADS")}
    env["MUJOCO_GL"] = "egl"  # mujoco needs a backend that works here; no other setting is given
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, cwd=OUTSIDE,
                            text=True,
                            env=env, timeout=120)
    assert result.returncode == 0, result.stderr
    changed, _ = json.loads(result.stdout)
    assert changed == {}  # nothing set or removed by importing the library


def test_the_readme_snippet_runs_silently_without_a_display():
    """Without MUJOCO_GL or a display, pyGLFW's glfw.init() used to warn "X11: The DISPLAY
    environment variable is missing" on importing envs; now dm_control skips the GLFW that cannot
    start, as its order intends, and rendering falls through to a headless backend."""
    code = ("import os, glfw; before = dict(os.environ); import envs; "
            "env = envs.load('usv', 'navigate', task_kwargs={'random': 0}); ts = env.reset(); "
            "ts = env.step([0.1]); print(ts.observation['usbl'].shape, dict(os.environ) == before, "
            "glfw.ERROR_REPORTING, env.physics.render(16, 16).shape)")
    env = {k: v for k, v in __import__("os").environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, cwd=OUTSIDE,
                            text=True, env=env, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    assert result.stdout.split() == ["(3,)", "True", "warn", "(16,", "16,", "3)"]
