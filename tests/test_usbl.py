"""The hetpg.usbl sensor plugin: its noise is what it claims, its stream is reproducible.

Statistical checks use exact sampling distributions of Gaussian samples. Each check is made at
confidence 1 - 1e-6 (two-sided), so with about thirty of them the whole file fails by chance with
probability below 1e-4; the sample sizes make a 10 % error in sigma fail with certainty.
"""

import copy

import mujoco
import numpy as np
import pytest
from scipy import stats

import envs
from envs import common

FAILURE_PROBABILITY = 1e-6
SAMPLES = 4000

XML = """
<mujoco>
  <extension><plugin plugin="hetpg.usbl"/></extension>
  <worldbody>
    <site name="beacon" pos="{beacon}"/>
    <body name="vehicle" mocap="true" pos="0 0 0">
      <site name="transponder"/>
      <geom name="hull" size=".1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <sensor>
    <plugin name="usbl" plugin="hetpg.usbl" objtype="{objtype}" objname="{objname}">{config}</plugin>
  </sensor>
</mujoco>
"""


def make_model(config=None, objtype="site", objname="transponder", beacon="0 0 0"):
    config = "".join(f'<config key="{k}" value="{v}"/>' for k, v in (config or {}).items())
    return mujoco.MjModel.from_xml_string(
        XML.format(config=config, objtype=objtype, objname=objname, beacon=beacon)
    )


def sample(model, data, position, n):
    """n USBL readings (n, 3) with the transponder held at `position`."""
    data.mocap_pos[0] = position
    out = np.empty((n, 3))
    for i in range(n):
        mujoco.mj_forward(model, data)
        out[i] = data.sensordata
    return out


def sigma(r, alpha_a=1.0, alpha_x=1e-4):
    return alpha_a * np.exp(alpha_x * r**2)


@pytest.mark.parametrize("radius", [0.0, 40.0, 100.0, 160.0])
@pytest.mark.parametrize("alpha_a, alpha_x", [(1.0, 1e-4), (0.3, 5e-5)])
def test_noise_matches_sigma_of_r(radius, alpha_a, alpha_x):
    model = make_model({"alpha_a": alpha_a, "alpha_x": alpha_x, "seed": 7})
    data = mujoco.MjData(model)
    angle = 0.7
    position = np.array([radius * np.cos(angle), radius * np.sin(angle), -12.5])
    readings = sample(model, data, position, SAMPLES)
    expected_sd = sigma(radius, alpha_a, alpha_x)
    noise = readings[:, :2] - position[:2]

    # Depth is exact, bit for bit.
    np.testing.assert_array_equal(readings[:, 2], position[2])

    n = SAMPLES
    for axis in range(2):
        values = noise[:, axis]
        # (n - 1) s^2 / sigma^2 ~ chi2(n - 1).
        statistic = (n - 1) * values.var(ddof=1) / expected_sd**2
        low = stats.chi2.ppf(FAILURE_PROBABILITY / 2, n - 1)
        high = stats.chi2.ppf(1 - FAILURE_PROBABILITY / 2, n - 1)
        assert low < statistic < high, (axis, values.std(ddof=1), expected_sd)
        # Unbiased: sqrt(n) mean / sigma ~ N(0, 1).
        z = stats.norm.ppf(1 - FAILURE_PROBABILITY / 2)
        assert abs(values.mean()) < z * expected_sd / np.sqrt(n)
    # Gaussian, and the two axes independent.
    assert stats.kstest(noise.ravel() / expected_sd, "norm").pvalue > FAILURE_PROBABILITY
    correlation = np.corrcoef(noise[:, 0], noise[:, 1])[0, 1]
    # Fisher z of a zero correlation is N(0, 1 / (n - 3)).
    assert abs(np.arctanh(correlation)) * np.sqrt(n - 3) < stats.norm.ppf(1 - FAILURE_PROBABILITY / 2)


def test_ten_percent_sigma_error_would_fail():
    """The chi-square bound above rejects a noise 10 % off sigma: the test has teeth."""
    n = SAMPLES
    ratio_bound = np.sqrt(stats.chi2.ppf(1 - FAILURE_PROBABILITY / 2, n - 1) / (n - 1))
    assert ratio_bound < 1.1
    assert np.sqrt(stats.chi2.ppf(FAILURE_PROBABILITY / 2, n - 1) / (n - 1)) > 0.9


def test_relative_to_beacon_and_zero_noise():
    model = make_model({"alpha_a": 0}, beacon="3 -4 1")
    data = mujoco.MjData(model)
    readings = sample(model, data, [10.0, 20.0, -5.0], 3)
    np.testing.assert_allclose(readings, [[7.0, 24.0, -6.0]] * 3, atol=1e-12)


def test_same_seed_same_sequence_different_seed_differs():
    position = [30.0, -20.0, 0.0]
    runs = {}
    for seed in (1, 1, 2):
        model = make_model({"seed": seed})
        data = mujoco.MjData(model)
        runs.setdefault(seed, []).append(sample(model, data, position, 50))
    np.testing.assert_array_equal(runs[1][0], runs[1][1])
    assert not np.allclose(runs[1][0][:, :2], runs[2][0][:, :2])


def test_reset_reproduces_and_copy_continues():
    model = make_model({"seed": 3})
    data = mujoco.MjData(model)
    first = sample(model, data, [50.0, 50.0, 0.0], 20)
    mujoco.mj_resetData(model, data)
    np.testing.assert_array_equal(sample(model, data, [50.0, 50.0, 0.0], 20), first)

    twin = copy.copy(data)
    np.testing.assert_array_equal(
        sample(model, twin, [50.0, 50.0, 0.0], 10), sample(model, data, [50.0, 50.0, 0.0], 10)
    )


def test_readings_are_fresh_each_evaluation():
    model = make_model()
    data = mujoco.MjData(model)
    readings = sample(model, data, [20.0, 0.0, 0.0], 100)
    assert len(np.unique(readings[:, 0])) == 100


def test_task_reseeds_per_episode():
    env_a = envs.load("point", "navigate", task_kwargs={"random": 11})
    env_b = envs.load("point", "navigate", task_kwargs={"random": 11})
    first = [env_a.reset().observation["usbl"] for _ in range(3)]
    second = [env_b.reset().observation["usbl"] for _ in range(3)]
    np.testing.assert_array_equal(first, second)
    # Consecutive episodes from the same fixed start get different noise.
    assert not np.allclose(first[0][:2], first[1][:2])


def test_reseed_usbl_restarts_stream():
    env = envs.load("point", "navigate", task_kwargs={"random": 0})
    env.reset()
    physics = env.physics
    common.reseed_usbl(physics, 123)
    physics.forward()
    a = physics.usbl()
    common.reseed_usbl(physics, 123)
    physics.forward()
    np.testing.assert_array_equal(physics.usbl(), a)
    with pytest.raises(ValueError, match="seed"):
        common.reseed_usbl(physics, -1)


@pytest.mark.parametrize(
    "config, objtype, objname, message",
    [
        ({"alpha_a": -1}, "site", "transponder", "alpha_a"),
        ({"alpha_x": "abc"}, "site", "transponder", "alpha_x"),
        ({"alpha_x": "inf"}, "site", "transponder", "alpha_x"),
        ({"seed": 1.5}, "site", "transponder", "seed"),
        ({"seed": -3}, "site", "transponder", "seed"),
        ({"beacon": "nowhere"}, "site", "transponder", "beacon"),
        ({}, "body", "vehicle", "must be attached to a site"),
    ],
)
def test_bad_config_is_a_clear_error(config, objtype, objname, message):
    with pytest.raises(ValueError, match=message):
        make_model(config, objtype=objtype, objname=objname)
