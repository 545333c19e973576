"""The E step's estimators (``HeteroscedasticGP(estimator=...)``) as strategy objects.

Each estimator owns how the log-variance observations z are built from the f posterior at the
training inputs (Alg. 1 lines 4-7), the h-process noise (learned or known) and its fit, the
noise variance g it predicts at new inputs, and its defaults of ``h_optimize`` and
``h_restarts``. ``get(name)`` returns the one of each name.

* ``"paper"`` (``Paper``): Alg. 1 as the paper (and Kersting et al.) write it. z_i = log(1/M
  sum_j 0.5 (y_i - f_ij)^2) with f_ij ~ N(mu(x_i), v(x_i)), v the Eq. 1 predictive variance at
  the training inputs (k_g(x_i) included, as Kersting et al. sample the first GP's predictive
  distribution); the h-process learns a small noise of its own; g(x) = exp(mu_h(x)).
* ``"leverage"`` (``Leverage``): w_i = (y_i - mu_i)^2 + s_i^2, the exact expectation of (y_i -
  f_i)^2 under the f posterior (latent mean mu_i, variance s_i^2; no sampling). Under the model
  y_i - mu_i ~ N(0, g_i - s_i^2), so w_i = g_i (rho_i u^2 + 1 - rho_i), u ~ N(0, 1), rho_i = 1 -
  s_i^2 / g_i: z_i = log w_i - b(rho_i) is unbiased for log g_i with the known variance v(rho_i)
  (``leverage_moments``; b(1) = -1.2704 and v(1) = pi^2/2 are the log-chi-square bias and
  variance, as in Yuan & Wahba 2004). The h-process is a GP on these z with that known noise
  (the last entry of theta_h records the log of its root mean square); g(x) = exp(mu_h(x) +
  var_h(x) / 2), the log-normal mean. Its calibration: docs/notes/gp.md.
"""

import dataclasses
import functools

import numpy as np

from hetpg.gp import box
from hetpg.gp.evidence import Evidence
from hetpg.gp.linalg import Posterior
from hetpg.gp.search import Stopping, ascend, maximise

__all__ = ["ESTIMATORS", "LEVERAGE", "PAPER", "HSearch", "Leverage", "Paper", "get",
           "leverage_moments"]

LEVERAGE, PAPER = "leverage", "paper"
ESTIMATORS = (LEVERAGE, PAPER)
"""The values of ``HeteroscedasticGP(estimator=...)``."""

Z_FLOOR = 1e-12
"""Floor of the empirical variance inside the log of Alg. 1 line 7 (standardised units)."""

MIN_Z_NOISE_VARIANCE = 1e-6
"""Floor of the known noise variance v(rho) of z (log units): rho -> 0 gives v -> 0."""

_LEVERAGE_MIN_GAP = 1e-12
"""1 - rho below this counts as rho = 1 in leverage_moments."""


@functools.lru_cache(maxsize=4)
def _leverage_table(points=601):
    """Grid x = log(1 - rho) (points,) from log(_LEVERAGE_MIN_GAP) to 0, and E, Var of
    log(rho u^2 + 1 - rho), u ~ N(0, 1), on it; the last entries are rho = 1.

    E f(u^2) = int_0^inf f(s^2) 2 phi(s) ds, and with s = exp(t) the integrand is smooth and
    decays doubly exponentially as t -> inf and like t e^t as t -> -inf: the trapezoid rule on
    t in [-40, 4] with 4001 nodes is exact to ~1e-12 (b(1) = digamma(1/2) + log 2 =
    -1.2703628454614782, v(1) = pi^2 / 2). The grid is uniform in log(1 - rho) because b and v
    change fastest as rho -> 1.
    """
    t = np.linspace(-40.0, 4.0, 4001)
    weights = 2.0 * np.exp(t - 0.5 * np.exp(2.0 * t)) / np.sqrt(2.0 * np.pi) * (t[1] - t[0])
    weights[[0, -1]] *= 0.5
    x = np.linspace(np.log(_LEVERAGE_MIN_GAP), 0.0, points)
    gap = np.r_[np.exp(x), 0.0]  # 1 - rho, the last rho = 1
    with np.errstate(divide="ignore"):
        logs = np.logaddexp(np.log1p(-gap)[:, None] + 2.0 * t[None, :], np.log(gap)[:, None])
    mean = logs @ weights
    return x, mean, np.maximum((logs - mean[:, None]) ** 2 @ weights, 0.0)


def leverage_moments(rho):
    """b(rho) = E log(rho u^2 + 1 - rho) and v(rho) = Var of it, u ~ N(0, 1), for rho: array in
    [0, 1] (clipped), interpolated in log(1 - rho) on a 601-point table (error < 1e-3)."""
    x, mean, var = _leverage_table()
    gap = np.maximum(1.0 - np.clip(rho, 0.0, 1.0), _LEVERAGE_MIN_GAP)
    at_one = gap <= _LEVERAGE_MIN_GAP
    xq = np.log(gap)
    b = np.where(at_one, mean[-1], np.interp(xq, x, mean[:-1]))
    v = np.where(at_one, var[-1], np.interp(xq, x, var[:-1]))
    return b, v


@dataclasses.dataclass(frozen=True)
class HSearch:
    """How one E step maximises the h-process evidence of one output.

    optimizer: "L-BFGS-B", "CG", or None (no maximisation in this E step); restarts: random
    restarts of a full maximisation, drawn from rng; stopping: the ``Stopping`` of a carried
    search (``hetpg.gp.search.ascend``), or None for a full one (``maximise``); jitter,
    max_jitter, output: as for ``hetpg.gp.evidence.Evidence``.
    """

    optimizer: str | None
    restarts: int
    rng: np.random.Generator
    stopping: Stopping | None
    jitter: float
    max_jitter: float
    output: int


class Paper:
    """Alg. 1's E step: sampled z, an h-process with a learned noise, g = exp(mu_h)."""

    name = PAPER
    h_optimize = "every"
    h_restarts = 0

    def observations(self, y, mean, latent, noise, base):
        """Alg. 1 lines 6-7: z (n,) from y, the latent posterior mean and variance and the K_g
        diagonal noise at the training inputs (each (n,)), base: (n, M) N(0, 1) draws; and the
        known noise of z, (n,) zeros (the h-process learns its own)."""
        samples = mean[:, None] + np.sqrt(latent + noise)[:, None] * base
        z = np.log(np.maximum(np.mean(0.5 * (y[:, None] - samples) ** 2, axis=1), Z_FLOOR))
        return z, np.zeros_like(z)

    def fit_h(self, X, z, z_noise, theta_h, factor, curvature, search):
        """Maximise the h-process evidence (Eq. 6 on standardised z: (n,) with a learned noise)
        from theta_h: (d + 2,) as `search` says. factor: a Posterior at theta_h (its K_h +
        sigma_n^2 I does not depend on z) that conditioning reuses where nothing is maximised;
        curvature: the (d + 2, d + 2) one a carried search starts from. Returns theta_h, the
        factor (None: build one) and the curvature to carry on."""
        if search.optimizer is None:
            return theta_h, factor, curvature
        evidence = Evidence(X, z, box.bounds(X.shape[1], True, box.LOG_H_NOISE_BOUNDS),
                            learn_noise=True, jitter=search.jitter, max_jitter=search.max_jitter,
                            output=search.output)
        if search.stopping is not None:
            point, curvature = ascend(evidence, theta_h, curvature, stopping=search.stopping,
                                      keep_factor=True)
            return point.theta, Posterior.from_point(point, X, z), curvature
        theta_h, _ = maximise(evidence, theta_h, method=search.optimizer,
                              n_restarts=search.restarts, rng=search.rng)
        return theta_h, None, curvature

    def h_noise(self, theta_h, z_noise):
        """The h-process noise variance (standardised z units): its learned sigma_n^2."""
        return np.exp(2.0 * theta_h[-1])

    def log_noise(self, log_mean, log_var):
        """log g at new inputs from the h-process' predictive mean and variance of log g
        (each (k, m)): Eq. 4's posterior mean."""
        return log_mean

    def valid_z_noise(self, z_noise):
        """Whether z_noise (n, m) can be this estimator's noise of z: any (it is not used)."""
        return True


class Leverage:
    """The exact, bias-corrected z with its known noise, g the log-normal mean."""

    name = LEVERAGE
    h_optimize = "first"
    h_restarts = 4
    """Restarts of cold fits: the known-noise evidence has flat local optima (docs/notes/gp.md)."""

    def observations(self, y, mean, latent, noise, base):
        """z (n,) = log w - b(rho) and its known noise variance v(rho) (n,), floored, from y,
        the latent posterior mean and variance and the K_g diagonal noise (each (n,)); base
        is not used (no sampling)."""
        w = (y - mean) ** 2 + latent
        bias, variance = leverage_moments(1.0 - latent / noise)
        return np.log(np.maximum(w, Z_FLOOR)) - bias, np.maximum(variance, MIN_Z_NOISE_VARIANCE)

    def fit_h(self, X, z, z_noise, theta_h, factor, curvature, search):
        """Maximise the evidence of the h-process (Eq. 6 on standardised z: (n,) with the known
        noise z_noise: (n,), standardised) over theta_h[:d + 1] with a full search and
        `search.restarts`, whatever the search; theta_h[d + 1] records the log of the noise's
        root mean square. Returns theta_h, None (the noise moves with z: a new factor every
        call) and the curvature unchanged."""
        d = X.shape[1]
        theta_h = np.array(theta_h, dtype=float)
        if search.optimizer is not None:
            evidence = Evidence(X, z, box.bounds(d, False), learn_noise=False,
                                fixed_noise=z_noise, jitter=search.jitter,
                                max_jitter=search.max_jitter, output=search.output)
            theta_h[:d + 1], _ = maximise(evidence, theta_h[:d + 1], method=search.optimizer,
                                          n_restarts=search.restarts, rng=search.rng)
        theta_h[d + 1] = 0.5 * np.log(np.mean(z_noise))
        return theta_h, None, curvature

    def h_noise(self, theta_h, z_noise):
        """The h-process noise variance (standardised z units): the known noise of z."""
        return z_noise

    def log_noise(self, log_mean, log_var):
        """log g at new inputs: the log of the log-normal mean exp(mu_h + var_h / 2)."""
        return log_mean + 0.5 * log_var

    def valid_z_noise(self, z_noise):
        """Whether z_noise (n, m) can be the known noise of z: a variance > 0."""
        return bool(np.all(z_noise > 0))


_BY_NAME = {PAPER: Paper(), LEVERAGE: Leverage()}


def get(name):
    """The estimator called `name` (one of ``ESTIMATORS``); ValueError naming ``estimator``."""
    if not isinstance(name, str) or name not in _BY_NAME:
        raise ValueError(f"estimator must be one of {ESTIMATORS}; got {name!r}")
    return _BY_NAME[name]
