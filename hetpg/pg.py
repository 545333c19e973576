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
The schedule (fixed or Robbins-Monro) scales beta_i and max_step_i alike. "trust"
(``trust_region_step``, docs/notes/learner.md) steps along grad / |grad| only where the model
predicts an improvement at the new parameters (the best of the trust radius and its k - 1
halvings, else no step); the radius (<= max_step_i) doubles after an accepted step and halves
after a refused one and on garbage (a non-finite gradient or a model return beyond
ABSURD_FACTOR times the update's own episode returns), which also keeps the policy and refits
the next model cold. With ``momentum`` mu > 0 the trust rule's direction is not grad / |grad| but
the running average m_i = mu m_(i-1) + (1 - mu) grad_i / |grad_i| of the unit gradients
(``averaged_direction``; garbage updates leave m as it was): the model gradients of successive
updates are nearly uncorrelated in direction (consecutive steps' cosine -0.03 +- 0.61 over
the point grid's 28 trust-rule runs), so the average keeps what they share. Why usv needs the
normalized, line-searched, decaying step: its model gradients span orders of magnitude between
updates and cross a ridge of the return, so a fixed beta stalls or zig-zags (measurements in
docs/notes/learner.md).

Determinism and resumption: every random choice of update i comes from
``SeedSequence([seed, i])`` (environment seeds, model seed, rollout normals), never from a
stream that runs across updates, so a run resumed from the checkpoint of update i repeats
exactly what the uninterrupted run did.
"""

import collections
import dataclasses
import functools
import time
import warnings

import numpy as np

from hetpg import checks
from hetpg import domains as domains_lib
from hetpg.data import TARGETS, Transitions, collect, next_state_from_target
from hetpg.gp import (ESTIMATORS, GP, H_OPTIMIZE, LEVERAGE, SEARCHES, ConvergenceWarning,
                      HeteroscedasticGP)
from hetpg.rollout import MODES, check_mode, rollout_returns

MODELS = ("het", "gp")
SCHEDULES = ("fixed", "robbins-monro")
STEP_RULES = ("capped", "normalized", "trust")
LEARNER_ESTIMATOR = LEVERAGE
"""The learner's E-step estimator: the calibrated "leverage", the model's own default, chosen
by the Fig. 2 grid at N = 10 (issue 25; docs/notes/learner.md, "The estimator, chosen by the
grid"). Every run's config.json names its estimator; one written before the setting existed
reads as "paper" (hetpg.run_files.LEGACY_SETTINGS)."""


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
    checks.choice("schedule", schedule, SCHEDULES)
    return beta / (1.0 + update / decay)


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
    checks.choice("step_rule", rule, STEP_RULES)
    length = float(np.linalg.norm(grad))
    return np.zeros_like(grad) if length == 0.0 else grad * (max_step_i / length)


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


TRUST_GROW = 2.0
TRUST_SHRINK = 0.5
"""The trust region's radius grows by TRUST_GROW after a step the model accepted (up to
max_step_i) and shrinks by TRUST_SHRINK after a refused step and on garbage, so the steps
shrink where the model sees no improvement at any tried length (near its optimum). An earlier
version also asked the next update's model to confirm the last step; its models confirmed half
the steps far from the optimum and the radius random-walked to its floor (point N = 5, docs/
notes/learner.md)."""
TRUST_FLOOR = 1e-3
"""The radius never falls below TRUST_FLOOR * max_step."""
ABSURD_FACTOR = 10.0
"""A model return further than ABSURD_FACTOR times the largest |true return| of the update's own
training episodes from 0 is garbage (the model, not the policy, produced it)."""

def averaged_direction(direction, grad, momentum):
    """m = momentum * direction + (1 - momentum) * grad / |grad| (the trust rule's search
    direction with ``Config.momentum``); `direction` None (no average yet) gives grad / |grad|.
    grad: (d,), finite and not zero."""
    grad = np.asarray(grad, dtype=np.float64)
    length = float(np.linalg.norm(grad))
    if not (np.isfinite(length) and length > 0.0):
        raise ValueError(f"grad: expected a finite, non-zero gradient, got norm {length}")
    unit = grad / length
    return unit if direction is None else momentum * direction + (1.0 - momentum) * unit


TrustStep = collections.namedtuple("TrustStep", "step radius accepted garbage")
TrustStep.__doc__ = """What ``trust_region_step`` decided: the step (d,), the radius the next
update starts from, and the metrics flags: accepted (1 a step was taken) and garbage (1 the
gradient or a model return was non-finite or absurd)."""


def trust_region_step(evaluate, theta, grad, eta, radius, max_radius, k, bound):
    """The "trust" step rule: a step along grad / |grad| that the model must accept.

    evaluate: (k, d) parameter vectors -> (k,) model returns, called at most once.
    theta (d,), grad (d,); eta: the model returns already computed this update (theta and its
    perturbations; any non-finite or |eta| > bound is garbage); eta[0] is theta's. radius: the
    trust radius, kept (before and after) in [TRUST_FLOOR * max_radius, max_radius]. Tried:
    radius / 2^j, j = 0..k-1 (k >= 1); the longest of the best is taken only if its model
    return beats eta[0], and the next radius is TRUST_GROW times this one (at most max_radius);
    else no step and the radius shrinks by TRUST_SHRINK. Garbage: no step, the radius shrinks.
    A zero gradient: no step, the radius kept. Returns a TrustStep.
    """
    theta, grad = np.asarray(theta, np.float64), np.asarray(grad, np.float64)
    eta = np.asarray(eta, np.float64)

    def clamp(r):
        return min(max(r, TRUST_FLOOR * max_radius), max_radius)

    radius = clamp(radius)
    none = np.zeros_like(theta)
    if not (np.all(np.isfinite(grad)) and np.all(np.isfinite(eta))
            and np.all(np.abs(eta) <= bound)):
        return TrustStep(none, clamp(radius * TRUST_SHRINK), 0, 1)
    length = float(np.linalg.norm(grad))
    if length == 0.0:
        return TrustStep(none, radius, 0, 0)
    lengths = radius * 0.5 ** np.arange(max(int(k), 1))
    steps = lengths[:, None] * (grad / length)
    tried = np.asarray(evaluate(theta + steps), np.float64)
    tried = np.where(np.isfinite(tried) & (np.abs(tried) <= bound), tried, -np.inf)
    best = int(np.argmax(tried))
    if not tried[best] > eta[0]:
        return TrustStep(none, clamp(radius * TRUST_SHRINK), 0, 0)
    return TrustStep(steps[best], clamp(radius * TRUST_GROW), 1, 0)


def episode_returns(log):
    """The true return of each episode of Transitions `log` (the environment's rewards)."""
    return np.bincount(log.episode, weights=log.rewards)


def _setting(default, check, help):
    """A Config field: its default, its check (hetpg.checks) and its one-line help."""
    return dataclasses.field(default=default, metadata={"check": check, "help": help})


def _one_of(choices):
    check = functools.partial(checks.choice, choices=choices)
    check.choices = choices
    return check


@dataclasses.dataclass
class Config:
    """Every setting of a training run (written to config.json).

    A setting left None takes the domain's default (``hetpg.domains.Defaults``) when resolved;
    ``setting_default`` says what that is. Each field's metadata holds its check and help text,
    which the command line (hetpg.commands.train) reads too.
    """

    domain: str = _setting("usv", _one_of(domains_lib.NAMES), "suite domain")
    model: str = _setting("het", _one_of(MODELS),
                          "het: the heteroscedastic GP (Alg. 1); gp: a standard GP")
    trajectories: int = _setting(None, checks.positive_int, "N, trajectories per update")
    updates: int = _setting(None, checks.positive_int, "U, policy updates")
    seed: int = _setting(0, checks.non_negative_int,
                         "seed of every random draw (update i draws from SeedSequence([seed, i]))")
    beta: float = _setting(None, checks.positive_float, "learning rate of Eq. 5 (capped steps)")
    max_step: float = _setting(
        None, checks.positive_float,
        "L2 length of theta's change per update, scaled by the schedule like beta: the cap of a "
        "capped step, the length of every normalized step")
    step_rule: str = _setting(
        None, _one_of(STEP_RULES),
        "trust: a step along grad only where the model predicts an improvement (the best of "
        "a trust radius <= max_step and its halvings), none on garbage; the radius doubles "
        "after an accepted step and halves after a refused one (docs/notes/learner.md); "
        "capped: Eq. 5, beta grad cut to max_step; normalized: steps of length max_step along "
        "grad")
    line_search: int = _setting(
        None, checks.non_negative_int,
        "k > 0: also roll out the step halved up to k - 1 times through the model and keep the "
        "best; 0: take the step (trust: the lengths tried, at least 1)")
    schedule: str = _setting(None, _one_of(SCHEDULES),
                             "of beta and max_step: fixed, or rate / (1 + update / decay)")
    schedule_decay: float = _setting(None, checks.positive_float,
                                     "decay of the robbins-monro schedule")
    dtheta: float = _setting(None, checks.positive_float, "perturbation of Alg. 3")
    gamma: float = _setting(None, checks.discount, "discount of the model return")
    horizon: int = _setting(None, checks.positive_int, "T, control steps per episode")
    rollout: str = _setting(None, _one_of(MODES),
                            "model rollouts: mean (deterministic) or sample (common random "
                            "numbers)")
    particles: int = _setting(None, checks.positive_int,
                              "draws per start state of sample rollouts (mean: 1)")
    target: str = _setting("delta", _one_of(TARGETS),
                           "model targets: delta (s' - s) or absolute (s')")
    explore: float = _setting(
        None, checks.non_negative_float,
        "sd of data-collection action noise, a fraction of the action half-range")
    verify: bool = _setting(
        None, checks.flag,
        "trust: take a step the model accepted only if the new policy does no worse than the "
        "current one on a true episode from the fixed start with the run's fixed verification "
        "noise (one true episode per accepted step; a refused step halves the radius)")
    momentum: float = _setting(
        None, checks.non_negative_float,
        "trust: the search direction is the running average m = mu m + (1 - mu) grad / |grad| "
        "of the unit model gradients (mu in [0, 1); 0: grad itself; other rules: 0)")
    accumulate: bool = _setting(False, checks.flag,
                                "keep D_f across updates instead of Alg. 2 line 4's reset")
    n_samples: int = _setting(100, checks.positive_int, "M of Alg. 1")
    tol: float = _setting(1e-4, checks.positive_float, "EM tolerance on ||delta theta_f|| "
                          "(Sec. 3.1)")
    max_iter: int = _setting(
        None, checks.positive_int,
        "EM iterations per update (each fit is warm-started from the previous update's)")
    h_optimize: str = _setting("first", _one_of(H_OPTIMIZE),
                               "re-maximise the h-process evidence in the first or every E step")
    estimator: str = _setting(LEARNER_ESTIMATOR, _one_of(ESTIMATORS),
                              "how the heteroscedastic E step estimates the log noise: paper "
                              "(Alg. 1's sampled z) or leverage (exact, bias-corrected z with "
                              "its known noise; calibrated, see docs/notes/gp.md)")
    search: str = _setting("carried", _one_of(SEARCHES),
                           "how the EM's maximisations are computed: carried (a trust-region "
                           "ascent from the last one's curvature; docs/notes/refit-speed.md) or full "
                           "(L-BFGS-B every time)")
    heldout_episodes: int = _setting(1, checks.positive_int,
                                     "true-environment evaluation episodes per update")

    def resolved(self):
        """A copy with the domain's defaults filled in and every value checked."""
        checks.choice("domain", self.domain, domains_lib.NAMES)
        domain = domains_lib.get(self.domain)
        values = dataclasses.asdict(self)
        for name, value in values.items():
            if value is None and name in _DOMAIN_SETTINGS - {"momentum"}:
                values[name] = getattr(domain.defaults, name)
        if values["momentum"] is None:  # only the trust rule averages its direction
            values["momentum"] = (domain.defaults.momentum if values["step_rule"] == "trust"
                                  else 0.0)
        if values["particles"] is None:
            values["particles"] = (1 if values["rollout"] == "mean"
                                   else domain.defaults.sample_particles)
        if values["horizon"] is None:
            values["horizon"] = domain.horizon
        config = Config(**values)
        config.check()
        return config

    def check(self):
        """Raises hetpg.checks.SettingError naming the first bad setting."""
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if value is None:
                raise checks.SettingError(field.name, "a value (resolve the config first)", None)
            field.metadata["check"](field.name, value)
        check_mode(self.rollout, self.particles, mode_name="rollout")
        if not self.momentum < 1.0:
            raise checks.SettingError("momentum", "a value in [0, 1)", self.momentum)
        if self.momentum and self.step_rule != "trust":
            raise checks.SettingError("momentum", "0 unless step_rule is 'trust' (only its "
                                      "direction is averaged)", self.momentum)
        if self.verify and self.step_rule != "trust":
            raise checks.SettingError("verify", "step_rule 'trust' (only its steps are verified)",
                                      self.verify)
        if self.model == "het" and self.search == "carried" and self.h_optimize != "first":
            raise checks.SettingError(
                "search", "'full' with h_optimize 'every' (a carried search needs h_optimize "
                "'first')", self.search)


_DOMAIN_SETTINGS = {f.name for f in dataclasses.fields(domains_lib.Defaults)} - {"sample_particles"}
_unknown = _DOMAIN_SETTINGS - {f.name for f in dataclasses.fields(Config)}
if _unknown:
    raise TypeError(f"hetpg.domains.Defaults: {sorted(_unknown)} are not Config fields")


def setting_default(name):
    """What an unset setting `name` becomes, in words: one value, or one per domain."""
    if name == "horizon":
        return ", ".join(f"{d} {domains_lib.get(d).horizon}" for d in domains_lib.NAMES)
    if name == "particles":
        per_domain = ", ".join(f"{d} {domains_lib.get(d).defaults.sample_particles}"
                               for d in domains_lib.NAMES)
        return f"1 for mean rollouts, else {per_domain}"
    if name in _DOMAIN_SETTINGS:
        values = {d: getattr(domains_lib.get(d).defaults, name) for d in domains_lib.NAMES}
        if len(set(values.values())) == 1:
            return f"{next(iter(values.values()))}"
        return ", ".join(f"{d} {v}" for d, v in values.items())
    return f"{Config.__dataclass_fields__[name].default}"


_INITIAL_EVALUATION = 2**32 - 1  # the "update" index of the initial policy's evaluation seeds
_VERIFICATION = 2**32 - 2  # the "update" index of the verification episodes' seed (Config.verify)


UpdateSeeds = collections.namedtuple("UpdateSeeds", "collect model rollout evaluation")


def update_seeds(seed, update):
    """The four independent 32-bit seeds of update `update` (0-based: the update that makes
    policy update + 1) of a run seeded `seed`: data collection, model fit, rollout normals and
    the true evaluation."""
    return UpdateSeeds(*(int(s) for s in
                         np.random.SeedSequence([seed, update]).generate_state(4)))


class Trainer:
    """Alg. 2, one update at a time. State: the policy, the last model, the kept data."""

    def __init__(self, config, initial_params=None):
        self.config = config.resolved()
        self.domain = domains_lib.get(self.config.domain)
        self.policy = self.domain.make_policy(initial_params)
        self.model = None
        self.data = Transitions.empty(self.domain.n_state, self.policy.n_actions)
        self.update = 0
        self.radius = None  # the trust radius (step_rule "trust"); None: max_step at update 0
        self.verified = None  # the current policy's verification return (Config.verify), once
        # known (metrics column verified_return, which Trainer.restore reads back)
        self.warm = True  # False after a garbage model: the next fit starts cold, not from it
        self.direction = None  # the averaged unit gradient (Config.momentum), once there is one

    def restore(self, params, model, data, update, rows, direction=None):
        """The state after update `update` of a run (its checkpoint's params, model, data and
        averaged direction, and its metrics rows), as ``step`` left it."""
        self.policy = self.policy.with_params(params)
        self.direction = None if direction is None else np.array(direction, dtype=np.float64)
        self.model, self.data, self.update = model, data, update
        radius = rows[-1].get("trust_radius") if update > 0 else None
        self.radius = None if radius is None or not np.isfinite(radius) else float(radius)
        self.warm = not (update > 0 and rows[-1].get("step_garbage", 0) == 1)
        verified = rows[-1].get("verified_return") if update > 0 else None
        self.verified = None if verified is None or not np.isfinite(verified) else float(verified)

    # -- pieces ------------------------------------------------------------------------------

    def collect(self, seed, policy=None):
        """Alg. 2 lines 5-7: N trajectories of `policy` (default: the current one), uniform
        starts."""
        env = self.domain.make_env("uniform", seed, self.config.horizon)
        rng = np.random.default_rng([seed, 1])  # apart from the env's RandomState(seed)
        return collect(env, self.domain, self.policy if policy is None else policy,
                       self.config.trajectories, explore=self.config.explore, rng=rng)

    def update_transitions(self, update, params):
        """The transitions that update `update` (0-based) collected, its policy having had
        `params`: the same numbers ``step`` logged (its seeds depend on the update only)."""
        collect_seed = update_seeds(self.config.seed, update).collect
        return self.collect(collect_seed, self.policy.with_params(params))

    def evaluate(self, policy, seed, episodes=1):
        """True return(s) of `policy` from the fixed start, and the transitions seen."""
        env = self.domain.make_env("fixed", seed, self.config.horizon)
        log = collect(env, self.domain, policy, episodes)
        return float(episode_returns(log).mean()), log

    def goal_distances(self, log):
        """Mean over `log`'s episodes of the true distance to the goal at the end and at the
        closest approach [m] (a USV cannot stop, so it passes the goal rather than reaching it)."""
        position = log.true_next[:, list(self.domain.position_index)]
        distance = np.linalg.norm(position - self.domain.goal, axis=1)
        episodes = np.unique(log.episode)
        final = [distance[log.episode == e][-1] for e in episodes]
        closest = [distance[log.episode == e].min() for e in episodes]
        return float(np.mean(final)), float(np.mean(closest))

    def verification_return(self, params):
        """The true return of the policy with `params` on the run's verification episode: the
        fixed start and the same USBL noise every time (common random numbers), so two policies
        are compared on equal terms."""
        seed = update_seeds(self.config.seed, _VERIFICATION).evaluation
        return self.evaluate(self.policy.with_params(params), seed)[0]

    def verify(self, theta, step):
        """(step, 1, episodes) if the policy theta + step does no worse than theta on the
        verification episode, else (zero step, 0, episodes); episodes: the true episodes run."""
        episodes = 1
        if self.verified is None:
            self.verified = self.verification_return(theta)
            episodes += 1
        candidate = self.verification_return(theta + step)
        if candidate < self.verified:
            return np.zeros_like(step), 0, episodes
        self.verified = candidate
        return step, 1, episodes

    def fit(self, data, seed):
        """Het_Update (Alg. 1) warm-started from the last model, or a standard GP fit (also
        warm-started); cold after an update whose model was garbage (``warm``)."""
        X, Y = data.inputs(), data.targets(self.config.target)
        if self.config.model == "het":
            model = HeteroscedasticGP(n_samples=self.config.n_samples, tol=self.config.tol,
                                      max_iter=self.config.max_iter, seed=seed,
                                      h_optimize=self.config.h_optimize,
                                      search=self.config.search,
                                      estimator=self.config.estimator)
        else:
            model = GP(seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)  # recorded in the metrics
            return model.fit(X, Y, init=self.model if self.warm else None)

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
        collect_seed, model_seed, rollout_seed, eval_seed = update_seeds(cfg.seed, i)
        t0 = time.perf_counter()
        new = self.collect(collect_seed)
        data = self.data.concatenate(new) if cfg.accumulate else new
        t1 = time.perf_counter()
        model = self.fit(data, model_seed)
        t2 = time.perf_counter()
        theta = self.policy.params
        # One batched call: theta itself (the model return), then the 2d perturbations.
        evaluated = {}

        def evaluate(batch):
            eta = self.model_returns(model, np.vstack([theta, batch]), rollout_seed)
            evaluated["all"] = eta
            return eta[1:]

        grad = central_difference_gradient(evaluate, theta, cfg.dtheta)
        model_return = float(evaluated["all"][0])
        beta = learning_rate(cfg.beta, i, cfg.schedule, cfg.schedule_decay)
        max_step = learning_rate(cfg.max_step, i, cfg.schedule, cfg.schedule_decay)

        def searched(batch):  # the step lengths tried, through the same model and normals
            return self.model_returns(model, batch, rollout_seed)

        if cfg.step_rule == "trust":
            radius = max_step if self.radius is None else min(self.radius, max_step)
            averaged = None  # a zero or non-finite grad goes on as it is (no step; garbage)
            if cfg.momentum and np.all(np.isfinite(grad)) and np.any(grad):
                averaged = averaged_direction(self.direction, grad, cfg.momentum)
            bound = ABSURD_FACTOR * np.abs(episode_returns(new)).max()
            decision = trust_region_step(
                searched, theta, grad if averaged is None else averaged, evaluated["all"],
                radius, max_step, cfg.line_search, bound)
            step = decision.step
            self.radius, self.warm = decision.radius, not decision.garbage
            if averaged is not None and not decision.garbage:
                self.direction = averaged
            trust_row = dict(step_accepted=decision.accepted, step_garbage=decision.garbage)
            if cfg.verify:
                verified, episodes = -1, 0  # no step to verify
                if decision.accepted:
                    step, verified, episodes = self.verify(theta, step)
                    if not verified:  # refuted by the true episode: as a refused step
                        self.radius = max(radius * TRUST_SHRINK, TRUST_FLOOR * max_step)
                trust_row.update(step_verified=verified, verify_episodes=episodes,
                                 verified_return=(np.nan if self.verified is None
                                                  else self.verified))
            trust_row["trust_radius"] = self.radius
        else:
            step = parameter_step(grad, beta, max_step, cfg.step_rule)
            if cfg.line_search:
                step = line_search(searched, theta, step, cfg.line_search)
            trust_row = {}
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
            model_return=model_return,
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
            **trust_row,
        )
        row.update({f"mse_{name}": float(e) for name, e in zip(self.domain.state_names, errors)})
        return row, new

    def initial_row(self):
        """Row 0 of the learning curve: the initial policy's true return."""
        eval_seed = update_seeds(self.config.seed, _INITIAL_EVALUATION).evaluation
        true_return, log = self.evaluate(self.policy, eval_seed, self.config.heldout_episodes)
        final_distance, closest_distance = self.goal_distances(log)
        return dict(update=0, true_return=true_return, final_distance=final_distance,
                    closest_distance=closest_distance)
