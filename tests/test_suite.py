"""The suite, in the style of dm_control's suite_test.py: every registered task is checked."""

import tempfile
import unittest

import dm_env
import mujoco
import numpy as np
import pytest
from dm_env import test_utils

import envs
from envs import common

# Subprocesses run outside the checkout, so that they import the installed package (with its
# built plugin library), not the source folders a cwd of the checkout would put first.
OUTSIDE = tempfile.gettempdir()

TASKS = list(envs.ALL_TASKS)
MODULES = {"point": envs.point, "usv": envs.usv, "auv": envs.auv}


def test_all_tasks_lists_every_domain():
    assert sorted(TASKS) == [("auv", "navigate"), ("point", "navigate"), ("usv", "navigate")]


def test_benchmarking_lists_the_tasks_tagged_benchmarking():
    tagged = [
        (domain, task) for domain, module in MODULES.items()
        for task in module.SUITE.tagged("benchmarking")
    ]
    assert envs.BENCHMARKING == tuple(sorted(tagged))
    assert set(envs.BENCHMARKING) <= set(envs.ALL_TASKS)
    assert envs.BENCHMARKING  # every domain's navigate task is a benchmark


def test_unknown_names_list_the_known_ones():
    with pytest.raises(ValueError, match=r"domain_name.*'auv', 'point', 'usv'"):
        envs.load("submarine", "navigate")
    with pytest.raises(ValueError, match=r"task_name.*\['navigate'\]"):
        envs.load("usv", "dock")
    with pytest.raises(ValueError, match="start"):
        envs.load("usv", "navigate", task_kwargs={"start": "anywhere"})


@pytest.mark.parametrize("domain, task", TASKS)
@pytest.mark.parametrize("bad", [float("nan"), -1.0, 0, -float("inf"), "10", None, True])
@pytest.mark.parametrize("where", ["task_kwargs", "environment_kwargs"])
def test_a_time_limit_that_is_not_a_positive_number_is_refused(domain, task, bad, where):
    kwargs = {where: {"time_limit": bad}}
    with pytest.raises(ValueError, match=r"time_limit: expected a number of seconds > 0.*got"):
        envs.load(domain, task, **kwargs)


def test_an_infinite_time_limit_gives_an_endless_episode():
    env = envs.load("point", "navigate", task_kwargs={"random": 0, "time_limit": float("inf")})
    env.reset()
    steps = [env.step(np.zeros(2)) for _ in range(3 * envs.point.HORIZON)]
    assert all(s.step_type == dm_env.StepType.MID for s in steps)


@pytest.mark.parametrize("time_limit", [1, np.float32(2.0), 2.5])
def test_a_finite_time_limit_ends_the_episode_at_that_time(time_limit):
    env = envs.load("point", "navigate", task_kwargs={"random": 0, "time_limit": time_limit})
    env.reset()
    steps = 0
    while not env.step(np.zeros(2)).last():
        steps += 1
    # dm_control ends an episode at the first step whose count reaches time_limit / dt.
    assert steps + 1 == int(np.ceil(float(time_limit) / envs.point.CONTROL_TIMESTEP))


@pytest.mark.parametrize("bad", [-1, 2**32, 1.5, "0", [1, 2], True, np.random.default_rng(0)])
def test_a_bad_random_is_a_clear_error(bad):
    expected = r"random: expected None, an integer seed in \[0, 2\*\*32\) or a .*RandomState"
    with pytest.raises(ValueError, match=expected):
        envs.load("usv", "navigate", task_kwargs={"random": bad})


@pytest.mark.parametrize("random", [None, 0, np.int64(7), 2**32 - 1, np.random.RandomState(3)])
def test_every_documented_random_is_accepted(random):
    env = envs.load("usv", "navigate", task_kwargs={"random": random})
    assert isinstance(env.task.random, np.random.RandomState)
    env.reset()


def _episode(env, seed):
    """Observations, rewards and true states of one episode under seeded random actions."""
    spec = env.action_spec()
    rng = np.random.default_rng(seed)
    timestep = env.reset()
    observations, rewards, states = [timestep.observation], [], [env.physics.state()]
    while not timestep.last():
        timestep = env.step(rng.uniform(spec.minimum, spec.maximum))
        observations.append(timestep.observation)
        rewards.append(timestep.reward)
        states.append(env.physics.state())
    return observations, np.array(rewards), np.array(states)


def _make_mixin_case(domain, task):
    class Case(test_utils.EnvironmentTestMixin, unittest.TestCase):
        def make_object_under_test(self):
            return envs.load(domain, task, task_kwargs={"random": 0})

        def make_action_sequence(self):
            # Long enough to reach the end of the episode, so LAST is checked too.
            spec = self.environment.action_spec()
            rng = np.random.default_rng(0)
            for _ in range(MODULES[domain].HORIZON + 2):
                yield rng.uniform(spec.minimum, spec.maximum)

    Case.__name__ = Case.__qualname__ = f"TestDmEnvConformance_{domain}_{task}"
    return Case


for _domain, _task in TASKS:
    globals()[f"TestDmEnvConformance_{_domain}_{_task}"] = _make_mixin_case(_domain, _task)


@pytest.mark.parametrize("domain, task", TASKS)
def test_specs_match_step_outputs(domain, task):
    env = envs.load(domain, task, task_kwargs={"random": 1})
    observation_spec = env.observation_spec()
    observations, rewards, _ = _episode(env, seed=1)
    for observation in observations:
        assert list(observation) == list(observation_spec)
        for name, spec in observation_spec.items():
            spec.validate(observation[name])
            assert observation[name].dtype == np.float64
    assert np.all(np.isfinite(rewards)) and np.all(rewards <= 0)


@pytest.mark.parametrize("domain, task", TASKS)
def test_episode_length_is_the_papers_horizon(domain, task):
    module = MODULES[domain]
    env = envs.load(domain, task, task_kwargs={"random": 0})
    _, rewards, _ = _episode(env, seed=0)
    assert len(rewards) == module.HORIZON


@pytest.mark.parametrize("domain, task", TASKS)
@pytest.mark.parametrize("start", ["fixed", "uniform"])
def test_same_seed_same_episode_different_seed_differs(domain, task, start):
    def run(seed):
        env = envs.load(domain, task, task_kwargs={"random": seed, "start": start})
        return _episode(env, seed=5)

    a, b, c = run(3), run(3), run(4)
    for first, second in zip(a[0], b[0]):
        for name in first:
            np.testing.assert_array_equal(first[name], second[name])
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[2], b[2])
    # Another seed: other USBL noise (and, for uniform starts, another start state).
    assert not np.allclose(a[0][0]["usbl"], c[0][0]["usbl"])
    if start == "uniform":
        assert not np.allclose(a[2][0], c[2][0])


@pytest.mark.parametrize("domain, task", TASKS)
def test_starts(domain, task):
    module = MODULES[domain]
    env = envs.load(domain, task, task_kwargs={"random": 0})
    env.reset()
    np.testing.assert_allclose(env.physics.state(), module.Navigate.START, atol=1e-12)
    low, high = (np.array(b) for b in module.Navigate.STATE_BOX)
    env = envs.load(domain, task, task_kwargs={"random": 0, "start": "uniform"})
    starts = np.array([(env.reset(), env.physics.state())[1] for _ in range(30)])
    assert np.all(starts >= low - 1e-9) and np.all(starts <= high + 1e-9)
    spread = starts.max(axis=0) - starts.min(axis=0)
    varying = high > low
    assert np.all(spread[varying] > 0.3 * (high - low)[varying])


@pytest.mark.parametrize("domain, task", TASKS)
def test_reward_is_minus_tenth_squared_goal_distance(domain, task):
    env = envs.load(domain, task, task_kwargs={"random": 0})
    env.reset()
    spec = env.action_spec()
    timestep = env.step((spec.minimum + spec.maximum) / 2)
    goal = np.array(env.task.GOAL)
    error = env.physics.position() - goal
    assert timestep.reward == pytest.approx(-0.1 * error @ error, rel=1e-12)
    np.testing.assert_allclose(env.physics.goal_position()[: len(goal)], goal)


@pytest.mark.parametrize("domain, task", TASKS)
def test_the_task_places_the_goal_site(domain, task):
    """Navigate.GOAL is the one source: another GOAL moves the rendered goal and the reward."""
    module = MODULES[domain]
    goal = np.array([20.0, -30.0, 5.0])[: len(module.Navigate.GOAL)]

    class Elsewhere(module.Navigate):
        GOAL = tuple(goal)

    physics = module.Physics.from_xml_string(*module.get_model_and_assets())
    env = common.make_environment(physics, Elsewhere(random=0), 5.0, module.CONTROL_TIMESTEP, None)
    env.reset()
    site = env.physics.goal_position()
    np.testing.assert_array_equal(site[: len(goal)], goal)
    placeholder = env.physics.named.model.site_pos["goal"][len(goal):]
    np.testing.assert_array_equal(site[len(goal):], placeholder)
    timestep = env.step(np.zeros(env.action_spec().shape))
    error = env.physics.position() - goal
    assert timestep.reward == pytest.approx(-0.1 * error @ error, rel=1e-12)


@pytest.mark.parametrize("domain, task", TASKS)
def test_observations_do_not_share_memory_between_steps(domain, task):
    env = envs.load(domain, task, task_kwargs={"random": 0})
    first = env.reset().observation
    snapshot = {k: v.copy() for k, v in first.items()}
    second = env.step(env.action_spec().maximum).observation
    for name in first:
        assert not np.shares_memory(first[name], second[name])
        np.testing.assert_array_equal(first[name], snapshot[name])


@pytest.mark.parametrize("domain, task", TASKS)
def test_usbl_observation_is_noisy_true_position(domain, task):
    """The usbl observation scatters around the true transponder position, depth exact."""
    env = envs.load(domain, task, task_kwargs={"random": 0})
    errors = []
    for _ in range(40):
        observation = env.reset().observation
        errors.append(observation["usbl"] - env.physics.transponder_position())
    errors = np.array(errors)
    np.testing.assert_array_equal(errors[:, 2], 0.0)
    radius = np.hypot(*env.physics.transponder_position()[:2])
    sd = common.usbl_noise_sd(radius, *common.usbl_noise_parameters(env.physics))
    # 80 draws of N(0, sd^2): the sample sd lies in [0.6, 1.5] sd with probability > 1 - 1e-6.
    assert 0.6 * sd < errors[:, :2].std() < 1.5 * sd


@pytest.mark.parametrize("domain, task", TASKS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises(domain, task, bad):
    env = envs.load(domain, task, task_kwargs={"random": 0})
    env.reset()
    action = np.zeros(env.action_spec().shape)
    action[0] = bad
    with pytest.raises(ValueError, match="action"):
        env.step(action)


@pytest.mark.parametrize("domain, task", TASKS)
def test_out_of_range_actions_are_clipped(domain, task):
    def final_state(scale):
        env = envs.load(domain, task, task_kwargs={"random": 0})
        env.reset()
        for _ in range(3):
            env.step(env.action_spec().maximum * scale)
        return env.physics.state()

    np.testing.assert_array_equal(final_state(1.0), final_state(50.0))


@pytest.mark.parametrize("domain, task", TASKS)
def test_every_model_element_is_named(domain, task):
    model = envs.load(domain, task).physics.model
    for kind, count in [
        ("body", model.nbody), ("joint", model.njnt), ("geom", model.ngeom),
        ("site", model.nsite), ("actuator", model.nu), ("sensor", model.nsensor),
        ("camera", model.ncam), ("light", model.nlight),
    ]:
        first = 1 if kind == "body" else 0  # the world body is unnamed by definition
        for index in range(first, count):
            assert model.id2name(index, kind), f"{domain}: unnamed {kind} {index}"
    for name in ("beacon", "goal", "transponder"):
        assert model.name2id(name, "site") >= 0
    if domain == "auv":
        assert model.jnt_type[model.name2id("root", "joint")] == mujoco.mjtJoint.mjJNT_FREE
    else:
        assert model.jnt_type[model.name2id("x", "joint")] == mujoco.mjtJoint.mjJNT_SLIDE
        assert model.jnt_type[model.name2id("y", "joint")] == mujoco.mjtJoint.mjJNT_SLIDE
        assert model.jnt_type[model.name2id("yaw", "joint")] == mujoco.mjtJoint.mjJNT_HINGE


@pytest.mark.parametrize("domain, task", TASKS)
@pytest.mark.parametrize("camera", ["tracking", "overhead"])
def test_cameras_render_non_blank_frames(domain, task, camera):
    env = envs.load(domain, task, task_kwargs={"random": 0})
    env.reset()
    frame = env.physics.render(height=96, width=128, camera_id=camera)
    assert frame.shape == (96, 128, 3) and frame.dtype == np.uint8
    assert frame.std() > 5, "blank frame"
    # The robot moves, so the tracking view of the world changes.
    if camera == "tracking":
        for _ in range(5):
            env.step(env.action_spec().maximum)
        assert np.abs(env.physics.render(96, 128, camera_id=camera).astype(int) - frame).mean() > 0.5


def test_step_type_sequence():
    env = envs.load("point", "navigate", task_kwargs={"random": 0})
    assert env.reset().step_type == dm_env.StepType.FIRST
    steps = [env.step(np.zeros(2)) for _ in range(envs.point.HORIZON)]
    assert all(s.step_type == dm_env.StepType.MID for s in steps[:-1])
    assert steps[-1].step_type == dm_env.StepType.LAST
    assert steps[-1].discount == 1.0  # a time limit, not a terminal state


def test_plugin_library_loads_once_and_version_is_checked():
    from envs import _plugins

    assert _plugins.load() == _plugins.load()
    assert _plugins._version_string(mujoco.mj_version()) == mujoco.__version__


def test_state_box_spans_the_fixed_start_in_every_domain():
    for module in MODULES.values():
        low, high = module.Navigate.STATE_BOX
        assert len(low) == len(high) == len(module.Navigate.START)
        assert np.all(np.array(low) <= module.Navigate.START)
        assert np.all(np.array(module.Navigate.START) <= high)


def test_assets_are_shipped():
    assert "./common/materials.xml" in common.ASSETS
    assert (common.MODELS_DIR / "usv.xml").exists()


def test_plugin_built_for_another_mujoco_is_a_clear_error(monkeypatch):
    from envs import _plugins

    import re

    built = re.escape(mujoco.__version__)
    monkeypatch.setattr(_plugins, "_loaded_path", None)
    monkeypatch.setattr(_plugins.mujoco, "mj_version", lambda: 3017000)
    with pytest.raises(_plugins.PluginLibraryError,
                       match=rf"built against MuJoCo {built} but mujoco 3\.17\.0 is running"):
        _plugins.load()


def test_missing_plugin_library_is_a_clear_error(monkeypatch, tmp_path):
    from envs import _plugins

    monkeypatch.setattr(_plugins, "__file__", str(tmp_path / "_plugins.py"))
    with pytest.raises(_plugins.PluginLibraryError, match="not built.*pip install"):
        _plugins.library_path()


def test_import_sets_no_rendering_backend_and_stepping_needs_none():
    """Library modules change no process state: the entry point chooses MUJOCO_GL."""
    import os
    import subprocess
    import sys

    script = (
        "import os, envs\n"
        "assert 'MUJOCO_GL' not in os.environ, os.environ['MUJOCO_GL']\n"
        "env = envs.load('usv', 'navigate', task_kwargs={'random': 0})\n"
        "env.reset(); env.step([0.1])\n"
    )
    environ = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    result = subprocess.run([sys.executable, "-c", script], env=environ, capture_output=True,
                            cwd=OUTSIDE, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
