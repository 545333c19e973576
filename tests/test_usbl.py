"""The hetpg.usbl sensor plugin: its noise is what it claims, its stream is reproducible.

Statistical checks use exact sampling distributions of Gaussian samples. Each check is made at
confidence 1 - 1e-6 (two-sided), so with about a hundred of them the whole file fails by chance
with probability about 1e-4 (the seeds are fixed, so it passes or fails the same every run); the
sample sizes make a 10 % error in sigma fail, which a test shows on a plugin configured 10 % off.
"""

import copy
import re

import mujoco
import numpy as np
import pytest
from scipy import stats

import envs
from envs import common
from envs._plugins import USBL_PLUGIN

FAILURE_PROBABILITY = 1e-6
MODULES = {"point": envs.point, "usv": envs.usv, "auv": envs.auv}
SAMPLES = 4000

XML = """
<mujoco>
  <extension><plugin plugin="{plugin}"/></extension>
  <worldbody>
    <site name="beacon" pos="{beacon}"/>
    <body name="vehicle" mocap="true" pos="0 0 0">
      <site name="transponder"/>
      <geom name="hull" size=".1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <sensor>
    <plugin name="usbl" plugin="{plugin}" objtype="{objtype}" objname="{objname}">{config}</plugin>
  </sensor>
</mujoco>
"""


def make_model(config=None, objtype="site", objname="transponder", beacon="0 0 0"):
    config = "".join(f'<config key="{k}" value="{v}"/>' for k, v in (config or {}).items())
    return mujoco.MjModel.from_xml_string(
        XML.format(
            plugin=USBL_PLUGIN, config=config, objtype=objtype, objname=objname, beacon=beacon
        )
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


def noise_check_failures(noise, expected_sd):
    """The checks that reject `noise` (n, 2) as i.i.d. N(0, expected_sd^2) pairs; [] if none does.

    Each check has false-rejection probability FAILURE_PROBABILITY under the hypothesis.
    """
    n = len(noise)
    z = stats.norm.ppf(1 - FAILURE_PROBABILITY / 2)
    failures = []
    for axis in range(2):
        values = noise[:, axis]
        # (n - 1) s^2 / sigma^2 ~ chi2(n - 1).
        statistic = (n - 1) * values.var(ddof=1) / expected_sd**2
        low = stats.chi2.ppf(FAILURE_PROBABILITY / 2, n - 1)
        high = stats.chi2.ppf(1 - FAILURE_PROBABILITY / 2, n - 1)
        if not low < statistic < high:
            sd = values.std(ddof=1)
            failures.append(f"sd of axis {axis}: {sd:.4g}, expected {expected_sd:.4g}")
        # Unbiased: sqrt(n) mean / sigma ~ N(0, 1).
        if not abs(values.mean()) < z * expected_sd / np.sqrt(n):
            failures.append(f"mean of axis {axis}: {values.mean():.4g}")
    # Gaussian, and the two axes independent.
    if not stats.kstest(noise.ravel() / expected_sd, "norm").pvalue > FAILURE_PROBABILITY:
        failures.append("not Gaussian")
    correlation = np.corrcoef(noise[:, 0], noise[:, 1])[0, 1]
    # Fisher z of a zero correlation is N(0, 1 / (n - 3)).
    if not abs(np.arctanh(correlation)) * np.sqrt(n - 3) < z:
        failures.append(f"axes correlated: {correlation:.4g}")
    return failures


def planar_noise(model, radius, n=SAMPLES, angle=0.7, depth=-12.5):
    """(readings (n, 3), noise (n, 2)) with the transponder at `radius` from the beacon."""
    data = mujoco.MjData(model)
    position = np.array([radius * np.cos(angle), radius * np.sin(angle), depth])
    readings = sample(model, data, position, n)
    return readings, readings[:, :2] - position[:2]


@pytest.mark.parametrize("radius", [0.0, 40.0, 100.0, 160.0])
@pytest.mark.parametrize("alpha_a, alpha_x", [(1.0, 1e-4), (0.3, 5e-5)])
def test_noise_matches_sigma_of_r(radius, alpha_a, alpha_x):
    model = make_model({"alpha_a": alpha_a, "alpha_x": alpha_x, "seed": 7})
    readings, noise = planar_noise(model, radius)
    # Depth is exact, bit for bit.
    np.testing.assert_array_equal(readings[:, 2], -12.5)
    assert noise_check_failures(noise, sigma(radius, alpha_a, alpha_x)) == []


@pytest.mark.parametrize("alpha_a", [1.1, 0.9])
@pytest.mark.parametrize("radius", [0.0, 100.0])
def test_a_sensor_ten_percent_off_sigma_is_rejected(alpha_a, radius):
    """The check above has teeth: a plugin whose sigma is 10 % off fails it."""
    model = make_model({"alpha_a": alpha_a, "alpha_x": 1e-4, "seed": 7})
    _, noise = planar_noise(model, radius)
    failures = noise_check_failures(noise, sigma(radius, 1.0, 1e-4))
    assert any(failure.startswith("sd of axis") for failure in failures), failures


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
        ({"max_range": 0}, "site", "transponder", "max_range.*> 0"),
        ({"max_range": -5}, "site", "transponder", "max_range.*> 0"),
        ({"max_range": "inf"}, "site", "transponder", "max_range"),
        ({"max_range": "far"}, "site", "transponder", "max_range"),
    ],
)
def test_bad_config_is_a_clear_error(config, objtype, objname, message):
    with pytest.raises(ValueError, match=message):
        make_model(config, objtype=objtype, objname=objname)


# The largest |standard normal| the plugin's Box-Muller can draw: its u1 is at least 2^-53.
LARGEST_NORMAL = np.sqrt(-2 * np.log(2.0**-53))
LN_DBL_MAX = np.log(np.finfo(np.float64).max)
DEFAULT_MAX_RANGE = 2000.0


def largest_alpha_x(alpha_a, max_range):
    """The largest alpha_x whose sigma(max_range) * LARGEST_NORMAL is a finite double."""
    exponent = LN_DBL_MAX if alpha_a == 0 else min(
        LN_DBL_MAX, LN_DBL_MAX - np.log(LARGEST_NORMAL) - np.log(alpha_a)
    )
    return exponent / max_range**2


@pytest.mark.parametrize(
    "config, max_range",
    [
        # The case: sigma(40 sqrt 2) = exp(3200) is inf, the reading +-inf.
        ({"alpha_x": 1}, DEFAULT_MAX_RANGE),
        # 0 * exp(3200) is NaN.
        ({"alpha_a": 0, "alpha_x": 1}, DEFAULT_MAX_RANGE),
        ({"alpha_a": 1e-6, "alpha_x": 1.0001 * largest_alpha_x(1e-6, DEFAULT_MAX_RANGE)},
         DEFAULT_MAX_RANGE),
        ({"alpha_x": 1.0001 * largest_alpha_x(1.0, DEFAULT_MAX_RANGE)}, DEFAULT_MAX_RANGE),
        ({"alpha_x": 1e-4, "max_range": 3000}, 3000.0),
        ({"alpha_x": 1, "max_range": 27}, 27.0),
    ],
)
def test_noise_that_overflows_within_max_range_is_refused(config, max_range):
    alpha_a = float(config.get("alpha_a", PAPER_ALPHA_A))
    bound = largest_alpha_x(alpha_a, max_range)
    expected = (
        rf"overflows within max_range = {max_range:g} m.*valid: alpha_x <= {bound:.6g} 1/m\^2"
    )
    with pytest.raises(ValueError, match=expected):
        make_model(config)


@pytest.mark.parametrize(
    "alpha_a, max_range",
    [(1.0, DEFAULT_MAX_RANGE), (0.0, DEFAULT_MAX_RANGE), (3.0, 26.0), (1e-6, 40.0)],
)
def test_noise_just_inside_the_bound_is_accepted_and_finite_at_max_range(alpha_a, max_range):
    alpha_x = 0.9999 * largest_alpha_x(alpha_a, max_range)
    model = make_model({"alpha_a": alpha_a, "alpha_x": alpha_x, "max_range": max_range})
    readings, noise = planar_noise(model, max_range, n=200)
    assert np.all(np.isfinite(readings))
    if alpha_a > 0:  # the noise really is that large: sd within a factor 2 of sigma(max_range)
        # Scaled first: the squares of noise near DBL_MAX overflow.
        assert 0.5 < np.std(noise / sigma(max_range, alpha_a, alpha_x)) < 2


def test_paper_noise_is_accepted_up_to_the_default_max_range():
    assert PAPER_ALPHA_X <= largest_alpha_x(PAPER_ALPHA_A, DEFAULT_MAX_RANGE)
    readings, _ = planar_noise(make_model(), DEFAULT_MAX_RANGE, n=50)
    assert np.all(np.isfinite(readings))


@pytest.mark.parametrize("domain", ["point", "usv", "auv"])
def test_no_vehicle_leaves_the_default_max_range_in_an_episode(domain):
    """The default max_range covers the sensor's use: full action from a corner of the start box."""
    env = envs.load(domain, "navigate", task_kwargs={"random": 0})
    _, instance = common.usbl_instance(env.physics)
    max_range = float(common.plugin_config(env.physics, instance)["max_range"])
    assert max_range == DEFAULT_MAX_RANGE
    spec = env.action_spec()
    farthest = 0.0
    for corner in env.task.STATE_BOX:
        for action in (spec.minimum, spec.maximum):
            env.reset()
            env.task.set_state(env.physics, np.array(corner, dtype=np.float64))
            for _ in range(MODULES[domain].HORIZON):
                timestep = env.step(action)
                farthest = max(farthest, np.hypot(*env.physics.transponder_position()[:2]))
                assert np.all(np.isfinite(timestep.observation["usbl"]))
            assert timestep.last()
    assert 0 < farthest < max_range


def test_an_overflowing_domain_model_fails_to_compile_through_dm_control():
    xml, assets = envs.point.get_model_and_assets()
    bad = xml.replace('<config key="alpha_x" value="1e-4"/>', '<config key="alpha_x" value="1"/>')
    assert bad != xml
    with pytest.raises(ValueError, match=r"hetpg\.usbl: .*overflows within max_range"):
        envs.point.Physics.from_xml_string(bad, assets)


# Sec. 3.1's alpha_a, alpha_x: the plugin's defaults for an attribute the XML omits.
PAPER_ALPHA_A, PAPER_ALPHA_X = 1.0, 1e-4


@pytest.mark.parametrize(
    "config, expected",
    [
        ({"alpha_a": 2.5, "alpha_x": 1.5e-4, "seed": 5}, (2.5, 1.5e-4)),
        # Keys in another order than the plugin declares them.
        ({"beacon": "beacon", "seed": 5, "alpha_x": 1.5e-4, "alpha_a": 2.5}, (2.5, 1.5e-4)),
        # A missing or empty attribute takes the plugin's default.
        ({"seed": 5, "alpha_x": 1.5e-4}, (PAPER_ALPHA_A, 1.5e-4)),
        ({"alpha_x": 1.5e-4, "alpha_a": 2.5}, (2.5, 1.5e-4)),
        ({"alpha_a": 2.5, "alpha_x": ""}, (2.5, PAPER_ALPHA_X)),
        ({}, (PAPER_ALPHA_A, PAPER_ALPHA_X)),
    ],
)
def test_noise_parameters_are_the_ones_the_sensor_uses(config, expected):
    model = make_model(config)
    parameters = common.usbl_noise_parameters(model)
    assert parameters == pytest.approx(expected, rel=1e-15)
    # What the plugin really draws: its noise passes the sigma(r) check with these parameters.
    radius = 60.0
    _, noise = planar_noise(model, radius)
    assert noise_check_failures(noise, common.usbl_noise_sd(radius, *parameters)) == []


def test_noise_parameters_of_every_domain_accept_a_physics_or_a_model():
    for domain in ("point", "usv", "auv"):
        physics = envs.load(domain, "navigate").physics
        assert common.usbl_noise_parameters(physics) == (PAPER_ALPHA_A, PAPER_ALPHA_X)
        assert common.usbl_noise_parameters(physics.model.ptr) == (PAPER_ALPHA_A, PAPER_ALPHA_X)
    with pytest.raises(TypeError, match="model"):
        common.usbl_noise_parameters("usv.xml")


def test_plugin_config_lists_every_declared_attribute_in_order():
    model = make_model({"seed": 9, "alpha_a": 2.5})
    _, instance = common.usbl_instance(model)
    assert common.plugin_config(model, instance) == {
        "alpha_a": "2.5", "alpha_x": "1e-4", "seed": "9", "beacon": "beacon", "max_range": "2000",
    }


def test_a_model_without_usbl_sensor_is_a_clear_error():
    model = mujoco.MjModel.from_xml_string(
        '<mujoco model="bare"><worldbody><site name="beacon"/></worldbody></mujoco>'
    )
    message = rf"model 'bare'.*one {re.escape(USBL_PLUGIN)} sensor, found 0"
    with pytest.raises(ValueError, match=message):
        common.usbl_noise_parameters(model)


def test_two_usbl_sensors_are_a_clear_error():
    twin = f'<plugin name="usbl_twin" plugin="{USBL_PLUGIN}" objtype="site" objname="transponder"/>'
    xml = XML.format(
        plugin=USBL_PLUGIN, config="", objtype="site", objname="transponder", beacon="0 0 0"
    ).replace("</sensor>", twin + "</sensor>")
    with pytest.raises(ValueError, match=r"found 2 \['usbl', 'usbl_twin'\]"):
        common.usbl_noise_parameters(mujoco.MjModel.from_xml_string(xml))


def test_a_value_python_cannot_read_is_a_clear_error():
    # strtod (the plugin) reads C hexadecimal floats; float() does not.
    model = make_model({"alpha_a": "0x1p+1"})
    with pytest.raises(ValueError, match=r"sensor 'usbl'.*'alpha_a' is not a number: '0x1p\+1'"):
        common.usbl_noise_parameters(model)


def test_noise_sd_is_vectorised():
    r = np.array([[0.0, 100.0], [50.0, 200.0]])
    sd = common.usbl_noise_sd(r, 2.5, 3e-4)
    assert sd.shape == (2, 2)
    np.testing.assert_allclose(sd, 2.5 * np.exp(3e-4 * r**2), rtol=1e-14)
    assert common.usbl_noise_sd(100.0, 1.0, 1e-4) == pytest.approx(np.e, rel=1e-15)
