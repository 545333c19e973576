"""The MuJoCo models against the paper's dynamics (Sec. 3.3-3.5), under random controls.

Each test drives an environment from its fixed start state (after ``reset``) with a control
sequence drawn from a seeded ``numpy.random.Generator``, uniform within the action spec, and
compares the trajectory with an independent numpy realisation of the paper's equations:

* point: the recursion x_dot' = x_dot + u_x must hold exactly (~1e-9), and the position must follow
  the documented x' = x + Delta x_dot + ACTION_POSITION_GAIN u_x, with the gain derived here from
  semi-implicit Euler over n substeps (n read from the physics timestep).
* usv: the paper's difference equations, exactly as printed (forward Euler, step-start heading).
  theta_dot is realised exactly at every control step; heading and position are integrated
  continuously within a step by MuJoCo, and the final-position gap, relative to the distance
  travelled, is what the issue's 2 % bound measures.
* auv: the paper's continuous body-frame ODE plus planar kinematics, integrated by
  ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-10) under piecewise-constant controls.

The measured errors are recorded beside each assertion. Sanity tests check that the same
comparison flags deliberately wrong models, so the 2 % bound can actually fail.
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

import envs
from envs import auv, point, usv

# The bound: final-position error / distance travelled.
RELATIVE_POSITION_TOLERANCE = 0.02


def _random_actions(spec, horizon, seed, hold=1):
    """Uniform actions within `spec`, each drawn value held for `hold` control steps."""
    rng = np.random.default_rng(seed)
    draws = -(-horizon // hold)
    values = rng.uniform(spec.minimum, spec.maximum, size=(draws,) + spec.shape)
    return np.repeat(values, hold, axis=0)[:horizon]


def _rollout(domain, actions, seed=0):
    """(env, true states (T + 1, dim), USV surge speeds (T,)) of `domain` under `actions`."""
    env = envs.load(domain, "navigate", task_kwargs={"random": seed})
    ts = env.reset()
    assert ts.first()
    states = [env.physics.state()]
    surge_speeds = []  # USV only: the body-frame forward speed after each step
    for action in actions:
        ts = env.step(action)
        states.append(env.physics.state())
        if domain == "usv":
            surge_speeds.append(env.physics.surge_speed())
    assert ts.last(), "the action sequence should span exactly the horizon"
    return env, np.array(states), np.array(surge_speeds)


def _path_length(positions):
    return float(np.sum(np.linalg.norm(np.diff(positions, axis=0), axis=1)))


# --------------------------------------------------------------------------------------------
# Point robot (Sec. 3.3)
# --------------------------------------------------------------------------------------------


def _point_position_gain(env):
    """The gain of u in x': Delta (n + 1) / (2 n), derived independently of envs/point.py.

    Semi-implicit Euler, n substeps of h = Delta / n under the constant acceleration a = u / Delta:
    the velocity after k substeps is x_dot + k h a and the position adds h times each updated
    velocity, x + n h x_dot + h^2 a n (n + 1) / 2 = x + Delta x_dot + Delta u (n + 1) / (2 n).
    """
    delta = point.CONTROL_TIMESTEP
    n = int(round(delta / env.physics.timestep()))
    assert n * env.physics.timestep() == pytest.approx(delta, abs=1e-12)
    return delta * (n + 1) / (2 * n)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_point_velocity_is_the_papers_recursion_and_position_gains_the_euler_term(seed):
    env = envs.load("point", "navigate", task_kwargs={"random": seed})
    spec = env.action_spec()
    actions = _random_actions(spec, point.HORIZON, seed)

    gain = _point_position_gain(env)
    assert gain == pytest.approx(0.2625, abs=1e-15)
    assert point.ACTION_POSITION_GAIN == pytest.approx(gain, abs=1e-15)

    _, states, _ = _rollout("point", actions, seed)
    np.testing.assert_allclose(states[0], point.Navigate.START, atol=0)
    delta = point.CONTROL_TIMESTEP
    expected = states[0].copy()
    for t, (ux, uy) in enumerate(actions):
        x, vx, y, vy = expected
        expected = np.array([
            x + delta * vx + gain * ux, vx + ux,
            y + delta * vy + gain * uy, vy + uy,
        ])
        actual = states[t + 1]
        # Velocities: the paper's recursion, exactly (measured ~1e-13).
        np.testing.assert_allclose(actual[[1, 3]], expected[[1, 3]], rtol=0, atol=1e-9)
        # Positions: the documented update (measured ~1e-13).
        np.testing.assert_allclose(actual[[0, 2]], expected[[0, 2]], rtol=0, atol=1e-9)
        # The paper's forward-Euler position is recovered by removing the gain term.
        paper_x = states[t][0] + delta * states[t][1]
        assert actual[0] - gain * ux == pytest.approx(paper_x, abs=1e-9)


def test_point_comparison_detects_the_paper_forward_euler_position():
    """Sanity: dropping the documented 0.2625 u term is caught at 1e-9 (it is metres)."""
    env = envs.load("point", "navigate", task_kwargs={"random": 0})
    actions = _random_actions(env.action_spec(), point.HORIZON, 0)
    _, states, _ = _rollout("point", actions, 0)
    paper = states[0][0] + point.CONTROL_TIMESTEP * states[0][1]
    assert abs(states[1][0] - paper) > 1e-3


# --------------------------------------------------------------------------------------------
# USV (Sec. 3.4)
# --------------------------------------------------------------------------------------------


def _usv_paper(start, actions, speed=usv.SPEED, lag=usv.CONTROL_TIMESTEP / usv.LAG_TAU):
    """The paper's difference equations, as printed; `lag` is its Delta / tau."""
    delta = usv.CONTROL_TIMESTEP
    state = np.array(start, dtype=np.float64)
    states = [state]
    for (omega,) in actions:
        x, y, theta, theta_dot = state
        state = np.array([
            x + delta * speed * np.cos(theta),
            y + delta * speed * np.sin(theta),
            theta + delta * theta_dot,
            theta_dot + lag * (omega - theta_dot),
        ])
        states.append(state)
    return np.array(states)


def _usv_relative_error(states, paper):
    return np.linalg.norm(states[-1, :2] - paper[-1, :2]) / _path_length(states[:, :2])


def test_usv_yaw_rate_loses_one_sixth_of_its_error_per_step():
    """The paper's lag, Delta / tau = 0.5 / 3: a held omega is approached as 1 - (5/6)^k."""
    omega = 0.8 * usv.MAX_YAW_RATE
    actions = np.full((usv.HORIZON, 1), omega)
    _, states, _ = _rollout("usv", actions)
    steps = np.arange(usv.HORIZON + 1)
    expected = omega * (1.0 - (5.0 / 6.0) ** steps)
    np.testing.assert_allclose(states[:, 3], expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_usv_matches_paper_difference_equations(seed):
    """Measured over T = 40 steps (100 m path), actions resampled every step:
    final-position error / path length 0.59 % (seed 0), 0.26 % (seed 1), 0.11 % (seed 2);
    theta_dot error <= 4e-14 rad/s; surge speed within [4.9994, 5.0000] m/s."""
    env = envs.load("usv", "navigate", task_kwargs={"random": seed})
    actions = _random_actions(env.action_spec(), usv.HORIZON, seed)
    _, states, speeds = _rollout("usv", actions, seed)

    # Fixed start: heading 0 (east), no yaw rate, surge speed V.
    np.testing.assert_allclose(states[0], usv.Navigate.START, atol=0)
    paper = _usv_paper(states[0], actions)

    # theta_dot: the lag is realised exactly at every control step.
    np.testing.assert_allclose(states[:, 3], paper[:, 3], rtol=0, atol=1e-6)

    # Positions: continuous vs. Euler heading integration, within the 2 %.
    relative = _usv_relative_error(states, paper)
    assert relative < RELATIVE_POSITION_TOLERANCE, f"relative error {relative:.3%}"

    # Surge speed stays at V = 5 m/s: band +-0.05 m/s (1 %); measured deviation <= 6e-4 m/s.
    assert np.all(np.abs(speeds - usv.SPEED) < 0.05), (speeds.min(), speeds.max())
    # The path length agrees with V * Delta * T to the same band.
    assert _path_length(states[:, :2]) == pytest.approx(
        usv.SPEED * usv.CONTROL_TIMESTEP * usv.HORIZON, rel=0.01
    )


def test_usv_sustained_turn_heading_lag_exceeds_the_bound():
    """Known discrepancy, measured: under a sustained full-rate turn (omega = +15 deg/s for all 40
    steps) the final-position gap is 3.7 % of the path, above the issue's 2 %, which holds for
    rapidly varying controls only (random actions held 5-40 steps measured 0.25-4.1 %).

    Cause: MuJoCo integrates theta_dot within each step, the paper adds Delta theta_dot_t. With
    the rate error e_t = omega - theta_dot_t shrinking by 5/6 per step (close to exponentially
    within it), each step's heading gap is about Delta e_t (1 - 1 / (6 ln 1.2)); summed over the
    geometric series (6 e_0) the paper's heading ends ~0.0675 rad behind (measured 0.0687), a
    rotation of the rest of the path. theta_dot itself stays exact."""
    actions = np.full((usv.HORIZON, 1), usv.MAX_YAW_RATE)
    _, states, speeds = _rollout("usv", actions)
    paper = _usv_paper(states[0], actions)
    np.testing.assert_allclose(states[:, 3], paper[:, 3], rtol=0, atol=1e-6)
    delta = usv.CONTROL_TIMESTEP
    predicted_gap = delta * usv.MAX_YAW_RATE * 6.0 * (1.0 - 1.0 / (6.0 * np.log(1.2)))
    assert states[-1, 2] - paper[-1, 2] == pytest.approx(predicted_gap, rel=0.05)
    relative = _usv_relative_error(states, paper)
    assert 0.02 < relative < 0.06, f"relative error {relative:.3%}"
    # Surge speed in the tightest turn: measured >= 4.9923 m/s, inside the +-0.05 m/s band.
    assert np.all(np.abs(speeds - usv.SPEED) < 0.05), (speeds.min(), speeds.max())


@pytest.mark.parametrize("seed", [0, 1])
def test_usv_comparison_detects_a_wrong_speed(seed):
    """Sanity: the paper's equations with V = 4.5 m/s differ by ~10 % (> 2 %)."""
    env = envs.load("usv", "navigate", task_kwargs={"random": seed})
    actions = _random_actions(env.action_spec(), usv.HORIZON, seed)
    _, states, _ = _rollout("usv", actions, seed)
    wrong = _usv_paper(states[0], actions, speed=4.5)
    assert _usv_relative_error(states, wrong) > RELATIVE_POSITION_TOLERANCE


def test_usv_comparison_detects_a_wrong_lag():
    """Sanity: Delta / tau = 1/3 instead of 1/6 breaks the theta_dot check by far more than 1e-6."""
    env = envs.load("usv", "navigate", task_kwargs={"random": 0})
    actions = _random_actions(env.action_spec(), usv.HORIZON, 0)
    _, states, _ = _rollout("usv", actions, 0)
    wrong = _usv_paper(states[0], actions, lag=1.0 / 3.0)
    assert np.max(np.abs(states[:, 3] - wrong[:, 3])) > 1e-3


# --------------------------------------------------------------------------------------------
# AUV (Sec. 3.5)
# --------------------------------------------------------------------------------------------


def _auv_rhs(_, s, action, c):
    """(x, y, z, psi, u, v, w, r)' under the paper's body-frame ODE; roll = pitch = 0."""
    _, _, _, psi, u, v, w, r = s
    u_f, u_v, u_d = action
    return [
        u * np.cos(psi) - v * np.sin(psi),
        u * np.sin(psi) + v * np.cos(psi),
        w,
        r,
        c["a1"] * v * r + c["a2"] * u + c["a3"] * u * abs(u) + u_f,
        c["b1"] * u * r + c["b2"] * v + c["b3"] * v * abs(v),
        c["c1"] * w + c["c2"] * w * abs(w) + u_v,
        c["d1"] * r + c["d2"] * r * abs(r) + u_d,
    ]


_AUV_REDUCED = [0, 1, 2, 5, 6, 7, 8, 11]  # (x, y, z, yaw, u, v, w, r) in the 12-d state


def _auv_reference(start, actions, coefficients=None):
    """RK45 (rtol 1e-10) through each control interval, controls held constant."""
    c = dict(auv.COEFFICIENTS if coefficients is None else coefficients)
    y = np.asarray(start, dtype=np.float64)[_AUV_REDUCED]
    out = [y]
    for action in actions:
        sol = solve_ivp(
            _auv_rhs, (0.0, auv.CONTROL_TIMESTEP), y, args=(action, c),
            method="RK45", rtol=1e-10, atol=1e-12,
        )
        assert sol.success
        y = sol.y[:, -1]
        out.append(y)
    return np.array(out)


def _auv_relative_error(states, reference):
    error = np.linalg.norm(states[-1, :3] - reference[-1, :3])
    return error / _path_length(states[:, :3])


# Wang and Clark's VideoRay Pro III coefficients in their own form (docs/notes/envs.md): added
# mass or inertia, linear and quadratic drag per axis; the paper's a..d are ratios of these.
_VIDEORAY = dict(
    surge=(1.94, -0.95, -6.04), sway=(6.05, -5.87, -30.73),
    heave=(3.95, -3.70, -26.36), yaw=(1.18e-2, -0.023, -0.45),
)


def _videoray_steady_state(u_f, u_v, u_d):
    """(u, v, w, r) at which the source's model is at rest under constant paper inputs."""
    (xm, xu, xuu), (ym, yv, yvv) = _VIDEORAY["surge"], _VIDEORAY["sway"]
    (zm, zw, zww), (nm, nr, nrr) = _VIDEORAY["heave"], _VIDEORAY["yaw"]

    def residual(nu):
        u, v, w, r = nu
        return [
            -ym * v * r + xu * u + xuu * u * abs(u) + xm * u_f,
            xm * u * r + yv * v + yvv * v * abs(v),
            zw * w + zww * w * abs(w) + zm * u_v,
            nr * r + nrr * r * abs(r) + nm * u_d,
        ]

    steady, _, converged, message = fsolve(residual, [0.3, 0.0, 0.3, 0.1], xtol=1e-14,
                                           full_output=True)
    assert converged == 1, message
    return steady


def test_auv_steady_turn_is_the_videoray_models():
    """Held inputs drive the simulated AUV to the source model's steady surge, sway, heave and
    yaw rate (all four coefficient rows, the couplings through the turn). The paper's a..d are
    those coefficients' ratios rounded to four digits: measured agreement 2.4e-4 (sway) or
    better; the terminal surge speed is 0.329 m/s."""
    action = (0.5, 1.0, 0.5)
    _, states, _ = _rollout("auv", np.tile(action, (auv.HORIZON, 1)))
    simulated = states[-1, [6, 7, 8, 11]]  # (u, v, w, r), 20 s in: time constants are <= 1 s
    np.testing.assert_allclose(simulated, _videoray_steady_state(*action), rtol=1e-3)


@pytest.mark.parametrize("seed, hold", [(0, 1), (1, 1), (2, 1), (0, 5)])
def test_auv_matches_paper_ode(seed, hold):
    """Measured over T = 100 steps (path 2.2-4.3 m; the vehicle is slow, terminal surge ~0.33 m/s):
    final-position error / path length 0.048 % (seed 0), 0.048 % (seed 1), 0.063 % (seed 2),
    0.079 % (seed 0, each action held 5 steps). Per-channel max error / max |value|: yaw <= 1.4 %,
    u <= 0.5 %, v <= 11 % (sway is tiny, ~5 mm/s), w <= 1 %, r <= 1.9 %: first-order Euler with
    h = 0.01 s against RK45. Roll, pitch, p and q are exactly 0."""
    env = envs.load("auv", "navigate", task_kwargs={"random": seed})
    actions = _random_actions(env.action_spec(), auv.HORIZON, seed, hold)
    _, states, _ = _rollout("auv", actions, seed)
    np.testing.assert_allclose(states[0], auv.Navigate.START, atol=0)
    reference = _auv_reference(states[0], actions)

    relative = _auv_relative_error(states, reference)
    assert relative < RELATIVE_POSITION_TOLERANCE, f"relative error {relative:.3%}"

    # Roll, pitch and their rates: not actuated, not excited.
    np.testing.assert_allclose(states[:, [3, 4, 9, 10]], 0.0, rtol=0, atol=1e-9)

    # Body velocities and heading at every control step; a sign error in a coupling term (b1)
    # flips the sway velocity and shows up here at ~200 %, even though it moves the path < 1 %.
    mujoco_channels = states[:, _AUV_REDUCED[3:]]
    reference_channels = reference[:, 3:]
    scale = np.max(np.abs(reference_channels), axis=0)
    relative_channels = np.max(np.abs(mujoco_channels - reference_channels), axis=0) / scale
    np.testing.assert_array_less(relative_channels, [0.05, 0.05, 0.25, 0.05, 0.05])


def test_auv_yaw_is_continuous_through_a_turn_past_west():
    """From yaw pi - 0.1 with the heading acceleration held at +0.5, the vehicle turns through
    +-pi (steady r ~ 0.093 rad/s): the observed and the true yaw follow the ODE's continuous yaw
    (measured error 1.8e-5 rad) instead of jumping to -pi, and the next episode starts at the
    start's yaw again."""
    env = envs.load("auv", "navigate", task_kwargs={"random": 0})
    env.reset()
    start = np.array(auv.Navigate.START)
    start[[5, 11]] = np.pi - 0.1, 0.09
    with env.physics.reset_context():
        env.task.set_state(env.physics, start)
    actions = np.tile([0.0, 0.0, 0.5], (20, 1))
    observed, true = [], []
    for action in actions:
        ts = env.step(action)
        observed.append(ts.observation["orientation"][2])
        true.append(env.physics.state()[5])
    reference = _auv_reference(start, actions)[1:, 3]
    assert reference[-1] > np.pi + 0.2  # the turn does pass through +-pi
    np.testing.assert_allclose(observed, reference, rtol=0, atol=1e-3)
    np.testing.assert_array_equal(observed, true)
    assert env.physics.copy().orientation()[2] == observed[-1]
    env.physics.reset()  # a bare reset forgets the turn: the quaternion's yaw again
    assert -np.pi <= env.physics.orientation()[2] < np.pi
    ts = env.reset()
    assert ts.observation["orientation"][2] == auv.Navigate.START[5]


@pytest.mark.parametrize(
    "name, change",
    [
        ("a2 sign flipped", dict(a2=+0.4897)),  # measured 85 % (seed 0), 5.3 % (seed 1)
        ("no quadratic heave drag", dict(c2=0.0)),  # measured 46 %, 14 %
        ("no quadratic surge drag", dict(a3=0.0)),  # measured 27 %, 6.8 %
    ],
)
@pytest.mark.parametrize("seed", [0, 1])
def test_auv_comparison_detects_a_wrong_model(name, change, seed):
    """Sanity: the same 2 % comparison rejects a wrong damping model.

    (Flipping a1 moves the path by < 0.2 % and is not detectable at these speeds: a1 v r is
    ~1e-3 m/s^2. Flipping b1 is caught by the sway check in test_auv_matches_paper_ode.)
    """
    env = envs.load("auv", "navigate", task_kwargs={"random": seed})
    actions = _random_actions(env.action_spec(), auv.HORIZON, seed)
    _, states, _ = _rollout("auv", actions, seed)
    wrong = _auv_reference(states[0], actions, {**auv.COEFFICIENTS, **change})
    assert _auv_relative_error(states, wrong) > RELATIVE_POSITION_TOLERANCE, name


def test_auv_comparison_detects_a_flipped_sway_coupling():
    env = envs.load("auv", "navigate", task_kwargs={"random": 0})
    actions = _random_actions(env.action_spec(), auv.HORIZON, 0)
    _, states, _ = _rollout("auv", actions, 0)
    wrong = _auv_reference(states[0], actions, {**auv.COEFFICIENTS, "b1": -auv.COEFFICIENTS["b1"]})
    sway_error = np.max(np.abs(states[:, 7] - wrong[:, 5])) / np.max(np.abs(wrong[:, 5]))
    assert sway_error > 0.25
