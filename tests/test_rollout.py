"""Batched model rollouts and the central-difference gradient (Alg. 3) against independent truths."""

import numpy as np
import pytest

from envs import common
from hetpg import domains
from hetpg.gp import GP
from hetpg import pg
from hetpg.pg import (Config, averaged_direction, central_difference_gradient, learning_rate, line_search,
                      parameter_step, trust_region_step)
from hetpg.policy import LinearPolicy
from hetpg.rollout import rollout_returns, rollout_returns_loop


class LinearModel:
    """s' = A s + B a as a "delta" model: predict([s, a]) = ((A - I) s + B a, var)."""

    def __init__(self, A, B, var=0.0):
        self.A, self.B, self.var = A, B, var
        self.calls = 0

    def predict(self, X):
        self.calls += 1
        n = self.A.shape[0]
        s, a = X[:, :n], X[:, n:]
        mean = s @ (self.A - np.eye(n)).T + a @ self.B.T
        return mean, np.full_like(mean, self.var)


def _point_like():
    """The paper's point robot in the state (x, x_dot, y, y_dot), Delta = 0.5."""
    A = np.eye(4)
    A[0, 1] = A[2, 3] = 0.5
    B = np.zeros((4, 2))
    B[1, 0] = B[3, 1] = 1.0
    goal = np.array([100.0, 0.0, 100.0, 0.0])
    policy = LinearPolicy(goal, [0, 1, 2, 3], [-1e6, -1e6], [1e6, 1e6])
    return A, B, goal, policy


def _reward(goal):
    return lambda states: common.navigate_reward(states[..., [0, 2]], goal[[0, 2]])


def _analytic_return_and_gradient(A, B, K, goal, start, horizon):
    """Forward-mode derivative of eta = sum_t R(x_t) with x_{t+1} = A x_t + B K (x_t - g)."""
    n, m = B.shape
    x = start.copy()
    dx = np.zeros((n, m * n))  # d x / d vec(K), row-major K
    eta, grad = 0.0, np.zeros(m * n)
    select = np.zeros((2, n))
    select[0, 0] = select[1, 2] = 1.0
    for _ in range(horizon):
        error = x - goal
        # d(K e)/dvec(K) = kron(I_m, e^T) + K de
        da = np.kron(np.eye(m), error[None]) + K @ dx
        x = A @ x + B @ (K @ error)
        dx = A @ dx + B @ da
        position_error = select @ (x - goal)
        eta += -0.1 * position_error @ position_error
        grad += -0.2 * position_error @ (select @ dx)
    return eta, grad


def test_central_difference_matches_analytic_gradient_of_a_linear_quadratic_problem():
    A, B, goal, policy = _point_like()
    K = np.array([[-0.1, -0.4, 0.02, 0.0], [0.01, 0.0, -0.08, -0.5]])
    start = np.array([40.0, 0.0, 40.0, 0.0])
    model = LinearModel(A, B)
    horizon = 20

    def evaluate(batch):
        return rollout_returns(model, policy, batch, start[None], horizon, _reward(goal))

    grad = central_difference_gradient(evaluate, K.ravel(), 1e-4)
    eta, expected = _analytic_return_and_gradient(A, B, K, goal, start, horizon)
    np.testing.assert_allclose(evaluate(K.ravel()[None])[0], eta, rtol=1e-12)
    np.testing.assert_allclose(grad, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())
    # All 2d perturbed rollouts went through one batched predict per time step.
    assert model.calls == 2 * horizon


def test_central_difference_is_exact_for_a_quadratic():
    H = np.array([[2.0, 0.3], [0.3, 1.0]])
    b = np.array([1.0, -2.0])

    def evaluate(batch):
        return -0.5 * np.einsum("pi,ij,pj->p", batch, H, batch) + batch @ b

    theta = np.array([0.7, -0.2])
    np.testing.assert_allclose(central_difference_gradient(evaluate, theta, [0.5, 0.01]),
                               b - H @ theta, rtol=1e-12)
    with pytest.raises(ValueError, match="dtheta"):
        central_difference_gradient(evaluate, theta, 0.0)


def _fitted_gp(domain_name, seed=0):
    """A small GP fitted to random transitions of a smooth synthetic system."""
    domain = domains.get(domain_name)
    policy = domain.make_policy()
    rng = np.random.default_rng(seed)
    n = 60
    states = domain.goal_state + 40 * rng.standard_normal((n, domain.n_state))
    actions = rng.uniform(policy.low, policy.high, size=(n, policy.n_actions))
    X = np.hstack([states, actions])
    Y = 0.1 * np.tanh(X[:, : domain.n_state] / 50) + 0.05 * rng.standard_normal((n, domain.n_state))
    Y[:, 0] += actions[:, 0]
    return GP(optimizer=None).fit(X, Y), domain, policy


@pytest.mark.parametrize("name", ["point", "usv", "auv"])
@pytest.mark.parametrize("mode, particles", [("mean", 1), ("sample", 3)])
def test_batched_rollouts_equal_the_per_rollout_loop(name, mode, particles):
    model, domain, policy = _fitted_gp(name)
    rng = np.random.default_rng(1)
    params = policy.params + 0.01 * rng.standard_normal((4, policy.n_params))
    starts = np.vstack([domain.start_state, domain.start_state + 5.0])
    kwargs = dict(gamma=0.95, mode=mode, particles=particles)
    batched = rollout_returns(model, policy, params, starts, 6, domain.reward,
                              rng=np.random.default_rng(7), **kwargs)
    loop = rollout_returns_loop(model, policy, params, starts, 6, domain.reward,
                                rng=np.random.default_rng(7), **kwargs)
    np.testing.assert_allclose(batched, loop, rtol=1e-9)


def test_sample_mode_shares_random_numbers_across_parameter_vectors():
    A, B, goal, policy = _point_like()
    model = LinearModel(A, B, var=4.0)
    theta = np.zeros(policy.n_params)
    # Identical parameter vectors see identical noise: identical returns.
    eta = rollout_returns(model, policy, np.vstack([theta, theta]), goal[None] - 30, 10,
                          _reward(goal), mode="sample", particles=5,
                          rng=np.random.default_rng(0))
    assert eta[0] == eta[1]


def test_sample_mode_mean_converges_to_the_analytic_expectation():
    """With the identity dynamics and noise var v on x, E[R(x_T)] = -0.1 (e^2 + T v) exactly."""
    A = np.eye(4)
    B = np.zeros((4, 2))
    goal = np.array([100.0, 0.0, 100.0, 0.0])
    policy = LinearPolicy(goal, [0], [-1, -1], [1, 1], params=np.zeros(2))

    class NoisyIdentity(LinearModel):
        def predict(self, X):
            mean, var = super().predict(X)
            var[:, [1, 2, 3]] = 0.0
            return mean, var

    model = NoisyIdentity(A, B, var=2.0)
    start = np.array([[90.0, 0.0, 100.0, 0.0]])
    particles = 20000
    eta = rollout_returns(model, policy, policy.params[None], start, 3, _reward(goal),
                          mode="sample", particles=particles, rng=np.random.default_rng(3))
    expected = sum(-0.1 * (100.0 + 2.0 * t) for t in (1, 2, 3))
    # sd of one return = 0.1 * sd(sum_t (e + W_t)^2) < 12.2: 5 sd of the mean is < 0.45.
    assert abs(eta[0] - expected) < 0.45


class EscapingModel(LinearModel):
    """The point-like model, but it predicts +inf once |x| > 1e3 and, like our GPs, refuses
    non-finite inputs."""

    def predict(self, X):
        if not np.all(np.isfinite(X)):
            raise ValueError("Xs contains NaN or inf")
        mean, var = super().predict(X)
        mean[np.abs(X[:, 0]) > 1e3, 0] = np.inf
        return mean, var


@pytest.mark.parametrize("mode, particles", [("mean", 1), ("sample", 3)])
def test_a_rollout_the_model_sends_out_of_the_reals_is_nan_and_spares_the_others(mode, particles):
    """A vector whose rollouts leave the reals returns NaN (the learner's garbage), without an
    error; every other vector's return is the one it has when rolled out alone."""
    A, B, goal, policy = _point_like()
    model = EscapingModel(A, B, var=1.0)
    calm = np.zeros(policy.n_params)
    wild = calm.copy()
    wild[0] = -100.0  # a_x = -100 (x - 100): x jumps past 1e3 at once; inf one step later
    starts = np.vstack([goal - 30.0, goal - 10.0])
    run = {"batched": rollout_returns, "loop": rollout_returns_loop}
    for name, rollout in run.items():
        both = rollout(model, policy, np.vstack([calm, wild, calm + 0.01]), starts, 5,
                       _reward(goal), mode=mode, particles=particles,
                       rng=np.random.default_rng(2))
        alone = rollout(model, policy, np.vstack([calm, calm + 0.01]), starts, 5,
                        _reward(goal), mode=mode, particles=particles,
                        rng=np.random.default_rng(2))
        assert np.isnan(both[1]), name
        np.testing.assert_allclose(both[[0, 2]], alone, rtol=1e-12, err_msg=name)
        assert np.all(np.isfinite(alone)), name


def test_rollout_argument_errors():
    A, B, goal, policy = _point_like()
    model = LinearModel(A, B)
    start = goal[None]
    with pytest.raises(ValueError, match="mode"):
        rollout_returns(model, policy, np.zeros((1, 8)), start, 3, _reward(goal), mode="median")
    with pytest.raises(ValueError, match="rng"):
        rollout_returns(model, policy, np.zeros((1, 8)), start, 3, _reward(goal), mode="sample")
    with pytest.raises(ValueError, match="horizon"):
        rollout_returns(model, policy, np.zeros((1, 8)), start, 0, _reward(goal))
    with pytest.raises(ValueError, match="gamma"):
        rollout_returns(model, policy, np.zeros((1, 8)), start, 3, _reward(goal), gamma=1.5)


def test_robbins_monro_schedule():
    assert learning_rate(0.1, 0) == learning_rate(0.1, 99) == 0.1
    rates = np.array([learning_rate(1.0, i, "robbins-monro", 10.0) for i in range(100000)])
    assert rates[0] == 1.0 and rates[10] == pytest.approx(0.5)
    # Divergent sum: each decade of updates adds decay * ln(10) (about 23); convergent squares:
    # sum 1 / (1 + i / 10)^2 = 100 sum_{k >= 10} 1 / k^2 < 100 / 9.5.
    assert rates.sum() - rates[:10000].sum() > 0.95 * 10 * np.log(10)
    assert (rates**2).sum() < 100 / 9.5
    with pytest.raises(ValueError, match="schedule"):
        learning_rate(1.0, 0, "adam")


def test_parameter_step_rules():
    grad = np.array([3.0, -4.0])  # |grad| = 5
    # capped: beta grad while shorter than the cap, else the cap's length in grad's direction.
    np.testing.assert_allclose(parameter_step(grad, 0.1, 1.0, "capped"), [0.3, -0.4])
    np.testing.assert_allclose(parameter_step(grad, 1.0, 1.0, "capped"), [0.6, -0.8])
    # normalized: always max_step long, whatever the gradient's magnitude; beta is unused.
    for scale in (1e-6, 1.0, 1e9):
        np.testing.assert_allclose(parameter_step(scale * grad, 123.0, 0.5, "normalized"),
                                   [0.3, -0.4])
    assert not np.any(parameter_step(np.zeros(2), 1.0, 0.5, "normalized"))
    with pytest.raises(ValueError, match="step_rule"):
        parameter_step(grad, 1.0, 1.0, "adam")
    with pytest.raises(ValueError, match="step_rule"):
        Config(domain="usv", step_rule="adam").resolved()


def test_line_search_keeps_the_best_halving_in_one_call():
    # eta(theta) = -|theta - 1|^2 from theta = 0: of the steps 8, 4, 2, 1, 0.5 along e_0 the
    # step of length 1 lands on the optimum.
    calls = []

    def evaluate(batch):
        calls.append(len(batch))
        return -np.sum((batch - np.array([1.0, 0.0])) ** 2, axis=1)

    step = line_search(evaluate, np.zeros(2), np.array([8.0, 0.0]), 5)
    np.testing.assert_allclose(step, [1.0, 0.0])
    assert calls == [5]
    # k = 0 and a zero step return the step untouched, without evaluating.
    np.testing.assert_allclose(line_search(evaluate, np.zeros(2), np.array([8.0, 0.0]), 0),
                               [8.0, 0.0])
    assert not np.any(line_search(evaluate, np.zeros(2), np.zeros(2), 5))
    assert calls == [5]
    with pytest.raises(ValueError, match="line_search"):
        Config(domain="usv", line_search=-1).resolved()


def _bowl(optimum):
    """eta(theta) = -|theta - optimum|^2, batched: a model return with a known maximiser."""
    return lambda batch: -np.sum((np.atleast_2d(batch) - optimum) ** 2, axis=1)


def test_trust_step_takes_the_radius_along_the_gradient_when_the_model_improves():
    optimum = np.array([1.0, 0.0])
    eta = _bowl(optimum)
    theta = np.zeros(2)
    grad = 2.0 * (optimum - theta)
    calls = []

    def evaluate(batch):
        calls.append(len(batch))
        return eta(batch)

    decision = trust_region_step(evaluate, theta, 1e6 * grad, eta(theta), 0.25, 0.5, 4, 10.0)
    # the gradient's magnitude does not matter; the radius does; one batched call of k = 4;
    # an accepted step doubles the radius for the next update, up to max_radius
    np.testing.assert_allclose(decision.step, [0.25, 0.0])
    assert (decision.radius, decision.accepted, decision.garbage) == (0.5, 1, 0)
    assert calls == [4]
    assert trust_region_step(evaluate, theta, grad, eta(theta), 0.2, 0.5, 4,
                             10.0).radius == pytest.approx(0.4)
    # a radius above max_radius (a decaying schedule lowered it) is cut to it first
    np.testing.assert_allclose(
        trust_region_step(evaluate, theta, grad, eta(theta), 2.0, 0.5, 4, 10.0).step, [0.5, 0])


def test_trust_step_is_refused_without_model_evidence_and_on_garbage():
    optimum = np.array([1.0, 0.0])
    eta = _bowl(optimum)
    theta = np.array([0.9, 0.0])
    # every tried length (2, 1, 0.5, 0.25) overshoots the optimum 0.1 away: no step, radius halved
    decision = trust_region_step(eta, theta, np.array([1.0, 0.0]), eta(theta), 2.0, 2.0, 4,
                                 10.0)
    assert not np.any(decision.step) and (decision.accepted, decision.garbage) == (0, 0)
    assert decision.radius == 1.0
    # with enough halvings one of them (0.125) improves: taken, the radius doubled (capped)
    decision = trust_region_step(eta, theta, np.array([1.0, 0.0]), eta(theta), 2.0, 2.0, 5,
                                 10.0)
    np.testing.assert_allclose(decision.step, [0.125, 0.0])
    assert decision.radius == 2.0
    decision = trust_region_step(eta, theta, np.array([1.0, 0.0]), eta(theta), 1.0, 2.0, 4,
                                 10.0)
    np.testing.assert_allclose(decision.step, [0.125, 0.0])
    assert decision.radius == 2.0

    def never(batch):
        raise AssertionError("garbage must not be rolled out")

    # garbage: a non-finite gradient, a non-finite or absurd (|eta| > bound) model return
    for grad, etas in ((np.array([np.nan, 0.0]), [-1.0]), (np.array([1.0, 0.0]), [-np.inf]),
                       (np.array([1.0, 0.0]), [-1.0, -11.0])):
        decision = trust_region_step(never, theta, grad, etas, 0.5, 1.0, 4, 10.0)
        assert not np.any(decision.step)
        assert (decision.accepted, decision.garbage, decision.radius) == (0, 1, 0.25)
    # a zero gradient (a plateau) is not garbage: no step, the radius kept
    decision = trust_region_step(never, theta, np.zeros(2), [-1.0], 0.5, 1.0, 4, 10.0)
    assert (decision.accepted, decision.garbage, decision.radius) == (0, 0, 0.5)
    # the radius never falls below TRUST_FLOOR of max_radius: tried at the floor, refused (a
    # step away from the optimum), it stays there
    decision = trust_region_step(eta, theta, np.array([-1.0, 0.0]), eta(theta), 1e-12, 1.0, 1,
                                 10.0)
    assert decision.accepted == 0 and decision.radius == pytest.approx(pg.TRUST_FLOOR)


def test_trust_steps_converge_to_the_maximiser_and_shrink_near_it():
    # Alg. 2 with the trust rule on a model that is the truth plus noise per update (a new
    # "model" each update, as the learner sees): the policy must end near the analytic
    # maximiser, and the steps must shrink there (the random walk of a fixed step does not).
    rng = np.random.default_rng(0)
    optimum = np.array([0.3, -0.2, 0.1])
    theta, radius, max_radius = np.zeros(3), 0.05, 0.05
    radii, lengths = [], []
    for _ in range(400):
        tilt = 0.002 * rng.standard_normal(3)  # this update's model error: a random linear term

        def model(batch, tilt=tilt):
            batch = np.atleast_2d(batch)
            return -np.sum((batch - optimum) ** 2, axis=1) + batch @ tilt

        grad = central_difference_gradient(model, theta, 1e-4)
        decision = trust_region_step(model, theta, grad, model(theta), radius, max_radius, 4,
                                     1e3)
        theta, radius = theta + decision.step, decision.radius
        radii.append(radius)
        lengths.append(np.linalg.norm(decision.step))
    # the noisy models' maximisers scatter by |tilt| / 2 = 0.001 per coordinate around optimum
    assert np.linalg.norm(theta - optimum) < 0.005
    # far from it (|optimum| = 0.37, 7 radii) every step is accepted at the full radius; near
    # it the longer lengths overshoot: the steps fall to the noise scale (a fixed normalized
    # step would keep 0.05 and end up to 0.05 away)
    assert radii[:5] == [max_radius] * 5 and lengths[:5] == pytest.approx([max_radius] * 5)
    assert np.median(lengths[-100:]) < 0.1 * max_radius


def test_the_averaged_direction_is_the_running_mean_of_unit_gradients():
    g1, g2 = np.array([3.0, 4.0]), np.array([0.0, -2.0])
    np.testing.assert_allclose(averaged_direction(None, g1, 0.8), [0.6, 0.8])  # no average yet
    m = averaged_direction(averaged_direction(None, g1, 0.8), g2, 0.8)
    np.testing.assert_allclose(m, 0.8 * np.array([0.6, 0.8]) + 0.2 * np.array([0.0, -1.0]))
    # a gradient's length does not weigh: only its direction enters
    np.testing.assert_allclose(averaged_direction(m, 1e9 * g2, 0.8),
                               averaged_direction(m, 1e-9 * g2, 0.8))
    for bad in (np.zeros(2), np.array([np.inf, 1.0]), np.array([np.nan, 0.0])):
        with pytest.raises(ValueError, match="grad: expected a finite, non-zero"):
            averaged_direction(m, bad, 0.8)


def _noisy_trust_run(momentum, seed, updates=150, d=8, noise=3.0):
    """Alg. 2's trust rule on models whose gradient direction is mostly error: the truth
    -|theta - optimum|^2 plus a random linear tilt each update, noise times the true gradient's
    size (cosine of a model gradient with the true one about 1 / sqrt(1 + noise^2) = 0.32; the
    point robot's steps walk 3 to 12 times their net displacement: docs/notes/learner.md).
    Returns the final distance to the analytic maximiser."""
    rng = np.random.default_rng(seed)
    optimum = np.full(d, 2.0 / np.sqrt(d)) / 2  # |optimum| = 1, 50 radii from theta = 0
    theta, radius, max_radius, direction = np.zeros(d), 0.02, 0.02, None
    for _ in range(updates):
        tilt = noise * 2 * np.linalg.norm(theta - optimum) * rng.standard_normal(d) / np.sqrt(d)

        def model(batch, tilt=tilt):
            batch = np.atleast_2d(batch)
            return -np.sum((batch - optimum) ** 2, axis=1) + batch @ tilt

        grad = central_difference_gradient(model, theta, 1e-4)
        if momentum:
            direction = averaged_direction(direction, grad, momentum)
        decision = trust_region_step(model, theta, direction if momentum else grad,
                                     model(theta), radius, max_radius, 4, 1e9)
        theta, radius = theta + decision.step, decision.radius
    return np.linalg.norm(theta - optimum)


def test_momentum_gets_nearer_the_optimum_of_models_whose_gradients_are_mostly_error():
    # 20 fixed seeds, 150 updates of at most 0.02 (3 times the distance to cover): with the
    # direction averaged (momentum 0.5, the default) the policies end at a mean distance of
    # 0.053 from the maximiser (0.088 with momentum 0.8), against 0.166 for the plain trust
    # rule (measured when written); all reach it exactly on an exact model
    plain = np.mean([_noisy_trust_run(0.0, seed) for seed in range(20)])
    averaged = np.mean([_noisy_trust_run(0.5, seed) for seed in range(20)])
    assert averaged < 0.5 * plain, (averaged, plain)
    for momentum in (0.0, 0.5, 0.8):
        assert _noisy_trust_run(momentum, 0, updates=60, noise=0.0) < 1e-6
