"""Policies: the formulas of Sec. 3.3-3.5, batched evaluation, parameters, serialisation."""

import numpy as np
import pytest

from hetpg import domains
from hetpg.policy import LinearPolicy, TilePolicy, policy_from_dict


def test_linear_policy_is_gain_times_state_error():
    goal = np.array([100.0, 0.0, 100.0, 0.0])
    K = np.arange(8.0).reshape(2, 4) / 100
    policy = LinearPolicy(goal, [0, 1, 2, 3], [-50, -50], [50, 50], params=K.ravel())
    s = np.array([40.0, 1.0, 30.0, -2.0])
    np.testing.assert_allclose(policy(s), K @ (s - goal))


def test_tile_policy_uses_the_quadrant_around_the_goal():
    goal = np.array([100.0, 100.0, 0.0, 0.0])
    weights = np.arange(16.0).reshape(4, 4) / 1000
    policy = TilePolicy(goal, [0, 1], [0, 1, 2, 3], [-10], [10], params=weights.ravel())
    for x, y, tile in [(40, 40, 0), (140, 40, 1), (40, 140, 2), (140, 140, 3)]:
        s = np.array([x, y, 0.3, -0.1])
        assert policy.tile(s[None])[0] == tile
        np.testing.assert_allclose(policy(s), [weights[tile] @ (s - goal)])


def test_actions_are_clipped_to_bounds():
    policy = LinearPolicy(np.zeros(1), [0], [-1], [2], params=[1.0])
    assert policy(np.array([5.0]))[0] == 2.0
    assert policy(np.array([-5.0]))[0] == -1.0


def test_batched_apply_equals_one_at_a_time():
    domain = domains.get("auv")
    policy = domain.make_policy()
    rng = np.random.default_rng(0)
    params = policy.params + 0.01 * rng.standard_normal((5, policy.n_params))
    states = domain.goal_state + 50 * rng.standard_normal((5, 7, domain.n_state))
    batched = policy.apply(params, states)
    assert batched.shape == (5, 7, 3)
    for p in range(5):
        member = policy.with_params(params[p])
        for k in range(7):
            np.testing.assert_allclose(batched[p, k], member(states[p, k]), rtol=1e-12)


def test_composed_policy_splits_parameters_in_order():
    domain = domains.get("auv")
    policy = domain.make_policy()
    theta = np.arange(policy.n_params, dtype=float)
    changed = policy.with_params(theta)
    np.testing.assert_array_equal(changed.params, theta)
    np.testing.assert_array_equal(changed.parts[0].params, theta[: changed.parts[0].n_params])
    np.testing.assert_array_equal(changed.parts[1].params, theta[changed.parts[0].n_params:])
    np.testing.assert_array_equal(policy.params, domain.make_policy().params)  # unchanged


@pytest.mark.parametrize("name", sorted(domains.DOMAINS))
def test_round_trip_through_dict(name):
    policy = domains.get(name).make_policy()
    theta = np.linspace(-0.1, 0.1, policy.n_params)
    policy = policy.with_params(theta)
    rebuilt = policy_from_dict(policy.to_dict())
    state = domains.get(name).start_state
    np.testing.assert_array_equal(rebuilt.params, theta)
    np.testing.assert_array_equal(rebuilt(state), policy(state))


@pytest.mark.parametrize("name", sorted(domains.DOMAINS))
def test_default_policy_acts_within_the_task_spec(name):
    import envs

    domain = domains.get(name)
    spec = envs.load(name, "navigate").action_spec()
    policy = domain.make_policy()
    assert policy.n_actions == spec.shape[0]
    np.testing.assert_allclose(policy.low, spec.minimum)
    np.testing.assert_allclose(policy.high, spec.maximum)
    # The initial parameters are not all zero: Alg. 2 needs varied actions in its first data.
    assert np.any(policy.params != 0)


def test_bad_parameters_are_refused():
    policy = domains.get("usv").make_policy()
    with pytest.raises(ValueError, match="params"):
        policy.with_params(np.zeros(3))
    with pytest.raises(ValueError, match="params"):
        policy.with_params(np.full(policy.n_params, np.nan))
    with pytest.raises(ValueError, match="states"):
        policy.apply(policy.params[None], np.zeros((2, 1, 4)))
    with pytest.raises(ValueError, match="kind"):
        policy_from_dict({"kind": "neural"})


def test_tile_policies_saved_with_the_old_unit_scale_still_load():
    goal = np.array([100.0, 100.0, 0.0, 0.0])
    weights = np.linspace(-1, 1, 16).reshape(4, 4)
    policy = TilePolicy(goal, [0, 1], [0, 1, 2, 3], [-10], [10], params=weights.ravel())
    s = np.array([40.0, 130.0, 0.3, -0.1])
    np.testing.assert_allclose(policy(s), [weights[2] @ (s - goal)])  # tile 2: x < 100 <= y
    old = {**policy.to_dict(), "scale": [1.0, 1.0, 1.0, 1.0]}
    np.testing.assert_array_equal(policy_from_dict(old)(s), policy(s))
    with pytest.raises(ValueError, match="scale"):
        policy_from_dict({**old, "scale": [100.0, 1.0, 1.0, 1.0]})
