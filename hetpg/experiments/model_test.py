"""The model test of Sec. 3.2 (Fig. 3a): fit a model on N trajectories of random actions, roll it
out on a fresh one, and measure its error against the true states; the no-change reference on
the same test trajectory.

Two readings of the paper's "a test trajectory produced from a random policy initialization"
(``ACTIONS``): "uniform", actions uniform within the bounds at every step (Fig. 3a's runs), and
"policy", each trajectory from its own policy of the domain's class with random parameters
(``random_policies``: each parameter N(0, s^2), s the largest |parameter| of the domain's
initial policy; the paper gives no distribution, so this one is a choice)."""

import math
import time
import warnings

import numpy as np

from hetpg import checks, domains
from hetpg.data import Transitions, collect, next_state_from_target
from hetpg.gp import GP, PAPER, ConvergenceWarning, HeteroscedasticGP


class UniformActions:
    """The random policy of Sec. 3.2: actions uniform within the bounds (low, high: (m,))."""

    def __init__(self, low, high, rng):
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.rng = rng

    def __call__(self, state):
        return self.rng.uniform(self.low, self.high)


ACTIONS = ("uniform", "policy")


def random_policies(domain, n, seed, stream):
    """(n, d) random policy parameters of `domain` (a hetpg.domains.Domain) for ``actions=
    "policy"``: N(0, s^2) each, s = max |initial parameter|; the first k rows are the same for
    every n >= k."""
    scale = float(np.max(np.abs(domain.initial_params)))
    rng = np.random.default_rng(_seed(seed, 2 * stream + 1))
    return scale * rng.standard_normal((n, domain.initial_params.size))


def _seed(seed, stream):
    return int(np.random.SeedSequence([seed, stream]).generate_state(1)[0])


def random_policy_data(domain, trajectories, seed, horizon, stream, actions="uniform"):
    """`trajectories` episodes of random actions (`actions`, of ``ACTIONS``) from uniform
    starts (as Alg. 2 collects: ``make_env("uniform", ...)``); streams 0 (training) and 1
    (test) are independent, and the first k training trajectories are the same for every
    N >= k."""
    checks.choice("actions", actions, ACTIONS)
    env = domain.make_env("uniform", _seed(seed, 2 * stream), horizon)
    if actions == "policy":
        log = Transitions.empty(domain.n_state, domain.make_policy().n_actions)
        for params in random_policies(domain, trajectories, seed, stream):
            log = log.concatenate(collect(env, domain, domain.make_policy(params), 1))
        return log
    spec = env.action_spec()
    uniform = UniformActions(spec.minimum, spec.maximum,
                             np.random.default_rng(_seed(seed, 2 * stream + 1)))
    return collect(env, domain, uniform, trajectories)


def trajectory_errors(model, log, target="delta"):
    """Errors of `model` on one test trajectory `log` (hetpg.data.Transitions, one episode).

    The model is rolled forward by its predictive mean from the test trajectory's true start,
    with the trajectory's actions. Returns (n,) arrays per state variable:
    rollout: MSE over the T steps against the TRUE states; rollout_observed: against the
    observed (USBL) states; one_step: MSE of the one-step prediction from each observed state
    against the true next state (what metrics.csv records).
    """
    state = log.true_states[0]
    predicted = np.empty_like(log.true_next)
    for t, action in enumerate(log.actions):
        mean, _ = model.predict(np.concatenate([state, action])[None])
        state = next_state_from_target(state, np.asarray(mean).reshape(-1), target)
        predicted[t] = state
    mean, _ = model.predict(log.inputs())
    one_step = next_state_from_target(log.states, np.asarray(mean).reshape(log.states.shape),
                                      target)
    return dict(rollout=np.mean((predicted - log.true_next) ** 2, axis=0),
                rollout_observed=np.mean((predicted - log.next_states) ** 2, axis=0),
                one_step=np.mean((one_step - log.true_next) ** 2, axis=0))


class NoChange:
    """The reference model of the Fig. 3a table: it predicts a zero change of every variable,
    so its rollout stays at the test trajectory's true start (what ``trajectory_errors`` of a
    model that learnt nothing but the mean of zero would score)."""

    def __init__(self, n_outputs):
        self.n_outputs = n_outputs

    def predict(self, X):
        zeros = np.zeros((np.asarray(X).shape[0], self.n_outputs))
        return zeros, zeros


def no_change_errors(domain, seed, horizon=20, test=None, actions="uniform"):
    """``trajectory_errors`` of ``NoChange`` on trial `seed`'s test trajectory (the one
    ``model_test`` tests every N and model of that trial on; `test`: that trajectory when the
    caller has it): a dict of (n,) arrays."""
    spec = domains.get(domain)
    if test is None:
        test = random_policy_data(spec, 1, seed, horizon, stream=1, actions=actions)
    return trajectory_errors(NoChange(len(spec.state_names)), test)


def model_test(domain, model, trajectories, seed, horizon=20, tol=1e-4, max_iter=1000,
               n_samples=100, estimator=PAPER, actions="uniform"):
    """Sec. 3.2 for one (domain, model, N, trial): fit on N random-policy trajectories of
    `horizon` steps, test on a fresh one (``trajectory_errors``). A JSON-ready dict (its
    file's format and settings are the task's: ``hetpg.experiments.tasks.ModelErrorTask``).
    estimator: the HeteroscedasticGP's (default "paper": Alg. 1 as Sec. 3.2 fits it, whatever
    the learner's estimator; Fig. 3a's committed tests were run with it); actions: the
    reading of "random policy" (``ACTIONS``)."""
    spec = domains.get(domain)
    train = random_policy_data(spec, trajectories, seed, horizon, stream=0, actions=actions)
    test = random_policy_data(spec, 1, seed, horizon, stream=1, actions=actions)
    fitted = (HeteroscedasticGP(tol=tol, max_iter=max_iter, n_samples=n_samples,
                                seed=_seed(seed, 4), estimator=estimator)
              if model == "het" else GP(seed=_seed(seed, 4)))
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # recorded below
        fitted.fit(train.inputs(), train.targets("delta"))
    fit_seconds = time.perf_counter() - start
    errors = trajectory_errors(fitted, test)
    errors["no_change_rollout"] = no_change_errors(domain, seed, horizon, test,
                                                   actions)["rollout"]
    names = spec.state_names
    het = model == "het"
    return dict(
        state_names=list(names), n_train=len(train), fit_seconds=round(fit_seconds, 4),
        em_iterations=int(fitted.n_iter_) if het else None,
        em_iterations_per_output=fitted.n_iter_per_output_.tolist() if het else None,
        em_converged=bool(fitted.converged_) if het else None,
        **{key: {n: _finite(v) for n, v in zip(names, values)}
           for key, values in errors.items()})


def _finite(value):
    value = float(value)
    return value if math.isfinite(value) else None  # JSON has no inf


def horizontal(domain):
    """Names of the horizontal position variables (x, y): the USBL-corrupted ones."""
    return [domain.state_names[i] for i in domain.position_index[:2]]
