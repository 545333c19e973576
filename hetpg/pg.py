"""Heteroscedastic policy gradient: Alg. 3 (central differences) inside Alg. 2 (the HPG loop).

``central_difference_gradient`` perturbs each of the d parameters by +-dtheta_i and evaluates all
2d perturbed policies in ONE batched call (Alg. 3). :class:`Trainer` runs Alg. 2: for each update,
N trajectories from the true environment with uniform starts (Sec. 3.1), a model fit (the
heteroscedastic GP, warm-started from the previous update's model, or a standard GP), the model
gradient, ``theta <- theta + beta_i grad`` (Eq. 5) and an evaluation of the new policy in the
true environment from the paper's fixed start (the learning curve of Fig. 2).

Steps (``parameter_step``, ``line_search``): "capped" is Eq. 5, beta_i grad, cut to length
max_step_i when longer; "normalized" always steps max_step_i along grad / |grad|. Optionally a
model line search keeps the best of step / 2^j, j < k, by model return (one more batched call).
The schedule (fixed or Robbins-Monro) scales beta_i and max_step_i alike. Why usv needs the
normalized, line-searched, decaying step: model gradients there span 1e1 to 1e7 between updates
and cross a ridge of the return, so a fixed beta stalls or zig-zags (numbers in
hetpg/domains.py).

Determinism and resumption: every random choice of update i comes from
``SeedSequence([seed, i])`` (environment seeds, model seed, rollout normals), never from a
stream that runs across updates, so a run resumed from the checkpoint of update i repeats
exactly what the uninterrupted run did.
"""

import dataclasses
import time
import warnings

import numpy as np

import envs
from hetpg import domains as domains_lib
from hetpg.data import Transitions, collect, next_state_from_target
from hetpg.gp import GP, ConvergenceWarning, HeteroscedasticGP
from hetpg.rollout import MODES, rollout_returns

MODELS = ("het", "gp")
SCHEDULES = ("fixed", "robbins-monro")
STEP_RULES = ("capped", "normalized")
# Settings a domain may leave unset, and their value then. Each is also the behaviour from
# before the setting existed, which is how runs written without it resume (hetpg.runs).
FALLBACKS = {"step_rule": "capped", "line_search": 0, "explore": 0.0, "max_iter": 10,
             "schedule": "fixed", "schedule_decay": 50.0}


def central_difference_gradient(evaluate, theta, dtheta):
    """Alg. 3: grad_i = (eta(theta + dtheta_i e_i) - eta(theta - dtheta_i e_i)) / (2 dtheta_i).

    evaluate: (2d, d) parameter vectors -> (2d,) returns, called once.
    theta: (d,); dtheta: scalar or (d,), > 0.  Returns grad (d,).
    """
    theta = np.asarray(theta, dtype=np.float64).reshape(-1)
    dtheta = np.broadcast_to(np.asarray(dtheta, dtype=np.float64), theta.shape)
    if np.any(dtheta <= 0) or not np.all(np.isfinite(dtheta)):
        raise ValueError(f"dtheta: expected finite perturbations > 0, got {dtheta}")
    steps = np.diag(dtheta)
    eta = np.asarray(evaluate(np.vstack([theta + steps, theta - steps])), dtype=np.float64)
    d = theta.size
    return (eta[:d] - eta[d:]) / (2.0 * dtheta)


def learning_rate(beta, update, schedule="fixed", decay=50.0):
    """beta_i of Eq. 5: fixed, or the Robbins-Monro sequence beta / (1 + i / decay).

    sum beta_i diverges and sum beta_i^2 converges, the conditions for convergence to a local
    optimum that Sec. 2.4 cites.
    """
    if schedule == "fixed":
        return beta
    if schedule == "robbins-monro":
        return beta / (1.0 + update / decay)
    raise ValueError(f"schedule: expected one of {SCHEDULES}, got {schedule!r}")


def capped_step(step, max_step):
    """`step` scaled down to L2 length `max_step` when it is longer (Config.max_step)."""
    length = float(np.linalg.norm(step))
    return step if length <= max_step else step * (max_step / length)


def parameter_step(grad, beta_i, max_step_i, rule="capped"):
    """The change of theta in Eq. 5 for gradient `grad`.

    "capped"      beta_i grad, scaled down to L2 length max_step_i when longer (Eq. 5 with a cap).
    "normalized"  max_step_i grad / |grad|: every step has length max_step_i, whatever the
                  gradient's magnitude (normalized gradient ascent; beta_i is not used). A zero
                  gradient gives no step.
    max_step_i follows the learning-rate schedule (``Trainer.step``), so the Robbins-Monro
    sequence shrinks capped and normalized steps alike.
    """
    grad = np.asarray(grad, dtype=np.float64)
    if rule == "capped":
        return capped_step(beta_i * grad, max_step_i)
    if rule == "normalized":
        length = float(np.linalg.norm(grad))
        return np.zeros_like(grad) if length == 0.0 else grad * (max_step_i / length)
    raise ValueError(f"step_rule: expected one of {STEP_RULES}, got {rule!r}")


def line_search(evaluate, theta, step, k):
    """The step among step / 2^j, j = 0..k-1, whose policy has the highest return.

    evaluate: (k, d) parameter vectors -> (k,) returns (model rollouts), called once. A zero
    step is returned as it is. Ties go to the longest step.
    """
    step = np.asarray(step, dtype=np.float64)
    if k < 1 or not np.any(step):
        return step
    fractions = 0.5 ** np.arange(k)
    eta = np.asarray(evaluate(theta + fractions[:, None] * step), dtype=np.float64)
    return fractions[int(np.argmax(eta))] * step


@dataclasses.dataclass
class Config:
    """Every setting of a training run (written to config.json)."""

    domain: str = "usv"
    model: str = "het"
    trajectories: int = None  # N; None: the domain's default
    updates: int = None  # U
    seed: int = 0
    beta: float = None
    # L2 length of theta's change per update, scaled by the schedule like beta: the cap of a
    # "capped" step (beta_i grad cut to this length when longer), or the length of every
    # "normalized" step. Model gradients span orders of magnitude between updates (1e1 to 1e9
    # measured on point and usv), and a fixed beta alone diverged within a few updates.
    max_step: float = None
    # "capped" (beta grad, capped at max_step) or "normalized" (steps of length max_step in the
    # gradient's direction); see parameter_step. None: the domain's default.
    step_rule: str = None
    # Model line search: 0 takes the step as it is; k > 0 rolls out theta + step / 2^j for
    # j = 0..k-1 through the same model (one more batched call) and keeps the one with the
    # highest model return (k = 1 only re-evaluates the step itself). None: the domain's default.
    line_search: int = None
    schedule: str = None  # None: the domain's default, else "fixed"
    schedule_decay: float = None  # None: the domain's default, else 50
    dtheta: float = None
    gamma: float = None
    horizon: int = None  # T; None: the task's
    # None: the domain's default ("sample" with 10 particles on point, "mean" elsewhere; see
    # hetpg.domains). particles=None with an explicit rollout: 1 for "mean", else the domain's
    # sample-mode particle count (10 when the domain names none).
    rollout: str = None
    particles: int = None
    target: str = "delta"
    # Exploration noise of the data-collection actions (hetpg.data.collect): sd as a fraction
    # of the action half-range. None: the domain's default (0: the current policy as it is).
    explore: float = None
    accumulate: bool = False  # keep D_f across updates instead of Alg. 2 line 4's reset
    n_samples: int = 100  # M of Alg. 1
    tol: float = 1e-4  # Sec. 3.1
    # EM iterations per update. The paper caps at 1000 and reports < 10 in most fits; warm
    # started from the previous update, our EM continues across updates, so a few per update
    # keep a 200-update run within minutes (each metrics row records iterations and
    # convergence). None: the domain's default, else 10.
    max_iter: int = None
    h_optimize: str = "first"  # hetpg.gp.HeteroscedasticGP: re-maximise theta_h once per fit
    heldout_episodes: int = 1

    def resolved(self):
        """A copy with the domain's defaults filled in and every value checked."""
        domain = domains_lib.get(self.domain)
        values = dataclasses.asdict(self)
        given_particles = values.get("particles")
        for key, default in domain.defaults.items():
            if key in values and values[key] is None:
                values[key] = default
        for key, fallback in FALLBACKS.items():
            if values[key] is None:
                values[key] = fallback
        if values["rollout"] is None:
            values["rollout"] = "mean"
        if given_particles is None:
            values["particles"] = (1 if values["rollout"] == "mean"
                                   else domain.defaults.get("sample_particles", 10))
        if values["horizon"] is None:
            values["horizon"] = domain.horizon
        config = Config(**values)
        config.check()
        return config

    def check(self):
        def positive_int(name):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"{name}: expected a positive integer, got {value!r}")

        for name in ("trajectories", "updates", "horizon", "particles", "n_samples", "max_iter",
                     "heldout_episodes"):
            positive_int(name)
        if self.model not in MODELS:
            raise ValueError(f"model: expected one of {MODELS}, got {self.model!r}")
        if self.rollout not in MODES:
            raise ValueError(f"rollout: expected one of {MODES}, got {self.rollout!r}")
        if (not isinstance(self.line_search, (int, np.integer)) or isinstance(self.line_search, bool)
                or self.line_search < 0):
            raise ValueError(f"line_search: expected an integer >= 0, got {self.line_search!r}")
        if self.step_rule not in STEP_RULES:
            raise ValueError(f"step_rule: expected one of {STEP_RULES}, got {self.step_rule!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule: expected one of {SCHEDULES}, got {self.schedule!r}")
        if not (np.isfinite(self.explore) and self.explore >= 0):
            raise ValueError(f"explore: expected a finite number >= 0, got {self.explore!r}")
        for name in ("beta", "dtheta", "tol", "schedule_decay", "max_step"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma: expected a discount in [0, 1], got {self.gamma!r}")
        if self.rollout == "mean" and self.particles != 1:
            raise ValueError("particles: mean rollouts are deterministic; use particles=1")


_INITIAL_EVALUATION = 2**32 - 1  # the "update" index of the initial policy's evaluation seeds


def _seeds(seed, update, count):
    """`count` independent 32-bit seeds for update `update` of a run seeded `seed`."""
    return [int(s) for s in np.random.SeedSequence([seed, update]).generate_state(count)]


class Trainer:
    """Alg. 2, one update at a time. State: the policy, the last model, the kept data."""

    def __init__(self, config, initial_params=None):
        self.config = config.resolved()
        self.domain = domains_lib.get(self.config.domain)
        self.policy = self.domain.make_policy(initial_params)
        self.model = None
        self.data = Transitions.empty(self.domain.n_state, self.policy.n_actions)
        self.update = 0

    # -- pieces ------------------------------------------------------------------------------

    def environment(self, start, seed):
        task_kwargs = {"random": seed, "start": start,
                       "time_limit": self.config.horizon * self.domain.control_timestep}
        return envs.load(self.domain.name, "navigate", task_kwargs=task_kwargs)

    def collect(self, seed):
        """Alg. 2 lines 5-7: N trajectories of the current policy, uniform starts."""
        env = self.environment("uniform", seed)
        rng = np.random.default_rng([seed, 1])  # apart from the env's RandomState(seed)
        return collect(env, self.domain, self.policy, self.config.trajectories,
                       explore=self.config.explore, rng=rng)

    def evaluate(self, policy, seed, episodes=1):
        """True return(s) of `policy` from the fixed start, and the transitions seen."""
        env = self.environment("fixed", seed)
        log = collect(env, self.domain, policy, episodes)
        returns = np.bincount(log.episode, weights=log.rewards)
        return float(returns.mean()), log

    def goal_distances(self, log):
        """Mean over `log`'s episodes of the true distance to the goal at the end and at the
        closest approach [m] (a USV cannot stop, so it passes the goal rather than reaching it)."""
        position = log.true_next[:, list(self.domain.position_index)]
        distance = np.linalg.norm(position - self.domain.goal, axis=1)
        episodes = np.unique(log.episode)
        final = [distance[log.episode == e][-1] for e in episodes]
        closest = [distance[log.episode == e].min() for e in episodes]
        return float(np.mean(final)), float(np.mean(closest))

    def fit(self, data, seed):
        """Het_Update (Alg. 1) warm-started from the last model, or a standard GP fit."""
        X, Y = data.inputs(), data.targets(self.config.target)
        if self.config.model == "het":
            model = HeteroscedasticGP(n_samples=self.config.n_samples, tol=self.config.tol,
                                      max_iter=self.config.max_iter, seed=seed,
                                      h_optimize=self.config.h_optimize)
        else:
            model = GP(seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)  # recorded in the metrics
            return model.fit(X, Y, init=self.model)

    def model_returns(self, model, params, seed):
        rng = np.random.default_rng(seed)
        return rollout_returns(
            model, self.policy, params, self.domain.start_state[None], self.config.horizon,
            self.domain.reward, gamma=self.config.gamma, mode=self.config.rollout,
            particles=self.config.particles, rng=rng, target=self.config.target)

    def one_step_errors(self, model, log):
        """Per-variable mean squared one-step error of the model mean against the TRUE next state."""
        mean, _ = model.predict(log.inputs())
        predicted = next_state_from_target(log.states, mean, self.config.target)
        return np.mean((predicted - log.true_next) ** 2, axis=0)

    # -- Alg. 2 ------------------------------------------------------------------------------

    def step(self):
        """One update of Alg. 2; returns (metrics row, this update's transitions)."""
        cfg, i = self.config, self.update
        collect_seed, model_seed, rollout_seed, eval_seed = _seeds(cfg.seed, i, 4)
        t0 = time.perf_counter()
        new = self.collect(collect_seed)
        data = self.data.concatenate(new) if cfg.accumulate else new
        t1 = time.perf_counter()
        model = self.fit(data, model_seed)
        t2 = time.perf_counter()
        theta = self.policy.params
        # One batched call: theta itself (the model return), then the 2d perturbations.
        evaluate_all = {}

        def evaluate(batch):
            eta = self.model_returns(model, np.vstack([theta[None], batch]), rollout_seed)
            evaluate_all["model_return"] = float(eta[0])
            return eta[1:]

        grad = central_difference_gradient(evaluate, theta, cfg.dtheta)
        beta = learning_rate(cfg.beta, i, cfg.schedule, cfg.schedule_decay)
        max_step = learning_rate(cfg.max_step, i, cfg.schedule, cfg.schedule_decay)
        step = parameter_step(grad, beta, max_step, cfg.step_rule)
        if cfg.line_search:
            step = line_search(lambda batch: self.model_returns(model, batch, rollout_seed),
                               theta, step, cfg.line_search)
        t3 = time.perf_counter()
        self.policy = self.policy.with_params(theta + step)
        true_return, heldout = self.evaluate(self.policy, eval_seed, cfg.heldout_episodes)
        errors = self.one_step_errors(model, heldout)
        final_distance, closest_distance = self.goal_distances(heldout)
        self.model, self.data, self.update = model, data if cfg.accumulate else self.data, i + 1
        row = dict(
            update=i + 1,
            true_return=true_return,
            final_distance=final_distance,
            closest_distance=closest_distance,
            model_return=evaluate_all["model_return"],
            grad_norm=float(np.linalg.norm(grad)),
            beta=beta,
            step_norm=float(np.linalg.norm(step)),
            collect_time=t1 - t0,
            fit_time=t2 - t1,
            gradient_time=t3 - t2,
            em_iterations=int(getattr(model, "n_iter_", 0)),
            em_converged=int(bool(getattr(model, "converged_", True))),
            model_mse=float(errors.mean()),
            n_train=len(data),
        )
        row.update({f"mse_{name}": float(e) for name, e in zip(self.domain.state_names, errors)})
        return row, new

    def initial_row(self):
        """Row 0 of the learning curve: the initial policy's true return."""
        _, _, _, eval_seed = _seeds(self.config.seed, _INITIAL_EVALUATION, 4)
        true_return, log = self.evaluate(self.policy, eval_seed, self.config.heldout_episodes)
        final_distance, closest_distance = self.goal_distances(log)
        return dict(update=0, true_return=true_return, final_distance=final_distance,
                    closest_distance=closest_distance)
