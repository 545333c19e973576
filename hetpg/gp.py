"""Exact Gaussian processes and the most-likely heteroscedastic GP (Kersting et al.).

Two models with a scikit-learn-like interface::

    gp = GP().fit(X, Y)                     # X: (n, d), Y: (n,) or (n, m)
    mean, var = gp.predict(Xs)              # (k,) or (k, m); var includes the noise
    hgp = HeteroscedasticGP(seed=0).fit(X, Y, init=previous_model)
    mean, var = hgp.predict(Xs)             # Eq. 1
    hgp.noise_variance(Xs)                  # g(x*) = exp(mu_h(x*))
    same = from_state(hgp.state())          # arrays + JSON scalars, no pickle (see below)

Every output column is an independent GP with its own hyperparameters (paper Sec. 2: "the
analysis can be replicated for each additional dimension"). The kernel, the evidence (Eq. 6)
and its gradient, the Cholesky factorisation with escalating jitter, its maximisation and the
conditioning live in ``hetpg.kernels``; this module holds the models: validation,
standardisation, the hyperparameter box, warm starts and the EM.

Standardisation. ``fit`` standardises every input column and every output column with the
training mean and (population, ddof=0) standard deviation; a column whose standard deviation is
below ``STD_FLOOR`` is only centred. All hyperparameters live in these standardised units.
``predict``, ``noise_variance`` and ``log_marginal_likelihood`` return the user's (original)
units: for output j, ``lml_original = lml_standardised - n log(std_y_j)`` (the Jacobian of the
affine map), which is what scikit-learn reports on the unscaled targets.

Hyperparameter layout (natural logarithms, standardised units), one row per output:

* ``GP.hyperparameters_``: (m, d + 2) = ``[log l_1 .. log l_d, log sigma_f, log sigma_n]``;
* ``HeteroscedasticGP.f_hyperparameters_``: (m, d + 1) = ``[log l_1 .. log l_d, log sigma_f]``
  (the f-process has no homoscedastic noise; its noise is ``K_g``);
* ``HeteroscedasticGP.h_hyperparameters_``: (m, d + 2), same layout as ``GP``: the h-process is
  a standard GP fitted to the log-variance observations ``z`` (standardised per output too),
  with its own small noise for numerical stability (Sec. 2.2).

These arrays are plain numpy arrays; assigning to them re-conditions the model (Cholesky factors
are recomputed), so ``gp.hyperparameters_ = theta`` is a supported way to set them.

Numerics. A fixed ``jitter`` (default 1e-10, standardised units, like scikit-learn's ``alpha``)
is always added to the diagonal and escalates up to ``max_jitter`` (default 1e-4) when the
Cholesky factorisation fails (``hetpg.kernels.cholesky``).

Heteroscedastic EM (Alg. 1). Two estimators of the log-variance observations z, chosen by
``estimator``:

* ``"paper"``: Alg. 1 as the paper (and Kersting et al.) write it. The E step samples
  ``f_ij ~ N(mu(x_i), v(x_i))`` with ``v`` the Eq. 1 predictive variance at the training inputs
  (it includes ``k_g(x_i)``, as in Kersting et al., who sample the predictive distribution of
  the first GP), ``z_i = log(1/M sum_j 0.5 (y_i - f_ij)^2)``, and the h-process learns a small
  noise of its own; ``g(x) = exp(mu_h(x))``.
* ``"leverage"`` (the default): each z_i is the log of one squared residual in disguise, so it
  carries log-chi-square noise that the paper's h-process interpolates (held-out NLPD on the
  motorcycle data 15.6 +- 11.0 against the standard GP's 4.58; ``docs/notes/gp.md``). Here
  ``w_i = (y_i - mu_i)^2 + s_i^2`` is the exact expectation of ``(y_i - f_i)^2`` under the f
  posterior (latent mean mu_i, variance s_i^2; no sampling). Under the model, ``y_i - mu_i ~
  N(0, g_i - s_i^2)``, so ``w_i = g_i (rho_i u^2 + 1 - rho_i)`` with ``u ~ N(0, 1)`` and
  ``rho_i = 1 - s_i^2 / g_i``: z_i = log w_i - b(rho_i) is unbiased for log g_i and has the
  known variance v(rho_i), with ``b(rho) = E log(rho u^2 + 1 - rho)`` and ``v(rho) = Var log(rho
  u^2 + 1 - rho)`` (``b(1) = -1.2704`` and ``v(1) = pi^2/2``: the log-chi-square bias and
  variance, as in Yuan & Wahba 2004). The h-process is a GP on these z with that known
  heteroscedastic noise (not a learned one; the last entry of ``h_hyperparameters_`` records
  the log of its mean sd), its hyperparameters maximised with ``h_restarts`` extra random
  starts, and the noise variance predicted is the log-normal mean ``g(x) = exp(mu_h(x) +
  var_h(x) / 2)`` (K_g at the training inputs stays ``exp(mu_h(x_i))``). The standard-normal base draws are
taken ONCE per fit from the seed (common random numbers), so the EM map is a deterministic
function of the hyperparameters: it can reach a fixed point and the ``tol`` stopping rule of
Sec. 3.1 is meaningful instead of being defeated by Monte-Carlo noise. Each output runs its own
EM; the model has converged when every output's ``||theta_f(t) - theta_f(t-1)||_2 < tol``,
i.e. when the maximum over outputs is below ``tol``. An output that has converged is frozen
while the others continue. The E step's biases and the EM's convergence speed, as measured, are
in ``docs/notes/gp.md``.

``optimizer=None`` means no hyperparameter is optimised, in both models: ``GP`` keeps its
starting hyperparameters; ``HeteroscedasticGP`` keeps its starting theta_f and theta_h and
makes one E step (z from the starting f-process, the h-process conditioned on that z), after
which ``||delta theta_f|| = 0`` meets the stopping rule.

Supported input range. Training ``X`` and ``Y`` must satisfy ``|value| <= MAX_ABS_VALUE``
(1e150), so that the standardisation's sum of squares cannot overflow (for any n below 4e7);
query inputs ``Xs`` must lie within ``MAX_STANDARDISED_INPUT`` (1e100) training standard
deviations of the training mean in every column, so that the kernel's squared distances stay
finite at every length scale above 1e-50 (the box allows 1e-3). Beyond about 40 length
scales the kernel is exactly 0 anyway, so within the box the bound changes no prediction.
Values outside these ranges raise a ValueError naming ``X``, ``Y`` or ``Xs``.

Saved state. ``model.state()`` is the documented, versioned description of a fitted model
independent of its private attributes: a flat dict whose values are numpy arrays (float64 or
int64, never object arrays) or JSON scalars (str, int, float, bool, None). A checkpoint stores
the arrays in an ``.npz`` (read back with ``allow_pickle=False``) and the rest as JSON;
``from_state(state)`` rebuilds the fitted model, recomputing its Cholesky factors from the data
and hyperparameters, and predicts, evaluates and warm-starts bit for bit as the original.
``STATE_VERSION`` is bumped whenever this layout changes; ``from_state`` reads versions 1 and 2
(version 1 lacks ``search`` and the curvatures) and refuses others.
n training points, d inputs, m outputs; "standardised" as above:

=====================  =========  ===============================================================
key                    value      meaning
=====================  =========  ===============================================================
``format``             str        ``"hetpg.gp"`` (``STATE_FORMAT``)
``version``            int        ``STATE_VERSION`` (2)
``class``              str        ``"GP"`` or ``"HeteroscedasticGP"``
constructor arguments  scalars    every ``__init__`` argument by name; ``seed`` an int or None
``X``                  (n, d)     standardised training inputs (float64)
``Y``                  (n, m)     standardised training targets (float64)
``x_mean, x_std``      (d,)       input standardisation (std > 0; 1 for constant columns)
``y_mean, y_std``      (m,)       target standardisation (std > 0)
``y_was_1d``           bool       Y was (n,): outputs are returned as (k,) and floats
GP only:
``hyperparameters``    (m, d+2)   ``hyperparameters_``
HeteroscedasticGP only:
``f_hyperparameters``  (m, d+1)   ``f_hyperparameters_``
``h_hyperparameters``  (m, d+2)   ``h_hyperparameters_``
``z``                  (n, m)     ``z_``, the last E step's log-variance observations
``z_mean, z_std``      (m,)       the standardisation of z the h-process is conditioned on
``n_iter_per_output``  (m,) int   ``n_iter_per_output_``
``delta_theta``        (m,)       ``delta_theta_``
``n_iter``             int        ``n_iter_`` (= max of ``n_iter_per_output``)
``converged``          bool       ``converged_``
``f_curvature``        (m, d+1,   per output, the -Hessian estimate (BFGS) of the f-process
                       d+1)       evidence a warm start carries over (``search="carried"``); a
                                  zero matrix: none
``h_curvature``        (m, d+2,   the same for the h-process evidence
                       d+2)
=====================  =========  ===============================================================

Pickling still works (checkpoints written before the state existed are pickles), but nothing
depends on it.

Only numpy and scipy (through ``hetpg.kernels``) are used; no global state is changed (BLAS
threads included).
"""

import dataclasses
import functools
import numbers
import warnings

import numpy as np

from hetpg.kernels import (DEFAULT_JITTER, DEFAULT_MAX_JITTER, OPTIMIZERS, Evidence, Posterior,
                           Stopping)

__all__ = ["GP", "HeteroscedasticGP", "ConvergenceWarning", "from_state", "ESTIMATORS",
           "SEARCHES", "LEVERAGE", "PAPER", "STATE_FORMAT", "STATE_VERSION", "leverage_moments"]

STATE_FORMAT = "hetpg.gp"
"""The ``format`` entry of every ``state()``."""

STATE_VERSION = 2
"""The layout version of ``state()`` (module docstring); bumped whenever the layout changes.
``from_state`` also reads version 1 (no ``search``, no curvatures: ``search="carried"``, none
carried)."""

MAX_ABS_VALUE = 1e150
"""Largest |value| of training X and Y: their standardisation (a sum of squares) stays finite."""

MAX_STANDARDISED_INPUT = 1e100
"""Largest |(x - mean) / std| of a query input: squared distances over length scales down to
1e-50 stay finite (float64 overflows at 1.8e308)."""

STD_FLOOR = 1e-12
"""Standard deviations below this are replaced by 1 when standardising (constant columns)."""

# Box constraints (log space, standardised units) keep the evidence maximisation well posed:
# length scales from 1e-3 to 1e5 data std (as scikit-learn: an irrelevant input can switch
# itself off), signal std within [1e-3, 1e2], a strictly positive noise.
LOG_LENGTH_BOUNDS = (np.log(1e-3), np.log(1e5))
LOG_SIGNAL_BOUNDS = (np.log(1e-3), np.log(1e2))
LOG_NOISE_BOUNDS = (np.log(1e-4), np.log(1e1))
LOG_H_NOISE_BOUNDS = (np.log(1e-2), np.log(1e1))
"""h-process noise std >= 1e-2 (in standardised z units): "small noise for stability", Sec. 2.2."""

Z_FLOOR = 1e-12
"""Floor of the empirical variance inside the log of Alg. 1 line 7 (standardised units)."""

NOISE_VARIANCE_FLOOR = 1e-8
"""Floor on the diagonal of K_g in the M step, equal to the smallest homoscedastic noise."""

H_OPTIMIZE = ("first", "every")
"""The values of ``HeteroscedasticGP(h_optimize=...)``."""

LEVERAGE, PAPER = "leverage", "paper"
ESTIMATORS = (LEVERAGE, PAPER)
"""The values of ``HeteroscedasticGP(estimator=...)`` (module docstring)."""

_ESTIMATOR_DEFAULTS = {"leverage": ("first", 4), "paper": ("every", 0)}
"""Per estimator, what h_optimize=None and h_restarts=None become."""

MIN_Z_NOISE_VARIANCE = 1e-6
"""Floor of the known noise variance v(rho) of z (log units): rho -> 0 gives v -> 0."""

SEARCHES = ("carried", "full")
"""The values of ``HeteroscedasticGP(search=...)``: how the EM's maximisations are computed."""

# How exactly search="carried" solves the EM's maximisations (see the class docstring); gains
# are per data point. Tuned on the learner's refits (docs/notes/refit-speed.md).
M_STEP = Stopping(rel_step_tol=0.1, gain_tol=1e-5, gain_floor=1e-8)
"""An M step may stop when its next step is below 10 % of the distance it moved (or tol / 10,
set per fit) and the gain it leaves below 1e-5 per point: a tighter M step only refines a point
the next E step moves on from."""

FINAL_GAIN_TOL = 1e-6
"""Per point, the gain the last M step that max_iter allows may leave."""

H_STEP = Stopping(rel_step_tol=0.1, gain_tol=1e-6, gain_floor=1e-9, start_gain_tol=1e-6,
                  flat_gain=1e-9)
"""The h-process maximisation: theta_h is held for a whole fit (h_optimize="first") and sets
the EM's fixed point, and a direction flat in its evidence need not be flat in mu_h, so it is
solved tighter than an M step (measured: a converged warm refit's evidence moved by 1e-3 per
point with the M step's tolerances)."""

_DEFAULT_START = {"log_length": 0.0, "log_signal": 0.0, "log_noise": 0.5 * np.log(0.1)}
_OPTIMIZERS = OPTIMIZERS + (None,)

_Posterior = Posterior  # the name pickles written before hetpg.kernels existed refer to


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


class ConvergenceWarning(UserWarning):
    """The heteroscedastic EM stopped at ``max_iter`` before ``||delta theta_f|| < tol``."""


# ----------------------------------------------------------------------------------------------
# Validation


def _as_inputs(X, name="X", n_features=None):
    """Return X as a float (n, d) array or raise ValueError naming the argument."""
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array of shape (n, d); got shape {X.shape}")
    if n_features is not None and X.shape[1] != n_features:
        raise ValueError(
            f"{name} must have {n_features} columns (the number of training features); "
            f"got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{name} contains NaN or inf")
    return X


def _largest_excess(A, limit, scale=1.0):
    """None if every |A| / scale <= limit, else (largest |A| / scale, its column).

    The comparison is made as |A| > limit * scale, so huge values are refused without
    overflowing (and warning) first.
    """
    magnitude = np.abs(A)
    if not np.any(magnitude > limit * scale):
        return None
    with np.errstate(over="ignore"):
        worst = np.max(magnitude / scale, axis=0)
    column = int(np.argmax(worst))
    return worst[column], column


def _check_training_magnitude(A, name):
    """Refuse training values A: (n, p) whose standardisation would overflow."""
    excess = _largest_excess(A, MAX_ABS_VALUE)
    if excess is not None:
        raise ValueError(
            f"{name} has values of magnitude up to {excess[0]:.3g} (column {excess[1]}); "
            f"supported are |{name}| <= {MAX_ABS_VALUE:.0e} (larger values overflow the "
            f"standardisation)")


def _as_training_data(X, Y):
    """Validate training data; return X (n, d), Y (n, m) and whether Y was 1-D."""
    X = _as_inputs(X, "X")
    Y = np.asarray(Y, dtype=float)
    if Y.ndim not in (1, 2):
        raise ValueError(f"Y must have shape (n,) or (n, m); got shape {Y.shape}")
    if Y.shape[0] != X.shape[0]:
        raise ValueError(
            f"X and Y must have the same number of rows; got X {X.shape} and Y {Y.shape}")
    if not np.all(np.isfinite(Y)):
        raise ValueError("Y contains NaN or inf")
    if X.shape[0] < 2:
        raise ValueError(f"at least 2 training points are needed; got {X.shape[0]}")
    if X.shape[1] < 1 or (Y.ndim == 2 and Y.shape[1] < 1):
        raise ValueError(f"X and Y need at least one column; got X {X.shape} and Y {Y.shape}")
    _check_training_magnitude(X, "X")
    _check_training_magnitude(Y[:, None] if Y.ndim == 1 else Y, "Y")
    return X, (Y[:, None] if Y.ndim == 1 else Y), Y.ndim == 1


def _as_hyperparameters(theta, n_outputs, n_params, name):
    """Return theta as a finite (m, p) float array (a (p,) vector is broadcast to all outputs)."""
    theta = np.array(theta, dtype=float)
    if theta.ndim == 1:
        theta = np.tile(theta, (n_outputs, 1))
    if theta.shape != (n_outputs, n_params):
        raise ValueError(
            f"{name} must have shape ({n_outputs}, {n_params}) or ({n_params},); "
            f"got shape {theta.shape}")
    if not np.all(np.isfinite(theta)):
        raise ValueError(f"{name} contains NaN or inf")
    return theta


def _check_settings(optimizer, n_restarts, jitter, max_jitter):
    """Validate the constructor arguments both models share."""
    if optimizer not in _OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {_OPTIMIZERS}; got {optimizer!r}")
    if not (np.isfinite(jitter) and jitter >= 0):
        raise ValueError(f"jitter must be a finite number >= 0; got {jitter}")
    if not (np.isfinite(max_jitter) and max_jitter >= 0):
        raise ValueError(f"max_jitter must be a finite number >= 0; got {max_jitter}")
    if int(n_restarts) != n_restarts or n_restarts < 0:
        raise ValueError(f"n_restarts must be an integer >= 0; got {n_restarts}")


def _standardiser(A):
    """Column means and floored standard deviations of A: (p,), (p,)."""
    mean = A.mean(axis=0)
    std = A.std(axis=0)
    return mean, np.where(std > STD_FLOOR, std, 1.0)


def _bounds(d, learn_noise, noise_bounds=LOG_NOISE_BOUNDS):
    """The box of theta for d inputs: [log l (d), log sigma_f] (+ [log sigma_n])."""
    bounds = [LOG_LENGTH_BOUNDS] * d + [LOG_SIGNAL_BOUNDS]
    return bounds + [noise_bounds] if learn_noise else bounds


def _default_start(d, learn_noise):
    """The starting theta of a cold fit: unit length scales and signal, noise variance 0.1."""
    start = np.r_[np.full(d, _DEFAULT_START["log_length"]), _DEFAULT_START["log_signal"]]
    return np.r_[start, _DEFAULT_START["log_noise"]] if learn_noise else start


# ----------------------------------------------------------------------------------------------
# Models


class _Standardised:
    """Shared fit/predict bookkeeping: standardisation, output shapes and the evidence report.

    Subclasses define ``_evidence(j)``: the Eq. 6 problem (hetpg.kernels.Evidence) of output j
    at the fitted noise.
    """

    def _set_data(self, X, Y):
        X, Y, self._y_was_1d = _as_training_data(X, Y)
        self._x_mean, self._x_std = _standardiser(X)
        self._y_mean, self._y_std = _standardiser(Y)
        self._X = (X - self._x_mean) / self._x_std
        self._Y = (Y - self._y_mean) / self._y_std
        self.n_features_in_ = X.shape[1]
        self.n_outputs_ = Y.shape[1]

    def _check_fitted(self):
        if getattr(self, "_posteriors", None) is None:
            raise ValueError(
                f"this {type(self).__name__} is not fitted yet: call fit(X, Y) before using it")

    def _query(self, Xs):
        """Xs: (k, d) validated and standardised (see the module's supported input range)."""
        self._check_fitted()
        centred = _as_inputs(Xs, "Xs", self.n_features_in_) - self._x_mean
        excess = _largest_excess(centred, MAX_STANDARDISED_INPUT, self._x_std)
        if excess is not None:
            raise ValueError(
                f"Xs has values {excess[0]:.3g} training standard deviations from the training "
                f"mean (column {excess[1]}); supported are at most {MAX_STANDARDISED_INPUT:.0e} "
                f"(farther ones overflow the kernel's squared distances)")
        return centred / self._x_std

    def _training_inputs(self):
        """The training inputs in user units, (n, d), as the standardised ones map back."""
        return self._X * self._x_std + self._x_mean

    def _noise_of(self, model):
        """A fitted HeteroscedasticGP's noise variance at our training inputs, (n, m), in our
        standardised target units: how a warm start carries K_g over."""
        X = self._training_inputs()
        return model.noise_variance(X, y_scale=self._y_std).reshape(len(X), -1)

    def _shape_output(self, A):
        """(k, m) -> (k,) if Y was 1-D."""
        return A[:, 0] if self._y_was_1d else A

    def _shape_per_output(self, a):
        return float(a[0]) if self._y_was_1d else a

    # -- saved state (module docstring) ---------------------------------------------------------

    def state(self):
        """The fitted model as a flat dict of numpy arrays and JSON scalars, in the layout of
        the module docstring (version ``STATE_VERSION``); ``from_state`` rebuilds the model.

        The arrays are copies. Raises ValueError if the model is not fitted, or if its ``seed``
        is not an int or None (a numpy.random.Generator's stream position cannot be saved).
        """
        self._check_fitted()
        state = {"format": STATE_FORMAT, "version": STATE_VERSION, "class": self._STATE_CLASS}
        for name, kind in self._STATE_SETTINGS:
            state[name] = _setting_to_state(kind, getattr(self, name))
        state.update(X=self._X, Y=self._Y, x_mean=self._x_mean, x_std=self._x_std,
                     y_mean=self._y_mean, y_std=self._y_std, y_was_1d=bool(self._y_was_1d))
        state.update(self._fitted_state())
        return {key: np.array(value, dtype=np.int64 if value.dtype.kind in "iu" else np.float64)
                if isinstance(value, np.ndarray) else value for key, value in state.items()}

    def _restore_data(self, values):
        """Set the training data and standardisation from validated state values."""
        self._X, self._Y = values["X"], values["Y"]
        self._x_mean, self._x_std = values["x_mean"], values["x_std"]
        self._y_mean, self._y_std = values["y_mean"], values["y_std"]
        self._y_was_1d = values["y_was_1d"]
        self.n_features_in_, self.n_outputs_ = self._X.shape[1], self._Y.shape[1]

    def _log_marginal_likelihood(self, theta, eval_gradient):
        """Eq. 6 of every output at theta: (m, p), in original units; see the public method."""
        lml = np.empty(self.n_outputs_)
        grad = np.empty_like(theta)
        for j in range(self.n_outputs_):
            lml[j], g = self._evidence(j).value_and_grad(theta[j], eval_gradient)
            if eval_gradient:
                grad[j] = g
        lml = lml - self._X.shape[0] * np.log(self._y_std)
        if eval_gradient:
            return self._shape_per_output(lml), (grad[0] if self._y_was_1d else grad)
        return self._shape_per_output(lml)


class GP(_Standardised):
    """Exact GP regression, one independent GP per output column.

    Parameters
    ----------
    optimizer : "L-BFGS-B" (default), "CG" (the paper's conjugate gradients) or None (keep the
        starting hyperparameters, like scikit-learn's ``optimizer=None``).
    n_restarts : extra optimiser starts drawn uniformly (log space) from ``seed``; default 0.
    seed : int, numpy.random.Generator or None; only restarts use randomness.
    jitter, max_jitter : fixed diagonal jitter and the cap of its escalation (standardised units).

    Attributes (after fit)
    ----------------------
    hyperparameters_ : (m, d + 2) ``[log l_1..log l_d, log sigma_f, log sigma_n]``, standardised
        units, settable (re-conditions the model).
    n_features_in_, n_outputs_ : d and m.
    """

    _STATE_CLASS = "GP"
    _STATE_SETTINGS = (("optimizer", "optimizer"), ("n_restarts", "int"), ("seed", "seed"),
                       ("jitter", "number"), ("max_jitter", "number"))
    _STATE_ARRAYS = (("hyperparameters", ("m", "d+2"), "finite"),)
    _STATE_SCALARS = ()

    def __init__(self, optimizer="L-BFGS-B", n_restarts=0, seed=None, jitter=DEFAULT_JITTER,
                 max_jitter=DEFAULT_MAX_JITTER):
        _check_settings(optimizer, n_restarts, jitter, max_jitter)
        self.optimizer = optimizer
        self.n_restarts = int(n_restarts)
        self.seed = seed
        self.jitter = jitter
        self.max_jitter = max_jitter
        self._posteriors = None

    def fit(self, X, Y, init=None):
        """Fit hyperparameters by maximising the evidence (Eq. 6 with K_g = sigma_n^2 I).

        X: (n, d); Y: (n,) or (n, m). init: None, a fitted GP / HeteroscedasticGP whose
        hyperparameters start the optimiser (warm start), or an array (m, d + 2) or (d + 2,)
        in the ``hyperparameters_`` layout. Returns self.
        """
        self._set_data(X, Y)
        theta0 = self._initial_hyperparameters(init)
        rng = np.random.default_rng(self.seed)
        theta = theta0.copy()
        if self.optimizer is not None:
            for j in range(self.n_outputs_):
                theta[j], _ = self._evidence(j).maximise(
                    theta0[j], method=self.optimizer, n_restarts=self.n_restarts, rng=rng)
        self.hyperparameters_ = theta
        return self

    def _initial_hyperparameters(self, init):
        d, m = self.n_features_in_, self.n_outputs_
        if init is None:
            return np.tile(_default_start(d, True), (m, 1))
        if isinstance(init, GP):
            return _as_hyperparameters(init.hyperparameters_, m, d + 2, "init.hyperparameters_")
        if isinstance(init, HeteroscedasticGP):
            theta_f = _as_hyperparameters(init.f_hyperparameters_, m, d + 1,
                                          "init.f_hyperparameters_")
            # a homoscedastic noise equal to the mean heteroscedastic noise
            g = self._noise_of(init)
            return np.c_[theta_f, 0.5 * np.log(np.maximum(g.mean(0), NOISE_VARIANCE_FLOOR))]
        return _as_hyperparameters(init, m, d + 2, "init")

    def _fitted_state(self):
        return {"hyperparameters": self._theta}

    def _restore(self, values):
        self._restore_data(values)
        self.hyperparameters_ = values["hyperparameters"]  # conditions the posteriors

    def _evidence(self, j):
        """Eq. 6 of output j with a learned homoscedastic noise (standardised units)."""
        return Evidence(self._X, self._Y[:, j], _bounds(self.n_features_in_, True),
                        learn_noise=True, jitter=self.jitter, max_jitter=self.max_jitter,
                        output=j)

    @property
    def hyperparameters_(self):
        self._check_fitted()
        return self._theta.copy()

    @hyperparameters_.setter
    def hyperparameters_(self, theta):
        if getattr(self, "_X", None) is None:
            raise ValueError("hyperparameters_ can only be set after fit(X, Y)")
        d = self.n_features_in_
        theta = _as_hyperparameters(theta, self.n_outputs_, d + 2, "hyperparameters_")
        posteriors = [
            Posterior(self._X, self._Y[:, j], theta[j], np.exp(2.0 * theta[j, d + 1]),
                      self.jitter, self.max_jitter, j)
            for j in range(self.n_outputs_)]
        self._theta, self._posteriors = theta, posteriors

    def predict(self, Xs, noise=True):
        """Predictive mean and variance at Xs: (k, d) -> mean, var of shape (k,) or (k, m).

        var is the variance of y (noise included) or, with noise=False, of the latent f.
        Original units.
        """
        Xs = self._query(Xs)
        d = self.n_features_in_
        mean = np.empty((Xs.shape[0], self.n_outputs_))
        var = np.empty_like(mean)
        for j, post in enumerate(self._posteriors):
            mean[:, j], var[:, j] = post.predict(Xs, self._X)
            if noise:
                var[:, j] += np.exp(2.0 * self._theta[j, d + 1])
        mean = mean * self._y_std + self._y_mean
        var = var * self._y_std ** 2
        return self._shape_output(mean), self._shape_output(var)

    def log_marginal_likelihood(self, hyperparameters=None, eval_gradient=False):
        """Log evidence per output (m,), or a float for 1-D Y, in original units.

        hyperparameters: None (the fitted ones) or an array in the ``hyperparameters_`` layout.
        With eval_gradient, also returns the gradient wrt the standardised log-hyperparameters,
        shape (m, d + 2) (or (d + 2,) for 1-D Y); the unit change only shifts lml by a constant.
        """
        self._check_fitted()
        theta = (self._theta if hyperparameters is None else
                 _as_hyperparameters(hyperparameters, self.n_outputs_, self.n_features_in_ + 2,
                                     "hyperparameters"))
        return self._log_marginal_likelihood(theta, eval_gradient)


class HeteroscedasticGP(_Standardised):
    """Most-likely heteroscedastic GP (Kersting et al.; paper Alg. 1, Eq. 1, 4, 6).

    Parameters
    ----------
    n_samples : M, posterior samples per training point in the E step (Alg. 1 line 6).
    tol : EM stops when max over outputs of ||theta_f(t) - theta_f(t-1)||_2 < tol (Sec. 3.1).
    max_iter : EM iteration cap; reaching it emits a ConvergenceWarning.
    seed : int, numpy.random.Generator or None; all randomness (E-step draws, restarts).
    optimizer : "L-BFGS-B" (default) or "CG" for every evidence maximisation (the initial
        standard GP, the h-process, the M step), or None: no hyperparameter is optimised;
        theta_f and theta_h keep their starting values (``init``'s, or the defaults) and the
        EM makes one E step, then stops (``n_iter_ == 1``, ``converged_``).
    n_restarts, jitter, max_jitter : as for GP (restarts apply to the initial standard GP fit
        only).
    estimator : "leverage" (default) or "paper": how z and the h-process are built (module
        docstring). "paper" is Alg. 1 as the paper writes it.
    h_optimize : "every" re-maximises the h-process evidence in every E step; "first" only in
        the first E step of a fit, later E steps re-condition the h-process on the new z with
        those hyperparameters. With a warm start (``init``) the h hyperparameters are already
        near their optimum, which is how the policy learner refits after every update. None
        (default): "first" for estimator="leverage", "every" for "paper".
    h_restarts : extra random starts (drawn from ``seed``) of each h-process maximisation of a
        fit without a HeteroscedasticGP ``init`` (a warm fit starts from init's theta_h); None
        (default): 4 for estimator="leverage" (its evidence has flat local optima with a
        constant noise), 0 for "paper".
    search : how the EM's maximisations (M steps, h-process) are computed; the model is the
        same. "carried" (default): each maximisation of an output starts from the last one's
        result and curvature (BFGS, carried across EM iterations and, through ``init``, across
        fits) with a trust-region ascent, solved as exactly as the EM needs (to 10 % of the
        distance it moved or tol / 10, fully in the last iteration max_iter allows); the E step
        reuses the M step's factorisation and the h-process its factor. Cold starts and
        curvatures that mislead fall back to L-BFGS-B. "full": a full L-BFGS-B maximisation
        every time (3-4x slower on the learner's refits). On multimodal evidence surfaces
        (noise-free outputs above all) the optimum reached depends on the search path, so the
        two can differ there, in either direction. "carried" applies with optimizer
        "L-BFGS-B" and h_optimize="first" (the learner's setting); otherwise the EM searches
        "full". (With h_optimize="every" the carried M steps led the EM to other fixed points,
        measured up to 0.03 nats per point lower on the bench data, so it is not used there.)

    Attributes (after fit)
    ----------------------
    f_hyperparameters_ : (m, d + 1) ``[log l, log sigma_f]`` of the f-process, settable.
    h_hyperparameters_ : (m, d + 2) ``[log l, log sigma, log sigma_n]`` of the h-process (in
        standardised z units), settable.
    z_ : (n, m) log-variance observations of the last E step (standardised-target units).
    z_noise_ : (n, m) the known noise variance of z (log units) the h-process of
        estimator="leverage" is conditioned with; zeros for "paper" (its h-process learns it).
    n_iter_ : EM iterations (M steps) of the slowest output; n_iter_per_output_ : (m,).
    converged_ : bool, every output met the tol rule; delta_theta_ : (m,) last ||delta theta_f||.
    """

    _STATE_CLASS = "HeteroscedasticGP"
    _STATE_SETTINGS = (("n_samples", "int"), ("tol", "number"), ("max_iter", "int"),
                       ("seed", "seed"), ("optimizer", "optimizer"), ("n_restarts", "int"),
                       ("jitter", "number"), ("max_jitter", "number"), ("h_optimize", "str"),
                       ("search", "str"), ("estimator", "str"), ("h_restarts", "int"))
    _STATE_ARRAYS = (("f_hyperparameters", ("m", "d+1"), "finite"),
                     ("h_hyperparameters", ("m", "d+2"), "finite"),
                     ("z", ("n", "m"), "finite"), ("z_mean", ("m",), "finite"),
                     ("z_std", ("m",), "positive"), ("n_iter_per_output", ("m",), "count"),
                     ("delta_theta", ("m",), "nonnegative"),
                     ("f_curvature", ("m", "d+1", "d+1"), "finite"),
                     ("h_curvature", ("m", "d+2", "d+2"), "finite"),
                     ("z_noise", ("n", "m"), "nonnegative"))
    _STATE_SCALARS = (("n_iter", "int"), ("converged", "bool"))

    def __init__(self, n_samples=100, tol=1e-4, max_iter=1000, seed=None, optimizer="L-BFGS-B",
                 n_restarts=0, jitter=DEFAULT_JITTER, max_jitter=DEFAULT_MAX_JITTER,
                 h_optimize=None, search="carried", estimator="leverage", h_restarts=None):
        _check_settings(optimizer, n_restarts, jitter, max_jitter)
        if estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}; got {estimator!r}")
        default_h_optimize, default_h_restarts = _ESTIMATOR_DEFAULTS[estimator]
        h_optimize = default_h_optimize if h_optimize is None else h_optimize
        h_restarts = default_h_restarts if h_restarts is None else h_restarts
        if h_optimize not in H_OPTIMIZE:
            raise ValueError(f"h_optimize must be one of {H_OPTIMIZE}; got {h_optimize!r}")
        if isinstance(h_restarts, bool) or int(h_restarts) != h_restarts or h_restarts < 0:
            raise ValueError(f"h_restarts must be an integer >= 0; got {h_restarts}")
        if search not in SEARCHES:
            raise ValueError(f"search must be one of {SEARCHES}; got {search!r}")
        if int(n_samples) != n_samples or n_samples < 1:
            raise ValueError(f"n_samples must be an integer >= 1; got {n_samples}")
        if not (np.isfinite(tol) and tol > 0):
            raise ValueError(f"tol must be a finite number > 0; got {tol}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise ValueError(f"max_iter must be an integer >= 1; got {max_iter}")
        self.h_optimize = h_optimize
        self.search = search
        self.estimator = estimator
        self.h_restarts = int(h_restarts)
        self.n_samples = int(n_samples)
        self.tol = tol
        self.max_iter = int(max_iter)
        self.seed = seed
        self.optimizer = optimizer
        self.n_restarts = int(n_restarts)
        self.jitter = jitter
        self.max_jitter = max_jitter
        self._posteriors = None

    # -- fitting ---------------------------------------------------------------------------------

    def fit(self, X, Y, init=None):
        """Run Alg. 1 on X: (n, d), Y: (n,) or (n, m); returns self.

        init: None (start from a standard GP fit), or a fitted HeteroscedasticGP / GP whose
        hyperparameters (and noise function, evaluated at the new X) start the EM.
        """
        self._set_data(X, Y)
        n, m = self._X.shape[0], self.n_outputs_
        rng = np.random.default_rng(self.seed)
        theta_f, theta_h, noise = self._initial_state(init, rng)
        f_curvature = self._carried_curvature(init, "_f_curvature", theta_f.shape[1])
        h_curvature = self._carried_curvature(init, "_h_curvature", theta_h.shape[1])
        # Common random numbers: the base draws of Alg. 1 line 6, once per fit.
        base = rng.standard_normal((m, n, self.n_samples))
        self.z_ = np.empty((n, m))
        self.z_noise_ = np.zeros((n, m))
        self.n_iter_per_output_ = np.zeros(m, dtype=int)
        self.delta_theta_ = np.full(m, np.inf)
        self._z_mean, self._z_std = np.zeros(m), np.ones(m)
        # random restarts of the h-process evidence in cold fits only: a warm fit starts from
        # the last fit's theta_h (the learner's refits; restarts made them 6x slower)
        h_restarts = 0 if isinstance(init, HeteroscedasticGP) else self.h_restarts
        for j in range(m):
            f_point = h_factor = None  # the last M step's point, the h-process' Posterior
            for t in range(1, self.max_iter + 1):
                z = self._e_step(theta_f[j], noise[:, j], base[j], j, f_point)
                optimise = t == 1 or self.h_optimize == "every"
                theta_h[j], noise[:, j], h_factor, h_curvature[j] = self._fit_h_process(
                    theta_h[j], z, j, rng, optimise, None if optimise else h_factor,
                    h_curvature[j], h_restarts)
                f_point, f_curvature[j] = self._m_step(
                    theta_f[j], noise[:, j], j, rng, warm=(t == 1 and init is not None),
                    curvature=f_curvature[j], last=(t == self.max_iter))
                new_theta_f = f_point.theta if f_point is not None else theta_f[j].copy()
                delta = np.linalg.norm(new_theta_f - theta_f[j])
                theta_f[j] = new_theta_f
                self.delta_theta_[j] = delta
                self.n_iter_per_output_[j] = t
                if delta < self.tol:  # Sec. 3.1 stopping rule
                    break
        self._f_curvature, self._h_curvature = f_curvature, h_curvature
        self.n_iter_ = int(self.n_iter_per_output_.max())
        self.converged_ = bool(np.all(self.delta_theta_ < self.tol))
        self._theta_h = theta_h
        self.f_hyperparameters_ = theta_f  # conditions the f- and h-process posteriors
        if not self.converged_:
            warnings.warn(
                f"heteroscedastic EM did not converge in max_iter={self.max_iter} iterations: "
                f"||delta theta_f|| per output = {self.delta_theta_} (tol={self.tol})",
                ConvergenceWarning, stacklevel=2)
        return self

    def _initial_state(self, init, rng):
        """theta_f (m, d + 1), theta_h (m, d + 2) and K_g diagonals (n, m) that start Alg. 1."""
        n, d, m = self._X.shape[0], self.n_features_in_, self.n_outputs_
        theta_h = np.tile(np.r_[np.zeros(d), 0.0, np.log(0.5)], (m, 1))
        if isinstance(init, HeteroscedasticGP):
            theta_f = _as_hyperparameters(init.f_hyperparameters_, m, d + 1,
                                          "init.f_hyperparameters_")
            theta_h = _as_hyperparameters(init.h_hyperparameters_, m, d + 2,
                                          "init.h_hyperparameters_")
            return theta_f, theta_h, np.maximum(self._noise_of(init), NOISE_VARIANCE_FLOOR)
        if isinstance(init, GP):
            theta_gp = _as_hyperparameters(init.hyperparameters_, m, d + 2,
                                           "init.hyperparameters_")
            gp = GP(optimizer=self.optimizer, jitter=self.jitter,
                    max_jitter=self.max_jitter).fit(self._training_inputs(), self._Y,
                                                    init=theta_gp)
        elif init is None:
            # Alg. 1 starts from a standard GP fit
            gp = GP(optimizer=self.optimizer, n_restarts=self.n_restarts, seed=rng,
                    jitter=self.jitter, max_jitter=self.max_jitter).fit(
                        self._training_inputs(), self._Y)
        else:
            raise ValueError(
                f"init must be None, a fitted GP or a fitted HeteroscedasticGP; got {type(init)}")
        theta_gp = gp.hyperparameters_
        theta_h[:, :d] = theta_gp[:, :d]
        noise = np.tile(np.exp(2.0 * theta_gp[:, d + 1]), (n, 1))
        return theta_gp[:, :d + 1].copy(), theta_h, noise

    def _e_step(self, theta_f, noise, base, output, point=None):
        """Alg. 1 lines 4-7 for one output: z (n,) from the Eq. 1 posterior at the training
        inputs under theta_f: (d + 1,) and K_g diagonal noise: (n,); base: (n, M) N(0, 1) draws.

        point: the last M step's hetpg.kernels.EvidencePoint, at theta_f with this noise (the
        same K_f + K_g), whose alpha and inverse diagonal give the posterior without a new
        factorisation; None: factorise.
        """
        y = self._Y[:, output]
        if point is None:
            post = Posterior(self._X, y, theta_f, noise, self.jitter, self.max_jitter, output)
            mean = post.training_mean(y, noise)
            latent = post.training_latent_variance(noise)
        else:
            # with Ky = K_f + G (G = noise + jitter): mu = K_f Ky^-1 y = y - G alpha and
            # diag(K_f - K_f Ky^-1 K_f) = g - g^2 diag(Ky^-1), as Posterior computes them
            g = noise + point.jitter
            mean = y - g * point.alpha
            latent = np.maximum(g - g ** 2 * point.inv_diag, 0.0)
        if self.estimator == "leverage":
            # w = E_f[(y - f)^2] = g (rho u^2 + 1 - rho) under the model (module docstring)
            w = (y - mean) ** 2 + latent
            bias, variance = leverage_moments(1.0 - latent / noise)
            self.z_noise_[:, output] = np.maximum(variance, MIN_Z_NOISE_VARIANCE)
            return np.log(np.maximum(w, Z_FLOOR)) - bias
        samples = mean[:, None] + np.sqrt(latent + noise)[:, None] * base
        return np.log(np.maximum(np.mean(0.5 * (y[:, None] - samples) ** 2, axis=1), Z_FLOOR))

    def _fit_h_process(self, theta_h, z, output, rng, optimise, factor=None, curvature=None,
                       restarts=0):
        """Fit the h-process of one output to z: (n,), maximising its evidence from theta_h if
        `optimise` and an optimizer is set, and condition it.

        factor: a Posterior of this output's h-process at theta_h (its K_h + sigma_n^2 I does
        not depend on z), re-conditioned on the new z with one solve; curvature: as for
        _m_step; restarts: random restarts of the maximisation. Returns theta_h, K_g's new
        diagonal (n,), the Posterior (for the next call's factor) and the curvature to carry on.

        estimator="leverage": the h-process has the known noise z_noise_ (set by the E step),
        so theta_h[:d + 1] is maximised and theta_h[d + 1]
        records the log of the noise's root mean square; a new factor every call (the noise
        moves with z).
        """
        self.z_[:, output] = z
        z_mean, z_std = _standardiser(z[:, None])
        self._z_mean[output], self._z_std[output] = z_mean[0], z_std[0]
        if self.estimator == "leverage":
            d = self.n_features_in_
            theta_h = np.array(theta_h, dtype=float)
            known = self.z_noise_[:, output] / z_std[0] ** 2
            if optimise and self.optimizer is not None:
                evidence = Evidence(self._X, (z - z_mean[0]) / z_std[0], _bounds(d, False),
                                    learn_noise=False, fixed_noise=known, jitter=self.jitter,
                                    max_jitter=self.max_jitter, output=output)
                theta_h[:d + 1], _ = evidence.maximise(
                    theta_h[:d + 1], method=self.optimizer, n_restarts=restarts, rng=rng)
            theta_h[d + 1] = 0.5 * np.log(np.mean(known))
            factor, noise = self._condition_h_process(theta_h, output)
            return theta_h, noise, factor, curvature
        if optimise and self.optimizer is not None:
            z_s = (z - z_mean[0]) / z_std[0]
            evidence = Evidence(self._X, z_s, _bounds(self.n_features_in_, True,
                                                      LOG_H_NOISE_BOUNDS),
                                learn_noise=True, jitter=self.jitter, max_jitter=self.max_jitter,
                                output=output)
            if self._carries():
                stopping = dataclasses.replace(H_STEP, step_tol=0.1 * self.tol)
                point, curvature = evidence.ascend(theta_h, curvature, stopping=stopping,
                                                   keep_factor=True)
                theta_h, factor = point.theta, Posterior.from_point(point, self._X, z_s)
            else:
                theta_h, _ = evidence.maximise(theta_h, method=self.optimizer,
                                               n_restarts=restarts, rng=rng)
                factor = None
        factor, noise = self._condition_h_process(theta_h, output, factor)
        return theta_h, noise, factor, curvature

    def _carries(self):
        """Whether the EM's maximisations carry their curvature (search="carried", with
        L-BFGS-B and h_optimize="first"; see the class docstring)."""
        return (self.search == "carried" and self.optimizer == "L-BFGS-B"
                and self.h_optimize == "first")

    def _m_step(self, theta_f, noise, output, rng, warm, curvature=None, last=False):
        """Alg. 1 line 9 for one output: theta_f (d + 1,) maximising Eq. 6 with K_g = diag(noise).

        warm: the first M step of a warm-started fit, which starts from theta_f or the default
        start, whichever has the higher evidence (the old theta_f can misfit new data so badly
        that the optimiser lands in a degenerate corner of the box). curvature: the -Hessian
        estimate the last M step of this output left (search="carried"); last: the last
        iteration max_iter allows (solved tighter). Returns (point, curvature): the
        hetpg.kernels.EvidencePoint reached (None without an optimizer) and the curvature to
        carry on.
        """
        if self.optimizer is None:
            return None, curvature
        extra = [_default_start(self.n_features_in_, False)] if warm else []
        evidence = self._evidence(output, noise)
        if self._carries():
            stopping = dataclasses.replace(
                M_STEP, step_tol=0.1 * self.tol,
                gain_tol=FINAL_GAIN_TOL if last else M_STEP.gain_tol)
            return evidence.ascend(theta_f, curvature, extra_starts=extra, stopping=stopping)
        theta_f, _ = evidence.maximise(theta_f, method=self.optimizer, extra_starts=extra,
                                       rng=rng)
        point = evidence.point(theta_f, keep_factor=False)
        point.gradient()
        return point, curvature

    def _carried_curvature(self, init, name, p):
        """Per output, the (p, p) search curvature a warm start carries over (None: none)."""
        carried = getattr(init, name, None) if isinstance(init, HeteroscedasticGP) else None
        if not self._carries() or carried is None or len(carried) != self.n_outputs_:
            return [None] * self.n_outputs_
        return [c if c is not None and c.shape == (p, p) else None for c in carried]

    def _evidence(self, j, noise=None):
        """Eq. 6 of output j's f-process with K_g = diag(noise) (default: the fitted K_g)."""
        return Evidence(self._X, self._Y[:, j], _bounds(self.n_features_in_, False),
                        learn_noise=False,
                        fixed_noise=self._train_noise[:, j] if noise is None else noise,
                        jitter=self.jitter, max_jitter=self.max_jitter, output=j)

    def _condition_h_process(self, theta_h, output, factor=None):
        """Eq. 4 h-process of one output on its standardised z_ (noise in K_h): its Posterior
        and K_g's diagonal exp(mu_h(x_i)) at the training inputs, floored: (n,).

        factor: a Posterior at theta_h on other z (re-conditioned: one solve), or None."""
        d = self.n_features_in_
        z_s = (self.z_[:, output] - self._z_mean[output]) / self._z_std[output]
        if self.estimator == "leverage":  # the known noise of z (see _fit_h_process)
            noise_var = self.z_noise_[:, output] / self._z_std[output] ** 2
        else:
            noise_var = np.exp(2.0 * theta_h[d + 1])
        if factor is None:
            post = Posterior(self._X, z_s, theta_h, noise_var, self.jitter, self.max_jitter,
                             output)
        else:
            post = factor.conditioned_on(z_s)
        mu_h = post.training_mean(z_s, noise_var) * self._z_std[output] + self._z_mean[output]
        return post, np.maximum(np.exp(mu_h), NOISE_VARIANCE_FLOOR)

    def _fitted_state(self):
        def stacked(curvatures, p):  # a zero matrix (not positive definite) stands for none
            return np.stack([np.zeros((p, p)) if c is None else c for c in curvatures])

        d = self.n_features_in_
        return {"f_hyperparameters": self._theta_f, "h_hyperparameters": self._theta_h,
                "f_curvature": stacked(self._f_curvature, d + 1),
                "h_curvature": stacked(self._h_curvature, d + 2),
                "z": self.z_, "z_mean": self._z_mean, "z_std": self._z_std,
                "z_noise": self.z_noise_,
                "n_iter_per_output": self.n_iter_per_output_, "delta_theta": self.delta_theta_,
                "n_iter": int(self.n_iter_), "converged": bool(self.converged_)}

    def _restore(self, values):
        counts = values["n_iter_per_output"]
        if np.any(counts > self.max_iter):
            raise ValueError(f"state key 'n_iter_per_output' must hold EM iteration counts in "
                             f"[1, max_iter={self.max_iter}]; got {counts.tolist()}")
        if values["n_iter"] != counts.max():
            raise ValueError(f"state key 'n_iter' must be the maximum of 'n_iter_per_output' "
                             f"({counts.max()}); got {values['n_iter']}")
        self._restore_data(values)
        self.z_, self._z_mean, self._z_std = values["z"], values["z_mean"], values["z_std"]
        self.z_noise_ = values["z_noise"]
        if self.estimator == "leverage" and not np.all(self.z_noise_ > 0):
            raise ValueError("state key 'z_noise' must be > 0 for estimator='leverage' (the "
                             "known noise of z)")
        self.n_iter_per_output_, self.delta_theta_ = counts, values["delta_theta"]
        self.n_iter_, self.converged_ = values["n_iter"], values["converged"]
        self._f_curvature, self._h_curvature = (
            [None if not np.any(c) else c for c in values[key]]
            for key in ("f_curvature", "h_curvature"))
        self._theta_h = values["h_hyperparameters"]
        self.f_hyperparameters_ = values["f_hyperparameters"]  # conditions both processes

    # -- hyperparameters -------------------------------------------------------------------------

    @property
    def f_hyperparameters_(self):
        self._check_fitted()
        return self._theta_f.copy()

    @f_hyperparameters_.setter
    def f_hyperparameters_(self, theta):
        if getattr(self, "_theta_h", None) is None:
            raise ValueError("f_hyperparameters_ can only be set after fit(X, Y)")
        m = self.n_outputs_
        theta = _as_hyperparameters(theta, m, self.n_features_in_ + 1, "f_hyperparameters_")
        conditioned = [self._condition_h_process(self._theta_h[j], j) for j in range(m)]
        self._h_posteriors = [post for post, _ in conditioned]
        self._train_noise = np.stack([noise for _, noise in conditioned], axis=1)
        self._posteriors = [
            Posterior(self._X, self._Y[:, j], theta[j], self._train_noise[:, j], self.jitter,
                      self.max_jitter, j)
            for j in range(m)]
        self._theta_f = theta

    @property
    def h_hyperparameters_(self):
        self._check_fitted()
        return self._theta_h.copy()

    @h_hyperparameters_.setter
    def h_hyperparameters_(self, theta):
        if getattr(self, "_theta_h", None) is None:
            raise ValueError("h_hyperparameters_ can only be set after fit(X, Y)")
        self._theta_h = _as_hyperparameters(theta, self.n_outputs_, self.n_features_in_ + 2,
                                            "h_hyperparameters_")
        self.f_hyperparameters_ = self._theta_f  # K_g changed: re-condition the f-process

    # -- prediction ------------------------------------------------------------------------------

    def _noise_variance_std(self, Xs):
        """g(Xs) in standardised-target units, (k, m); Xs in user units: exp(mu_h(Xs)), or
        for estimator="leverage" the log-normal mean exp(mu_h(Xs) + var_h(Xs) / 2)."""
        Xs = self._query(Xs)
        predicted = [post.predict(Xs, self._X) for post in self._h_posteriors]
        mu_h = np.stack([mean for mean, _ in predicted], axis=1)
        log_g = mu_h * self._z_std + self._z_mean
        if self.estimator == "leverage":
            log_g = log_g + 0.5 * np.stack([var for _, var in predicted], axis=1) * self._z_std ** 2
        return np.exp(log_g)

    def noise_variance(self, Xs, y_scale=None):
        """g(x*) at Xs: (k, d) -> (k,) or (k, m): exp(mu_h(x*)) (Eq. 4 posterior mean), or for
        estimator="leverage" the log-normal mean exp(mu_h(x*) + var_h(x*) / 2).

        Original units, or with y_scale: (m,) the variance of y / y_scale (the standardised
        units of another model whose target standard deviations are y_scale).
        """
        self._check_fitted()
        if y_scale is None:
            return self._shape_output(self._noise_variance_std(Xs) * self._y_std ** 2)
        y_scale = np.asarray(y_scale, dtype=float)
        if y_scale.shape != (self.n_outputs_,) or not np.all(y_scale > 0):
            raise ValueError(f"y_scale must be {self.n_outputs_} positive numbers; got {y_scale}")
        return self._shape_output(self._noise_variance_std(Xs) * (self._y_std / y_scale) ** 2)

    def predict(self, Xs, noise=True):
        """Eq. 1 mean and variance at Xs: (k, d) -> (k,) or (k, m) each, original units.

        var = k_f** + g(x*) - k_f*^T (K_f + K_g)^-1 k_f* with g as ``noise_variance``;
        noise=False drops g.
        """
        Xq = self._query(Xs)
        mean = np.empty((Xq.shape[0], self.n_outputs_))
        var = np.empty_like(mean)
        for j, post in enumerate(self._posteriors):
            mean[:, j], var[:, j] = post.predict(Xq, self._X)
        if noise:
            var += self._noise_variance_std(Xs)
        mean = mean * self._y_std + self._y_mean
        var = var * self._y_std ** 2
        return self._shape_output(mean), self._shape_output(var)

    def log_marginal_likelihood(self, f_hyperparameters=None, eval_gradient=False):
        """Eq. 6 at the fitted K_g, per output (m,) or float, original units.

        With eval_gradient also returns d/d f_hyperparameters (standardised log space).
        """
        self._check_fitted()
        theta = (self._theta_f if f_hyperparameters is None else
                 _as_hyperparameters(f_hyperparameters, self.n_outputs_, self.n_features_in_ + 1,
                                     "f_hyperparameters"))
        return self._log_marginal_likelihood(theta, eval_gradient)


# ----------------------------------------------------------------------------------------------
# Saved state (layout in the module docstring)

_STATE_CLASSES = {cls._STATE_CLASS: cls for cls in (GP, HeteroscedasticGP)}
_STATE_HEADER = ("format", "version", "class")
_STATE_DATA_ARRAYS = (("X", ("n", "d"), "finite"), ("Y", ("n", "m"), "finite"),
                      ("x_mean", ("d",), "finite"), ("x_std", ("d",), "positive"),
                      ("y_mean", ("m",), "finite"), ("y_std", ("m",), "positive"))
_STATE_DATA_SCALARS = (("y_was_1d", "bool"),)
_ARRAY_BOUNDS = {"positive": (0, "> 0"), "nonnegative": (0, ">= 0"), "count": (1, ">= 1")}
_SETTING_TYPES = {"int": "an integer", "number": "a number", "seed": "an integer or None",
                  "optimizer": "a string or None", "str": "a string", "bool": "true or false"}


def _setting_to_state(kind, value):
    """A constructor argument as the JSON scalar `state()` stores."""
    if kind == "seed":
        if value is None or (isinstance(value, numbers.Integral)
                             and not isinstance(value, bool)):
            return None if value is None else int(value)
        raise ValueError(
            f"seed={value!r} cannot be saved in a model state: only an int seed or None can "
            f"(a {type(value).__name__} carries a stream position); construct the model with "
            f"seed=<int> to save it")
    if kind == "int":
        return int(value)
    if kind == "number":
        return float(value)
    return None if value is None else str(value)


def _plain(value):
    """A numpy scalar or 0-d array as the Python scalar it holds."""
    if isinstance(value, np.generic) or (isinstance(value, np.ndarray) and value.ndim == 0):
        return value.item()
    return value


def _scalar_from_state(state, key, kind):
    """state[key] as a Python scalar of `kind`, or ValueError naming the key."""
    value = _plain(state[key])
    is_int = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    valid = {"int": is_int,
             "number": is_int or isinstance(value, float),
             "seed": value is None or is_int,
             "optimizer": value is None or isinstance(value, str),
             "str": isinstance(value, str),
             "bool": isinstance(value, bool)}[kind]
    if not valid:
        raise ValueError(f"state key {key!r} must be {_SETTING_TYPES[kind]}; got {value!r}")
    return float(value) if kind == "number" else value


def _array_from_state(state, key, shape, kind, dims):
    """state[key] as a float64 (int64 for counts) copy of shape `shape`, or ValueError naming
    the key. shape: axis names "n", "d", "m" (an unknown one is read off this array into `dims`)
    or "d+1", "d+2"."""
    expected = "(" + ", ".join(shape) + ")"
    try:
        array = np.asarray(state[key])
    except (TypeError, ValueError) as error:
        raise ValueError(f"state key {key!r} must be an array of shape {expected}; "
                         f"got {error}") from None
    integer = kind == "count"
    if array.dtype.kind not in ("iu" if integer else "iuf"):
        raise ValueError(f"state key {key!r} must be {'an integer' if integer else 'a numeric'} "
                         f"array of shape {expected}; got dtype {array.dtype}")
    if array.ndim != len(shape):
        raise ValueError(f"state key {key!r} must have shape {expected}; got {array.shape}")
    for axis, name in zip(array.shape, shape):
        if "+" not in name:
            dims.setdefault(name, axis)
    want = tuple(dims[name[0]] + int(name[2:]) if "+" in name else dims[name] for name in shape)
    if array.shape != want:
        raise ValueError(f"state key {key!r} must have shape {expected} = {want}; "
                         f"got {array.shape}")
    array = np.array(array, dtype=np.int64 if integer else np.float64)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"state key {key!r} contains NaN or inf")
    if kind in _ARRAY_BOUNDS:
        low, text = _ARRAY_BOUNDS[kind]
        if not np.all(array > low if kind == "positive" else array >= low):
            raise ValueError(f"state key {key!r} must be {text}; got {array.tolist()}")
    return array


def _upgraded_from_version_1(state, cls):
    """A version 1 state with the keys version 2 added: a HeteroscedasticGP of estimator
    "paper" without restarts (what version 1 computed) that searches "carried" and carries no
    curvature (zero matrices)."""
    state = {key: state[key] for key in state.keys()}
    if cls is HeteroscedasticGP:
        try:
            m, p = np.shape(state["f_hyperparameters"])
            n = np.shape(state["z"])[0]
        except (KeyError, ValueError):
            return state  # reported by the key checks that follow
        added = dict(search="carried", estimator="paper", h_restarts=0,
                     f_curvature=np.zeros((m, p, p)), h_curvature=np.zeros((m, p + 1, p + 1)),
                     z_noise=np.zeros((n, m)))
        for key in added:
            if key in state:
                raise ValueError(f"state of version 1 has the key {key!r} of version 2")
        state.update(added)
    return state


def from_state(state):
    """The fitted GP or HeteroscedasticGP that ``state()`` described (module docstring).

    state: a mapping with the keys of the layout (numpy arrays and Python or numpy scalars, as
    read back from an ``.npz`` and JSON). The Cholesky factors are recomputed from the data and
    hyperparameters; the model predicts, evaluates and warm-starts bit for bit as the one
    saved. Raises ValueError naming the key for a wrong or missing ``format``, an unknown
    ``version`` or ``class``, a missing or unexpected key, a wrong type or shape, non-finite
    values, or inconsistent counts (numpy.linalg.LinAlgError, a ValueError too, if the
    hyperparameters do not give a positive definite kernel matrix).
    """
    if not hasattr(state, "keys") or not hasattr(state, "__getitem__"):
        raise ValueError(f"state must be a dict as returned by state(); got {type(state)}")
    for key in _STATE_HEADER:
        if key not in state:
            raise ValueError(f"state has no key {key!r}: expected a {STATE_FORMAT!r} model "
                             f"state, version {STATE_VERSION}")
    header = [_plain(state[key]) for key in _STATE_HEADER]
    if header[0] != STATE_FORMAT:
        raise ValueError(f"state key 'format' is {header[0]!r}; expected {STATE_FORMAT!r}")
    if isinstance(header[1], bool) or header[1] not in (1, STATE_VERSION):
        raise ValueError(f"state key 'version' is {header[1]!r}; this hetpg reads versions "
                         f"1 and {STATE_VERSION}")
    if not isinstance(header[2], str) or header[2] not in _STATE_CLASSES:
        raise ValueError(f"state key 'class' is {header[2]!r}; expected one of "
                         f"{sorted(_STATE_CLASSES)}")
    cls = _STATE_CLASSES[header[2]]
    if header[1] == 1:
        state = _upgraded_from_version_1(state, cls)
    arrays = _STATE_DATA_ARRAYS + cls._STATE_ARRAYS
    scalars = cls._STATE_SETTINGS + _STATE_DATA_SCALARS + cls._STATE_SCALARS
    keys = _STATE_HEADER + tuple(key for key, *_ in arrays) + tuple(key for key, _ in scalars)
    missing = [key for key in keys if key not in state]
    if missing:
        raise ValueError(f"state key {missing[0]!r} is missing (a {cls.__name__} state of "
                         f"version {STATE_VERSION} has the keys {list(keys)})")
    unexpected = sorted(set(state.keys()) - set(keys))
    if unexpected:
        raise ValueError(f"state has unexpected key(s) {unexpected} (a {cls.__name__} state "
                         f"of version {STATE_VERSION} has the keys {list(keys)})")
    values = {key: _scalar_from_state(state, key, kind) for key, kind in scalars}
    dims = {}
    for key, shape, kind in arrays:
        values[key] = _array_from_state(state, key, shape, kind, dims)
    if dims["n"] < 2 or dims["d"] < 1 or dims["m"] < 1:
        raise ValueError(f"state keys 'X' and 'Y' must hold at least 2 points, 1 input and 1 "
                         f"output; got X {values['X'].shape} and Y {values['Y'].shape}")
    if values["y_was_1d"] and dims["m"] != 1:
        raise ValueError(f"state key 'y_was_1d' is true but 'Y' has {dims['m']} outputs")
    try:
        model = cls(**{name: values[name] for name, _ in cls._STATE_SETTINGS})
    except ValueError as error:  # the constructor's message names the argument, i.e. the key
        raise ValueError(f"state: {error}") from None
    model._restore(values)
    return model
