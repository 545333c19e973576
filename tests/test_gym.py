"""The suite through Gymnasium (envs/gym.py): ids, spaces, seeding, the env checker."""

import numpy as np
import pytest

gymnasium = pytest.importorskip(
    "gymnasium", reason="the gym extra is not installed (pip install 'hetpg[gym]')"
)
pytest.importorskip("shimmy", reason="the gym extra is not installed (pip install 'hetpg[gym]')")

import envs  # noqa: E402
from envs import gym as hetpg_gym  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402

IDS = {
    ("point", "navigate"): "hetpg/Point-Navigate-v0",
    ("usv", "navigate"): "hetpg/USV-Navigate-v0",
    ("auv", "navigate"): "hetpg/AUV-Navigate-v0",
}
MODULES = {"point": envs.point, "usv": envs.usv, "auv": envs.auv}

# The checker's advice for unbounded observations and unnormalised actions: the suite keeps the
# paper's units.
pytestmark = pytest.mark.filterwarnings(
    "ignore:.*(is probably too (low|high)|using a symmetric and normalized space):UserWarning"
)


def test_every_suite_task_has_its_id():
    assert hetpg_gym.ENV_IDS == IDS
    assert set(hetpg_gym.ENV_IDS) == set(envs.ALL_TASKS)
    for env_id in IDS.values():
        assert env_id in gymnasium.registry


def _episode(env, seed, action_seed=0):
    """Observations (flattened), rewards and step flags of one episode under seeded actions."""
    env.action_space.seed(action_seed)
    observation, _ = env.reset(seed=seed)
    observations, rewards, flags = [observation], [], []
    while True:
        observation, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        observations.append(observation)
        rewards.append(reward)
        flags.append((terminated, truncated))
        if terminated or truncated:
            return observations, np.array(rewards), flags


@pytest.mark.parametrize("task, env_id", IDS.items())
def test_make_reset_step_and_the_env_checker(task, env_id):
    domain, _ = task
    env = gymnasium.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    observations, rewards, flags = _episode(env, seed=0)
    horizon = MODULES[domain].HORIZON
    assert len(rewards) == horizon
    # A time limit: the last step is truncated, never terminated.
    assert flags == [(False, False)] * (horizon - 1) + [(False, True)]
    assert np.all(np.isfinite(rewards)) and np.all(rewards <= 0)
    for observation in observations:
        assert env.observation_space.contains(observation)
    env.close()


@pytest.mark.parametrize("env_id", IDS.values())
def test_same_seed_same_episode_and_the_suites_episode(env_id):
    a, b, c = (_episode(gymnasium.make(env_id), seed) for seed in (5, 5, 6))
    for first, second in zip(a[0], b[0]):
        for name in first:
            np.testing.assert_array_equal(first[name], second[name])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.allclose(a[0][0]["usbl"], c[0][0]["usbl"])
    # reset(seed=s) starts the episode that envs.load(..., random=s) starts.
    domain = next(d for (d, _), i in IDS.items() if i == env_id)
    suite_first = envs.load(domain, "navigate", task_kwargs={"random": 5}).reset().observation
    for name, value in suite_first.items():
        np.testing.assert_array_equal(a[0][0][name], value)


def test_task_kwargs_and_rendering_pass_through():
    env = gymnasium.make(
        "hetpg/USV-Navigate-v0",
        task_kwargs={"start": "uniform"},
        render_mode="rgb_array",
        render_kwargs={"height": 48, "width": 64, "camera_id": "tracking"},
    )
    starts = [env.reset(seed=seed)[0]["heading"] for seed in (0, 1)]
    assert not np.allclose(*starts)  # uniform starts: the heading varies
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 5
    env.close()


def test_an_unknown_render_mode_names_render_mode_and_the_modes():
    with pytest.raises(ValueError, match=r"render_mode='bogus'.*'rgb_array'.*'depth_array'"):
        gymnasium.make("hetpg/USV-Navigate-v0", render_mode="bogus")
    with pytest.raises(ValueError, match=r"render_mode=3 "):
        hetpg_gym.make("point", "navigate", render_mode=3)


@pytest.mark.parametrize("unwrap", [False, True])
def test_a_step_after_the_episode_ended_raises_until_reset(unwrap):
    env = gymnasium.make("hetpg/Point-Navigate-v0")
    env = env.unwrapped if unwrap else env
    _, _, flags = _episode(env, seed=0)
    assert flags[-1] == (False, True)
    # Stepping on would silently start a new episode (dm_control resets on the step after the
    # last); Gymnasium leaves that step undefined, so it is refused, as a step before reset is.
    with pytest.raises(gymnasium.error.ResetNeeded, match=r"env\.step\(\).*truncated.*reset"):
        env.step(env.action_space.sample())
    with pytest.raises(gymnasium.error.ResetNeeded):
        env.step(env.action_space.sample())
    # reset() starts the next episode, the one the same seed starts on a fresh environment.
    again = env.reset(seed=0)[0]
    first = gymnasium.make("hetpg/Point-Navigate-v0").reset(seed=0)[0]
    for name in first:
        np.testing.assert_array_equal(again[name], first[name])
    assert env.step(env.action_space.sample())[3] is False
    env.close()


def test_a_step_before_the_first_reset_raises_on_the_unwrapped_env_too():
    env = gymnasium.make("hetpg/Point-Navigate-v0").unwrapped
    with pytest.raises(gymnasium.error.ResetNeeded, match=r"before.*reset"):
        env.step(env.action_space.sample())


def test_autoreset_still_starts_the_next_episode():
    env = gymnasium.wrappers.Autoreset(gymnasium.make("hetpg/Point-Navigate-v0"))
    _episode(env, seed=0)
    _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    # Gymnasium's autoreset step: the first observation of the next episode, reward 0.
    assert (reward, terminated, truncated) == (0.0, False, False)
    env.close()
