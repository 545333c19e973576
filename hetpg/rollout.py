"""Batched policy evaluation through a learned model (paper Sec. 2.3, Alg. 3 lines 4-5).

All rollouts of all parameter vectors advance together: one batched ``model.predict`` per time
step on a (P * S, n + m) input matrix, where P is the number of parameter vectors and S the
number of rollouts per vector (start states x particles). No Python loop over rollouts.

Returns are ``eta = sum_{t=1}^{T} gamma^(t-1) R(x_t)``, the environment's episode return when
gamma = 1 (the paper's sum also holds R(x_0), a constant that no parameter changes and that we
leave out so model and true returns compare directly).

Modes:
  "mean"    propagate the predictive mean: deterministic, so the central differences of Alg. 3
            see no Monte-Carlo noise at all (the default of usv and auv).
  "sample"  draw x_{t+1} from the predictive distribution (noise included), with common random
            numbers: the same standard-normal draws for every parameter vector, so differences
            between perturbed policies are not swamped by sampling noise; averaged over
            `particles` draws per start state (the point default; mean and sample compared in
            docs/notes/learner.md).
"""

import numpy as np

from hetpg import checks
from hetpg.data import check_target, next_state_from_target

MODES = ("mean", "sample")


def check_mode(mode, particles, mode_name="mode"):
    """`mode` one of MODES and `particles` a positive integer, 1 for "mean" (deterministic)."""
    checks.choice(mode_name, mode, MODES)
    particles = checks.positive_int("particles", particles)
    if mode == "mean" and particles != 1:
        raise checks.SettingError("particles", "1 for mean rollouts (they are deterministic)",
                                  particles)
    return mode, particles


def _check(params, start_states, horizon, gamma, mode, particles):
    params = np.atleast_2d(np.asarray(params, dtype=np.float64))
    start_states = np.atleast_2d(np.asarray(start_states, dtype=np.float64))
    check_mode(mode, particles)
    checks.positive_int("horizon", horizon)
    checks.discount("gamma", gamma)
    return params, start_states


def common_normals(rng, horizon, n_rollouts, n_state):
    """The (T, S, n) standard normals shared by every parameter vector in "sample" mode."""
    return rng.standard_normal((horizon, n_rollouts, n_state))


def rollout_returns(model, policy, params, start_states, horizon, reward, gamma=1.0,
                    mode="mean", particles=1, rng=None, target="delta"):
    """Model returns of every parameter vector.

    model: anything with ``predict(X) -> (mean, var)`` on (k, n + m) inputs, outputs (k, n).
    policy: a ``hetpg.policy.Policy`` (its ``apply`` is batched).
    params: (P, d) parameter vectors; start_states: (K, n); reward: states (..., n) -> (...,).
    rng: ``numpy.random.Generator`` for "sample" mode.
    Returns eta (P,), the mean return over the K * particles rollouts of each vector. A vector
    any of whose rollouts the model sends to a non-finite state returns NaN (the learner's
    garbage, ``hetpg.pg.trust_region_step``); its other rollouts and the other vectors are
    computed as if it were not there.
    """
    params, start_states = _check(params, start_states, horizon, gamma, mode, particles)
    check_target(target)
    n_params, (n_starts, n_state) = params.shape[0], start_states.shape
    n_rollouts = n_starts * particles
    states = np.broadcast_to(np.repeat(start_states, particles, axis=0),
                             (n_params, n_rollouts, n_state)).copy()
    if mode == "sample":
        if rng is None:
            raise ValueError("rng: sample mode needs a numpy.random.Generator")
        normals = common_normals(rng, horizon, n_rollouts, n_state)
    eta = np.zeros((n_params, n_rollouts))
    stand_in = states.copy()  # finite inputs for rollouts that have left the reals
    dead = np.zeros((n_params, n_rollouts), dtype=bool)
    for t in range(horizon):
        if dead.any():
            states = np.where(dead[..., None], stand_in, states)
        actions = policy.apply(params, states)
        inputs = np.concatenate([states, actions], axis=-1).reshape(n_params * n_rollouts, -1)
        mean, var = model.predict(inputs)
        mean = np.asarray(mean).reshape(n_params, n_rollouts, n_state)
        if mode == "sample":
            sd = np.sqrt(np.maximum(np.asarray(var).reshape(mean.shape), 0.0))
            mean = mean + sd * normals[t]
        states = next_state_from_target(states, mean, target)
        eta += gamma**t * reward(states)
        dead |= ~np.all(np.isfinite(states), axis=-1)
    eta[dead] = np.nan
    return eta.mean(axis=1)


def rollout_returns_loop(model, policy, params, start_states, horizon, reward, gamma=1.0,
                         mode="mean", particles=1, rng=None, target="delta"):
    """Reference implementation: one rollout at a time, one ``predict`` per state.

    Same numbers as ``rollout_returns`` (same common random numbers); for tests and
    ``scripts/bench.py`` only.
    """
    params, start_states = _check(params, start_states, horizon, gamma, mode, particles)
    n_starts, n_state = start_states.shape
    n_rollouts = n_starts * particles
    starts = np.repeat(start_states, particles, axis=0)
    normals = common_normals(rng, horizon, n_rollouts, n_state) if mode == "sample" else None
    eta = np.zeros(len(params))
    for p, theta in enumerate(params):
        member = policy.with_params(theta)
        for s in range(n_rollouts):
            state, total = starts[s].copy(), 0.0
            for t in range(horizon):
                x = np.concatenate([state, member(state)])[None]
                mean, var = model.predict(x)
                mean = np.asarray(mean).reshape(n_state)
                if mode == "sample":
                    mean = mean + np.sqrt(np.maximum(np.asarray(var).reshape(n_state), 0)) * normals[t, s]
                state = next_state_from_target(state, mean, target)
                total += gamma**t * float(reward(state))
                if not np.all(np.isfinite(state)):
                    total = np.nan  # the model has sent this rollout out of the reals
                    break
            eta[p] += total / n_rollouts
    return eta
