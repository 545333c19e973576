"""Exact Gaussian processes and the most-likely heteroscedastic GP (Kersting et al.).

Two models with a scikit-learn-like interface::

    gp = GP().fit(X, Y)                     # X: (n, d), Y: (n,) or (n, m)
    mean, var = gp.predict(Xs)              # (k,) or (k, m); var includes the noise
    hgp = HeteroscedasticGP(seed=0).fit(X, Y, init=previous_model)
    mean, var = hgp.predict(Xs)             # Eq. 1
    hgp.noise_variance(Xs)                  # g(x*) = exp(mu_h(x*))

Every output column is an independent GP with its own hyperparameters (paper Sec. 2: "the
analysis can be replicated for each additional dimension").

Kernel (Sec. 2.5): the exponentiated quadratic with ARD length scales,
``k(x, x') = sigma^2 exp(-0.5 (x - x')^T L (x - x'))``, ``L = diag(l_1^-2 .. l_d^-2)``.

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
is always added to the diagonal. If the Cholesky factorisation still fails, the jitter escalates
by factors of 10 from ``max(jitter, 1e-10)`` up to ``max_jitter`` (default 1e-4); beyond that a
``numpy.linalg.LinAlgError`` names the output, the jitters tried and the hyperparameters.

Heteroscedastic EM (Alg. 1). The E step samples ``f_ij ~ N(mu(x_i), v(x_i))`` with ``v`` the
Eq. 1 predictive variance at the training inputs (it includes ``k_g(x_i)``, as in Kersting et
al., who sample the predictive distribution of the first GP). The standard-normal base draws are
taken ONCE per fit from the seed (common random numbers), so the EM map is a deterministic
function of the hyperparameters: it can reach a fixed point and the ``tol`` stopping rule of
Sec. 3.1 is meaningful instead of being defeated by Monte-Carlo noise. Each output runs its own
EM; the model has converged when every output's ``||theta_f(t) - theta_f(t-1)||_2 < tol``,
i.e. when the maximum over outputs is below ``tol``. An output that has converged is frozen
while the others continue.

Known properties of this E step (measured, see tests/test_gp.py): ``exp(mu_h)`` estimates
``exp(E[log(empirical variance)])``, which is below the variance (Jensen); with ``v`` including
``g`` the fixed point is ``g ~ 0.65 sigma^2`` (sd ~ 0.81 of the truth) before the f-process
overfits, so the fitted noise sd is biased low. The EM map contracts slowly on multi-input data:
reaching ``tol = 1e-4`` can take hundreds of iterations.

Performance note: on small machines OpenBLAS's own threading can make these n <= 1000 problems
slower than one BLAS thread (measured 2.4x on 2 cores); callers may pin BLAS threads (e.g.
``OPENBLAS_NUM_THREADS=1`` or threadpoolctl) — this module does not change global state.

Only numpy and scipy are used here.
"""

import warnings

import numpy as np
from scipy import linalg, optimize
from scipy.linalg import lapack

__all__ = ["GP", "HeteroscedasticGP", "ConvergenceWarning"]

LOG_2PI = np.log(2.0 * np.pi)

STD_FLOOR = 1e-12
"""Standard deviations below this are replaced by 1 when standardising (constant columns)."""

DEFAULT_JITTER = 1e-10
DEFAULT_MAX_JITTER = 1e-4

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

_DEFAULT_START = {"log_length": 0.0, "log_signal": 0.0, "log_noise": 0.5 * np.log(0.1)}
_OPTIMIZERS = ("L-BFGS-B", "CG", None)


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


def _standardiser(A):
    """Column means and floored standard deviations of A: (p,), (p,)."""
    mean = A.mean(axis=0)
    std = A.std(axis=0)
    return mean, np.where(std > STD_FLOOR, std, 1.0)


# ----------------------------------------------------------------------------------------------
# Kernel algebra (standardised units)


def _gram(X, log_length, log_signal):
    """Sec. 2.5 kernel matrix of the training inputs X: (n, d) -> (n, n), exact zero self-distance."""
    Xs = X * np.exp(-log_length)
    sq_norms = np.einsum("ij,ij->i", Xs, Xs)
    quad = Xs @ Xs.T
    quad *= -2.0
    quad += sq_norms[:, None]
    quad += sq_norms[None, :]
    np.maximum(quad, 0.0, out=quad)
    np.fill_diagonal(quad, 0.0)
    quad *= -0.5
    quad += 2.0 * log_signal
    return np.exp(quad, out=quad)


def _cross_kernel(A, B, log_length, log_signal):
    """Sec. 2.5 kernel between A: (k, d) and B: (n, d) -> (k, n), one GEMM."""
    scale = np.exp(-log_length)
    As, Bs = A * scale, B * scale
    sq = (As ** 2).sum(1)[:, None] + (Bs ** 2).sum(1)[None, :] - 2.0 * (As @ Bs.T)
    np.maximum(sq, 0.0, out=sq)
    return np.exp(2.0 * log_signal - 0.5 * sq)


def _cholesky(K, jitter, max_jitter, output, theta):
    """Lower Cholesky factor of K + jitter I with escalating jitter; returns (L, jitter_used).

    Raises numpy.linalg.LinAlgError naming the output, the jitters tried and theta.
    """
    tried = []
    level = jitter
    diag = np.arange(K.shape[0])
    while True:
        Kj = K.copy()
        Kj[diag, diag] += level
        L, info = lapack.dpotrf(Kj, lower=1, clean=1, overwrite_a=1)
        tried.append(level)
        if info == 0:
            return L, level
        if info < 0:
            raise ValueError(f"dpotrf: illegal argument {-info}")
        next_level = max(level, DEFAULT_JITTER) * 10.0 if level > 0 else DEFAULT_JITTER
        if next_level > max_jitter * (1 + 1e-12):
            raise np.linalg.LinAlgError(
                f"kernel matrix of output {output} is not positive definite: Cholesky failed "
                f"with diagonal jitter {', '.join(f'{t:.1e}' for t in tried)} "
                f"(cap max_jitter={max_jitter:.1e}); log-hyperparameters "
                f"{np.array2string(np.asarray(theta), precision=4)}")
        level = next_level


def _inverse_weights(L):
    """P with sum(P * M) = tr(K^-1 M) for every symmetric M, where K = L L^T: (n, n).

    P is twice the lower triangle of K^-1 (LAPACK dpotri on the factor, whose upper triangle
    dpotrf left zeroed) with the diagonal counted once; this avoids symmetrising K^-1.
    """
    P, info = lapack.dpotri(L, lower=1, overwrite_c=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"dpotri failed with info={info}")
    P *= 2.0
    P[np.diag_indices_from(P)] *= 0.5
    return P


def _evidence(theta, X, y, fixed_noise, learn_noise, jitter, max_jitter, output,
              eval_gradient=True):
    """Eq. 6 log evidence and its gradient wrt theta (standardised units).

    theta: [log l (d), log sigma_f] + [log sigma_n] if learn_noise; X: (n, d); y: (n,);
    fixed_noise: (n,) diagonal K_g or None. One Cholesky factorisation per call.
    Returns (lml, grad) with grad of theta's shape (None if not eval_gradient).
    """
    n, d = X.shape
    log_length, log_signal = theta[:d], theta[d]
    K = _gram(X, log_length, log_signal)
    Ky = K.copy()
    diag = np.arange(n)
    if learn_noise:
        noise_var = np.exp(2.0 * theta[d + 1])
        Ky[diag, diag] += noise_var
    if fixed_noise is not None:
        Ky[diag, diag] += fixed_noise
    L, _ = _cholesky(Ky, jitter, max_jitter, output, theta)
    alpha = linalg.cho_solve((L, True), y, check_finite=False)
    # Eq. 6: -N/2 log 2 pi - 1/2 log|K_f + K_g| - 1/2 y^T (K_f + K_g)^-1 y
    lml = -0.5 * y @ alpha - np.log(np.diag(L)).sum() - 0.5 * n * LOG_2PI
    if not eval_gradient:
        return lml, None
    # d lml / d theta_k = 1/2 tr((alpha alpha^T - K^-1) dK/dtheta_k) = 1/2 sum(W * dK/dtheta_k)
    # with W = alpha alpha^T - P (P from dpotri, see _inverse_weights): valid for symmetric dK.
    W = _inverse_weights(L)
    W *= -1.0
    W += np.outer(alpha, alpha)
    WK = np.multiply(W, K, out=K)
    grad = np.empty_like(theta)
    # dK/dlog l_k = K * D_k / l_k^2 with D_k[i, j] = (x_ik - x_jk)^2; for symmetric WK,
    # sum(WK * D_k) = sum_i (x_ik^2 (r_i + c_i)) - 2 x_k^T WK x_k (r, c: row and column sums)
    rows_cols = WK.sum(axis=1) + WK.sum(axis=0)
    quad = np.einsum("ik,ik->k", X, WK @ X)
    grad[:d] = 0.5 * ((X ** 2).T @ rows_cols - 2.0 * quad) * np.exp(-2.0 * log_length)
    grad[d] = WK.sum()  # dK/dlog sigma_f = 2 K
    if learn_noise:
        grad[d + 1] = noise_var * np.trace(W)  # dK/dlog sigma_n = 2 sigma_n^2 I
    return lml, grad


def _bounds(d, learn_noise, noise_bounds=LOG_NOISE_BOUNDS):
    bounds = [LOG_LENGTH_BOUNDS] * d + [LOG_SIGNAL_BOUNDS]
    return bounds + [noise_bounds] if learn_noise else bounds


def _maximise_evidence(theta0, X, y, fixed_noise, learn_noise, bounds, method, n_restarts,
                       rng, jitter, max_jitter, output, extra_starts=()):
    """Maximise Eq. 6 from theta0 (plus `extra_starts` and n_restarts random starts); return
    the best (theta, lml)."""
    lo, hi = np.array(bounds).T

    def objective(theta):
        try:
            return _objective(theta)
        except np.linalg.LinAlgError:
            # A point the search probes where even max_jitter cannot make K positive definite
            # (far out in the box; measured on auv, log sigma_f = 4.6) is rejected like an
            # infinitely bad one and the line search backs off, as scikit-learn does. When no
            # point at all can be factorised, the LinAlgError is raised below.
            return np.inf, np.zeros_like(theta)

    def _objective(theta):
        if method == "CG":
            # CG has no bounds: evaluate at the projection; clipped coordinates get zero slope.
            clipped = np.clip(theta, lo, hi)
            lml, grad = _evidence(clipped, X, y, fixed_noise, learn_noise, jitter, max_jitter,
                                  output)
            grad = np.where(clipped == theta, grad, 0.0)
        else:
            lml, grad = _evidence(theta, X, y, fixed_noise, learn_noise, jitter, max_jitter,
                                  output)
        return -lml, -grad

    def _value(theta):
        """Evidence at a point of the box, without the gradient; -inf where K fails."""
        try:
            return _evidence(theta, X, y, fixed_noise, learn_noise, jitter, max_jitter, output,
                             eval_gradient=False)[0]
        except np.linalg.LinAlgError:
            return -np.inf

    starts = [np.clip(theta0, lo, hi)]
    if len(extra_starts):
        # Of theta0 and the extra starts, optimise from the one with the highest evidence only
        # (one evaluation each instead of one optimisation each).
        candidates = starts + [np.clip(s, lo, hi) for s in extra_starts]
        starts = [candidates[int(np.argmax([_value(c) for c in candidates]))]]
    for _ in range(n_restarts):
        # restarts within the central part of the box, where data-scaled optima live
        starts.append(rng.uniform(np.maximum(lo, -2.5), np.minimum(hi, 2.5)))
    best_theta, best_lml = None, -np.inf
    for start in starts:
        if method == "CG":
            result = optimize.minimize(objective, start, jac=True, method="CG",
                                       options={"gtol": 1e-5, "maxiter": 1000})
            theta = np.clip(result.x, lo, hi)
        else:
            result = optimize.minimize(objective, start, jac=True, method="L-BFGS-B",
                                       bounds=bounds, options={"maxiter": 1000})
            theta = result.x
        lml = -result.fun
        if lml > best_lml:
            best_theta, best_lml = theta, lml
    if best_theta is None:  # nothing could be factorised: raise the named LinAlgError
        _objective(starts[0])
    return best_theta, best_lml


class _Posterior:
    """Cholesky factor and weights of one output: (K_f + diag(noise) + jitter I)^-1 y."""

    def __init__(self, X, y, log_length, log_signal, noise, jitter, max_jitter, output, theta):
        n = X.shape[0]
        K = _gram(X, log_length, log_signal)
        K[np.arange(n), np.arange(n)] += noise
        self.L, self.jitter = _cholesky(K, jitter, max_jitter, output, theta)
        self.alpha = linalg.cho_solve((self.L, True), y, check_finite=False)
        self.log_length, self.log_signal, self.theta = log_length, log_signal, theta
        self._L_inv = None

    def __getstate__(self):
        # L^-1 is a cache (rebuilt on the next predict): keep checkpoints a third smaller.
        return {**self.__dict__, "_L_inv": None}

    def predict(self, Xs_std, X_std):
        """Latent mean and variance at Xs_std: (k,), (k,) (standardised units)."""
        Ks = _cross_kernel(Xs_std, X_std, self.log_length, self.log_signal)
        mean = Ks @ self.alpha
        if self._L_inv is None:
            # L^-1 once per conditioning: each predict's variance is then one matrix product,
            # several times faster than a triangular solve for the small query batches of a
            # rollout step (and the same cost for large ones).
            self._L_inv = linalg.solve_triangular(self.L, np.eye(len(self.L)), lower=True,
                                                  check_finite=False)
        V = self._L_inv @ Ks.T
        var = np.exp(2.0 * self.log_signal) - np.einsum("ij,ij->j", V, V)
        return mean, np.maximum(var, 0.0)


def _check_optimizer(optimizer):
    if optimizer not in _OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {_OPTIMIZERS}; got {optimizer!r}")


def _check_jitter(jitter, max_jitter):
    if not (np.isfinite(jitter) and jitter >= 0):
        raise ValueError(f"jitter must be a finite number >= 0; got {jitter}")
    if not (np.isfinite(max_jitter) and max_jitter >= 0):
        raise ValueError(f"max_jitter must be a finite number >= 0; got {max_jitter}")


class _Standardised:
    """Shared fit/predict bookkeeping: standardisation and output shapes."""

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
        self._check_fitted()
        return (_as_inputs(Xs, "Xs", self.n_features_in_) - self._x_mean) / self._x_std

    def _shape_output(self, A):
        """(k, m) -> (k,) if Y was 1-D."""
        return A[:, 0] if self._y_was_1d else A

    def _shape_per_output(self, a):
        return float(a[0]) if self._y_was_1d else a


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

    def __init__(self, optimizer="L-BFGS-B", n_restarts=0, seed=None, jitter=DEFAULT_JITTER,
                 max_jitter=DEFAULT_MAX_JITTER):
        _check_optimizer(optimizer)
        _check_jitter(jitter, max_jitter)
        if int(n_restarts) != n_restarts or n_restarts < 0:
            raise ValueError(f"n_restarts must be an integer >= 0; got {n_restarts}")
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
        d, m = self.n_features_in_, self.n_outputs_
        theta0 = self._initial_hyperparameters(init, d, m)
        rng = np.random.default_rng(self.seed)
        theta = theta0.copy()
        if self.optimizer is not None:
            for j in range(m):
                theta[j], _ = _maximise_evidence(
                    theta0[j], self._X, self._Y[:, j], None, True, _bounds(d, True),
                    self.optimizer, self.n_restarts, rng, self.jitter, self.max_jitter, j)
        self.hyperparameters_ = theta
        return self

    def _initial_hyperparameters(self, init, d, m):
        if init is None:
            start = np.r_[np.full(d, _DEFAULT_START["log_length"]), _DEFAULT_START["log_signal"],
                          _DEFAULT_START["log_noise"]]
            return np.tile(start, (m, 1))
        if isinstance(init, GP):
            init._check_fitted()
            return _as_hyperparameters(init.hyperparameters_, m, d + 2, "init.hyperparameters_")
        if isinstance(init, HeteroscedasticGP):
            init._check_fitted()
            theta_f = _as_hyperparameters(init.f_hyperparameters_, m, d + 1,
                                          "init.f_hyperparameters_")
            # a homoscedastic noise equal to the mean heteroscedastic noise (standardised units)
            g = init._noise_variance_std(self._X * self._x_std + self._x_mean)
            g = g * (init._y_std / self._y_std) ** 2
            return np.c_[theta_f, 0.5 * np.log(np.maximum(g.mean(0), NOISE_VARIANCE_FLOOR))]
        return _as_hyperparameters(init, m, d + 2, "init")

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
            _Posterior(self._X, self._Y[:, j], theta[j, :d], theta[j, d],
                       np.exp(2.0 * theta[j, d + 1]), self.jitter, self.max_jitter, j, theta[j])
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
        d = self.n_features_in_
        theta = (self._theta if hyperparameters is None else
                 _as_hyperparameters(hyperparameters, self.n_outputs_, d + 2, "hyperparameters"))
        lml = np.empty(self.n_outputs_)
        grad = np.empty_like(theta)
        for j in range(self.n_outputs_):
            lml[j], g = _evidence(theta[j], self._X, self._Y[:, j], None, True, self.jitter,
                                  self.max_jitter, j, eval_gradient)
            if eval_gradient:
                grad[j] = g
        lml = lml - self._X.shape[0] * np.log(self._y_std)
        if eval_gradient:
            return self._shape_per_output(lml), (grad[0] if self._y_was_1d else grad)
        return self._shape_per_output(lml)


class HeteroscedasticGP(_Standardised):
    """Most-likely heteroscedastic GP (Kersting et al.; paper Alg. 1, Eq. 1, 4, 6).

    Parameters
    ----------
    n_samples : M, posterior samples per training point in the E step (Alg. 1 line 6).
    tol : EM stops when max over outputs of ||theta_f(t) - theta_f(t-1)||_2 < tol (Sec. 3.1).
    max_iter : EM iteration cap; reaching it emits a ConvergenceWarning.
    seed : int, numpy.random.Generator or None; all randomness (E-step draws, restarts).
    optimizer, n_restarts, jitter, max_jitter : as for GP (restarts apply to the initial
        standard GP fit only).
    h_optimize : "every" (default) re-maximises the h-process evidence in every E step;
        "first" only in the first E step of a fit, later E steps re-condition the h-process on
        the new z with those hyperparameters (one Cholesky instead of an optimisation). With a
        warm start (``init``) the h hyperparameters are already near their optimum, which is
        how the policy learner refits after every update.

    Attributes (after fit)
    ----------------------
    f_hyperparameters_ : (m, d + 1) ``[log l, log sigma_f]`` of the f-process, settable.
    h_hyperparameters_ : (m, d + 2) ``[log l, log sigma, log sigma_n]`` of the h-process (in
        standardised z units), settable.
    z_ : (n, m) log-variance observations of the last E step (standardised-target units).
    n_iter_ : EM iterations (M steps) of the slowest output; n_iter_per_output_ : (m,).
    converged_ : bool, every output met the tol rule; delta_theta_ : (m,) last ||delta theta_f||.
    """

    def __init__(self, n_samples=100, tol=1e-4, max_iter=1000, seed=None, optimizer="L-BFGS-B",
                 n_restarts=0, jitter=DEFAULT_JITTER, max_jitter=DEFAULT_MAX_JITTER,
                 h_optimize="every"):
        _check_optimizer(optimizer)
        _check_jitter(jitter, max_jitter)
        if h_optimize not in ("every", "first"):
            raise ValueError(f"h_optimize must be 'every' or 'first'; got {h_optimize!r}")
        self.h_optimize = h_optimize
        if int(n_samples) != n_samples or n_samples < 1:
            raise ValueError(f"n_samples must be an integer >= 1; got {n_samples}")
        if not (np.isfinite(tol) and tol > 0):
            raise ValueError(f"tol must be a finite number > 0; got {tol}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise ValueError(f"max_iter must be an integer >= 1; got {max_iter}")
        if int(n_restarts) != n_restarts or n_restarts < 0:
            raise ValueError(f"n_restarts must be an integer >= 0; got {n_restarts}")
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
        n, d, m = self._X.shape[0], self.n_features_in_, self.n_outputs_
        rng = np.random.default_rng(self.seed)
        method = self.optimizer or "L-BFGS-B"
        theta_f, theta_h, noise = self._initial_state(init, rng)
        # Common random numbers: the base draws of Alg. 1 line 6, once per fit.
        base = rng.standard_normal((m, n, self.n_samples))
        self.z_ = np.empty((n, m))
        self.n_iter_per_output_ = np.zeros(m, dtype=int)
        self.delta_theta_ = np.full(m, np.inf)
        self._z_mean, self._z_std = np.zeros(m), np.ones(m)
        h_bounds = _bounds(d, True, LOG_H_NOISE_BOUNDS)
        f_bounds = _bounds(d, False)
        default_f = np.r_[np.full(d, _DEFAULT_START["log_length"]), _DEFAULT_START["log_signal"]]
        for j in range(m):
            y = self._Y[:, j]
            for t in range(1, self.max_iter + 1):
                # Alg. 1 lines 4-7 (E step): Eq. 1 posterior at the training inputs, M samples
                mean, var = self._training_predictive(theta_f[j], noise[:, j], y, j)
                samples = mean[:, None] + np.sqrt(var)[:, None] * base[j]
                z = np.log(np.maximum(np.mean(0.5 * (y[:, None] - samples) ** 2, axis=1),
                                      Z_FLOOR))
                self.z_[:, j] = z
                z_mean, z_std = _standardiser(z[:, None])
                z_s = (z - z_mean[0]) / z_std[0]
                # h-process: maximise its evidence (warm-started), then Eq. 4 at the inputs
                if t == 1 or self.h_optimize == "every":
                    theta_h[j], _ = _maximise_evidence(
                        theta_h[j], self._X, z_s, None, True, h_bounds, method, 0, rng,
                        self.jitter, self.max_jitter, j)
                self._z_mean[j], self._z_std[j] = z_mean[0], z_std[0]
                noise[:, j] = self._h_mean_at_training(self._h_posterior(theta_h[j], j), j)
                # Alg. 1 line 9 (M step): theta_f maximising Eq. 6 with K_g = diag(exp(mu_h)).
                # The first M step of a warm-started fit starts from the old theta_f or the
                # default hyperparameters, whichever has the higher evidence on the new data:
                # the old theta_f can misfit so badly at the near-zero noise of a noise-free
                # output (evidence -3.1e4 against +2.8e3 at the optimum, usv heading,
                # measured) that L-BFGS-B's first step lands in the box corner, where the
                # relevant lengthscales sit at 1e-3 and the gradient vanishes (evidence -568).
                extra = [default_f] if (t == 1 and init is not None) else []
                new_theta_f, _ = _maximise_evidence(
                    theta_f[j], self._X, y, noise[:, j], False, f_bounds, method, 0, rng,
                    self.jitter, self.max_jitter, j, extra_starts=extra)
                delta = np.linalg.norm(new_theta_f - theta_f[j])
                theta_f[j] = new_theta_f
                self.delta_theta_[j] = delta
                self.n_iter_per_output_[j] = t
                if delta < self.tol:  # Sec. 3.1 stopping rule
                    break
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
        X_user = self._X * self._x_std + self._x_mean
        theta_h = np.tile(np.r_[np.zeros(d), 0.0, np.log(0.5)], (m, 1))
        if isinstance(init, HeteroscedasticGP):
            init._check_fitted()
            theta_f = _as_hyperparameters(init.f_hyperparameters_, m, d + 1,
                                          "init.f_hyperparameters_")
            theta_h = _as_hyperparameters(init.h_hyperparameters_, m, d + 2,
                                          "init.h_hyperparameters_")
            noise = init._noise_variance_std(X_user) * (init._y_std / self._y_std) ** 2
            return theta_f, theta_h, np.maximum(noise, NOISE_VARIANCE_FLOOR)
        if isinstance(init, GP):
            init._check_fitted()
            theta_gp = _as_hyperparameters(init.hyperparameters_, m, d + 2,
                                           "init.hyperparameters_")
            theta_gp = GP(optimizer=self.optimizer, jitter=self.jitter,
                          max_jitter=self.max_jitter).fit(X_user, self._Y, init=theta_gp)
        elif init is None:
            # Alg. 1 starts from a standard GP fit
            theta_gp = GP(optimizer=self.optimizer, n_restarts=self.n_restarts, seed=rng,
                          jitter=self.jitter, max_jitter=self.max_jitter).fit(X_user, self._Y)
        else:
            raise ValueError(
                f"init must be None, a fitted GP or a fitted HeteroscedasticGP; got {type(init)}")
        theta_gp = theta_gp.hyperparameters_
        theta_h[:, :d] = theta_gp[:, :d]
        noise = np.tile(np.exp(2.0 * theta_gp[:, d + 1]), (n, 1))
        return theta_gp[:, :d + 1].copy(), theta_h, noise

    def _training_predictive(self, theta_f, noise, y, output):
        """Eq. 1 mean and variance (noise included) at the training inputs: (n,), (n,)."""
        n, d = y.shape[0], self.n_features_in_
        K = _gram(self._X, theta_f[:d], theta_f[d])
        Ky = K.copy()
        Ky[np.arange(n), np.arange(n)] += noise
        L, jitter = _cholesky(Ky, self.jitter, self.max_jitter, output, theta_f)
        alpha = linalg.cho_solve((L, True), y, check_finite=False)
        g = noise + jitter
        # with Ky = K_f + G: mu = K_f Ky^-1 y = y - G alpha and
        # diag(K_f - K_f Ky^-1 K_f) = g - g^2 diag(Ky^-1)
        L_inv, info = lapack.dtrtri(L, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"dtrtri failed with info={info}")
        inv_diag = np.einsum("ij,ij->j", L_inv, L_inv)
        latent_var = np.maximum(g - g ** 2 * inv_diag, 0.0)
        return y - g * alpha, latent_var + noise

    def _h_posterior(self, theta_h, output):
        """Posterior of the h-process of one output on its standardised z (Eq. 4)."""
        d = self.n_features_in_
        z_s = (self.z_[:, output] - self._z_mean[output]) / self._z_std[output]
        return _Posterior(self._X, z_s, theta_h[:d], theta_h[d], np.exp(2.0 * theta_h[d + 1]),
                          self.jitter, self.max_jitter, output, theta_h)

    def _h_mean_at_training(self, post, output):
        """K_g diagonal exp(mu_h(x_i)) (Eq. 4, noise in K_h), floored: (n,)."""
        d = self.n_features_in_
        z_s = (self.z_[:, output] - self._z_mean[output]) / self._z_std[output]
        # K_h (K_h + s^2 I)^-1 z = z - s^2 alpha
        noise_var = np.exp(2.0 * post.theta[d + 1]) + post.jitter
        mu_h = (z_s - noise_var * post.alpha) * self._z_std[output] + self._z_mean[output]
        return np.maximum(np.exp(mu_h), NOISE_VARIANCE_FLOOR)

    # -- hyperparameters -------------------------------------------------------------------------

    @property
    def f_hyperparameters_(self):
        self._check_fitted()
        return self._theta_f.copy()

    @f_hyperparameters_.setter
    def f_hyperparameters_(self, theta):
        if getattr(self, "_theta_h", None) is None:
            raise ValueError("f_hyperparameters_ can only be set after fit(X, Y)")
        d, m = self.n_features_in_, self.n_outputs_
        theta = _as_hyperparameters(theta, m, d + 1, "f_hyperparameters_")
        self._h_posteriors = [self._h_posterior(self._theta_h[j], j) for j in range(m)]
        self._train_noise = np.stack(
            [self._h_mean_at_training(post, j) for j, post in enumerate(self._h_posteriors)],
            axis=1)
        self._posteriors = [
            _Posterior(self._X, self._Y[:, j], theta[j, :d], theta[j, d],
                       self._train_noise[:, j], self.jitter, self.max_jitter, j, theta[j])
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
        """exp(mu_h(Xs)) in standardised-target units, (k, m); Xs in user units."""
        Xs = self._query(Xs)
        mu_h = np.stack([post.predict(Xs, self._X)[0] for post in self._h_posteriors], axis=1)
        return np.exp(mu_h * self._z_std + self._z_mean)

    def noise_variance(self, Xs):
        """g(x*) = exp(mu_h(x*)) (Eq. 4 posterior mean), original units; (k,) or (k, m)."""
        self._check_fitted()
        return self._shape_output(self._noise_variance_std(Xs) * self._y_std ** 2)

    def predict(self, Xs, noise=True):
        """Eq. 1 mean and variance at Xs: (k, d) -> (k,) or (k, m) each, original units.

        var = k_f** + exp(mu_h(x*)) - k_f*^T (K_f + K_g)^-1 k_f*; noise=False drops exp(mu_h).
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
        d = self.n_features_in_
        theta = (self._theta_f if f_hyperparameters is None else
                 _as_hyperparameters(f_hyperparameters, self.n_outputs_, d + 1,
                                     "f_hyperparameters"))
        lml = np.empty(self.n_outputs_)
        grad = np.empty_like(theta)
        for j in range(self.n_outputs_):
            lml[j], g = _evidence(theta[j], self._X, self._Y[:, j], self._train_noise[:, j],
                                  False, self.jitter, self.max_jitter, j, eval_gradient)
            if eval_gradient:
                grad[j] = g
        lml = lml - self._X.shape[0] * np.log(self._y_std)
        if eval_gradient:
            return self._shape_per_output(lml), (grad[0] if self._y_was_1d else grad)
        return self._shape_per_output(lml)
