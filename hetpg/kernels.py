"""Numerics of exact GP inference with the exponentiated quadratic kernel (paper Sec. 2.5).

The models of ``hetpg.gp`` are built from these pieces; this module knows nothing of
standardisation, multiple outputs or the EM, and works in whatever units it is given (the models
pass standardised ones). Notation: X: (n, d) training inputs, y: (n,) targets of one output,
theta the natural-log hyperparameters of one output,
``[log l_1 .. log l_d, log sigma_f]`` (+ ``[log sigma_n]`` when the noise is learned).

* ``gram``, ``cross_kernel``: ``k(x, x') = sigma_f^2 exp(-0.5 (x - x')^T L (x - x'))`` with
  ``L = diag(l_1^-2 .. l_d^-2)`` (Sec. 2.5).
* ``cholesky``: lower factor of ``K + jitter I``. A fixed ``jitter`` is always added; if the
  factorisation fails it escalates by factors of 10 from ``max(jitter, DEFAULT_JITTER)`` up to
  ``max_jitter``, beyond which a ``numpy.linalg.LinAlgError`` names the output, the jitters
  tried and theta.
* ``Evidence``: Eq. 6, ``log p(y | X) = -n/2 log 2 pi - 1/2 log|K_f + K_g| - 1/2 y^T (K_f +
  K_g)^-1 y`` with ``K_g = sigma_n^2 I`` (learned) and/or a fixed diagonal, its analytic
  gradient wrt theta, and its maximisation in a box (L-BFGS-B, or the paper's CG).
* ``Posterior``: the GP conditioned on (X, y): predictions (Eq. 1 without ``k_g``, Eq. 4) and
  the posterior at the training inputs themselves (the E step of Alg. 1).

Only numpy and scipy are used here.
"""

import dataclasses

import numpy as np
from scipy import linalg, optimize
from scipy.linalg import lapack

__all__ = ["DEFAULT_JITTER", "DEFAULT_MAX_JITTER", "OPTIMIZERS", "Evidence", "Posterior",
           "cholesky", "cross_kernel", "gram", "inverse_weights"]

LOG_2PI = np.log(2.0 * np.pi)

DEFAULT_JITTER = 1e-10
"""Fixed diagonal jitter (like scikit-learn's ``alpha``), and the first level of its escalation."""

DEFAULT_MAX_JITTER = 1e-4
"""Cap of the jitter escalation."""

OPTIMIZERS = ("L-BFGS-B", "CG")
"""The methods ``Evidence.maximise`` accepts."""


def gram(X, log_length, log_signal):
    """Kernel matrix of X: (n, d) with itself, (n, n), with an exact zero self-distance.

    log_length: (d,), log_signal: scalar.
    """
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


def cross_kernel(A, B, log_length, log_signal):
    """Kernel between A: (k, d) and B: (n, d), (k, n), one GEMM."""
    scale = np.exp(-log_length)
    As, Bs = A * scale, B * scale
    sq = (As ** 2).sum(1)[:, None] + (Bs ** 2).sum(1)[None, :] - 2.0 * (As @ Bs.T)
    np.maximum(sq, 0.0, out=sq)
    return np.exp(2.0 * log_signal - 0.5 * sq)


def cholesky(K, jitter, max_jitter, output, theta):
    """Lower Cholesky factor of K + jitter I, K: (n, n), with escalating jitter.

    Returns (L, jitter_used). Raises numpy.linalg.LinAlgError naming `output`, the jitters tried
    and `theta` (the hyperparameters that built K).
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


def inverse_weights(L):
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


@dataclasses.dataclass(frozen=True, eq=False)
class Evidence:
    """Eq. 6 of one output as a function of its log-hyperparameters theta.

    X: (n, d); y: (n,); bounds: one (low, high) per entry of theta (log space) for
    ``maximise``; learn_noise: theta ends with log sigma_n and K_g includes sigma_n^2 I;
    fixed_noise: (n,) diagonal added to K_g, or None; jitter, max_jitter: as for ``cholesky``;
    output: the index named in errors. theta has d + 1 + learn_noise entries.
    """

    X: np.ndarray
    y: np.ndarray
    bounds: list
    learn_noise: bool = True
    fixed_noise: np.ndarray | None = None
    jitter: float = DEFAULT_JITTER
    max_jitter: float = DEFAULT_MAX_JITTER
    output: int = 0

    def value_and_grad(self, theta, eval_gradient=True):
        """Eq. 6 at theta and its gradient wrt theta (None without eval_gradient).

        One Cholesky factorisation per call; raises numpy.linalg.LinAlgError where K cannot be
        factorised (see ``cholesky``).
        """
        X, y = self.X, self.y
        n, d = X.shape
        log_length, log_signal = theta[:d], theta[d]
        K = gram(X, log_length, log_signal)
        Ky = K.copy()
        diag = np.arange(n)
        if self.learn_noise:
            noise_var = np.exp(2.0 * theta[d + 1])
            Ky[diag, diag] += noise_var
        if self.fixed_noise is not None:
            Ky[diag, diag] += self.fixed_noise
        L, _ = cholesky(Ky, self.jitter, self.max_jitter, self.output, theta)
        alpha = linalg.cho_solve((L, True), y, check_finite=False)
        # Eq. 6: -N/2 log 2 pi - 1/2 log|K_f + K_g| - 1/2 y^T (K_f + K_g)^-1 y
        lml = -0.5 * y @ alpha - np.log(np.diag(L)).sum() - 0.5 * n * LOG_2PI
        if not eval_gradient:
            return lml, None
        # d lml / d theta_k = 1/2 tr((alpha alpha^T - K^-1) dK/dtheta_k) = 1/2 sum(W * dK/dtheta_k)
        # with W = alpha alpha^T - P (P from dpotri, see inverse_weights): valid for symmetric dK.
        W = inverse_weights(L)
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
        if self.learn_noise:
            grad[d + 1] = noise_var * np.trace(W)  # dK/dlog sigma_n = 2 sigma_n^2 I
        return lml, grad

    def maximise(self, start, method="L-BFGS-B", extra_starts=(), n_restarts=0, rng=None):
        """Maximise Eq. 6 within ``bounds``; returns the best (theta, lml) found.

        start: (p,) the first start (clipped to the box). extra_starts: further candidate
        starts of which, with `start`, only the one of highest evidence is optimised.
        n_restarts: further starts drawn uniformly from the central part of the box with
        `rng` (a numpy.random.Generator, required when n_restarts > 0). method: "L-BFGS-B"
        (bounded) or "CG" (the paper's; unbounded, so it is run on the projection onto the box).
        Raises the named numpy.linalg.LinAlgError when no point tried can be factorised.
        """
        if method not in OPTIMIZERS:
            raise ValueError(f"method must be one of {OPTIMIZERS}; got {method!r}")
        if n_restarts and rng is None:
            raise ValueError("n_restarts > 0 needs rng, a numpy.random.Generator")
        bounds = self.bounds
        lo, hi = np.array(bounds).T

        def objective(theta):
            try:
                return negative(theta)
            except np.linalg.LinAlgError:
                # A point the search probes where even max_jitter cannot make K positive
                # definite is rejected like an infinitely bad one and the line search backs
                # off, as scikit-learn does; if nothing can be factorised we raise below.
                return np.inf, np.zeros_like(theta)

        def negative(theta):
            if method == "CG":
                # CG has no bounds: evaluate at the projection; clipped coordinates get zero slope.
                clipped = np.clip(theta, lo, hi)
                lml, grad = self.value_and_grad(clipped)
                grad = np.where(clipped == theta, grad, 0.0)
            else:
                lml, grad = self.value_and_grad(theta)
            return -lml, -grad

        def value(theta):
            """Evidence at a point of the box, without the gradient; -inf where K fails."""
            try:
                return self.value_and_grad(theta, eval_gradient=False)[0]
            except np.linalg.LinAlgError:
                return -np.inf

        starts = [np.clip(start, lo, hi)]
        if len(extra_starts):
            # one evaluation per candidate instead of one optimisation each
            candidates = starts + [np.clip(s, lo, hi) for s in extra_starts]
            starts = [candidates[int(np.argmax([value(c) for c in candidates]))]]
        for _ in range(n_restarts):
            # restarts within the central part of the box, where data-scaled optima live
            starts.append(rng.uniform(np.maximum(lo, -2.5), np.minimum(hi, 2.5)))
        best_theta, best_lml = None, -np.inf
        for x0 in starts:
            if method == "CG":
                result = optimize.minimize(objective, x0, jac=True, method="CG",
                                           options={"gtol": 1e-5, "maxiter": 1000})
                theta = np.clip(result.x, lo, hi)
            else:
                result = optimize.minimize(objective, x0, jac=True, method="L-BFGS-B",
                                           bounds=bounds, options={"maxiter": 1000})
                theta = result.x
            lml = -result.fun
            if lml > best_lml:
                best_theta, best_lml = theta, lml
        if best_theta is None:  # nothing could be factorised: raise the named LinAlgError
            negative(starts[0])
        return best_theta, best_lml


class Posterior:
    """The GP conditioned on (X, y) with diagonal noise: Cholesky factor and weights.

    X: (n, d); y: (n,); theta: (d + 1,) or longer, of which ``[log l (d), log sigma_f]`` build
    K_f (the whole of theta is kept for errors and callers); noise: (n,) or scalar diagonal G.
    Attributes: L, the lower factor of K_f + G + jitter I; jitter, the jitter that factorised;
    alpha = (K_f + G + jitter I)^-1 y: (n,).
    """

    def __init__(self, X, y, theta, noise, jitter=DEFAULT_JITTER, max_jitter=DEFAULT_MAX_JITTER,
                 output=0):
        n, d = X.shape
        log_length, log_signal = theta[:d], theta[d]
        K = gram(X, log_length, log_signal)
        K[np.arange(n), np.arange(n)] += noise
        self.L, self.jitter = cholesky(K, jitter, max_jitter, output, theta)
        self.alpha = linalg.cho_solve((self.L, True), y, check_finite=False)
        self.log_length, self.log_signal, self.theta = log_length, log_signal, theta
        self._L_inv = None

    def __getstate__(self):
        # L^-1 is a cache, rebuilt on the next predict: pickled models stay a third smaller.
        return {**self.__dict__, "_L_inv": None}

    def predict(self, Xs, X):
        """Latent mean and variance at Xs: (k, d) -> (k,), (k,); X: the (n, d) conditioned on."""
        Ks = cross_kernel(Xs, X, self.log_length, self.log_signal)
        mean = Ks @ self.alpha
        if self._L_inv is None:
            # L^-1 once per conditioning makes each predict's variance one matrix product
            self._L_inv = linalg.solve_triangular(self.L, np.eye(len(self.L)), lower=True,
                                                  check_finite=False)
        V = self._L_inv @ Ks.T
        var = np.exp(2.0 * self.log_signal) - np.einsum("ij,ij->j", V, V)
        return mean, np.maximum(var, 0.0)

    def training_mean(self, y, noise):
        """Posterior mean at the training inputs, K_f (K_f + G)^-1 y = y - G alpha: (n,).

        y and noise: those the posterior was conditioned on (G includes the jitter used).
        """
        return y - (noise + self.jitter) * self.alpha

    def training_latent_variance(self, noise):
        """Latent posterior variance at the training inputs: (n,).

        diag(K_f - K_f (K_f + G)^-1 K_f) = g - g^2 diag((K_f + G)^-1), g = noise + jitter.
        """
        g = noise + self.jitter
        L_inv, info = lapack.dtrtri(self.L, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"dtrtri failed with info={info}")
        inv_diag = np.einsum("ij,ij->j", L_inv, L_inv)
        return np.maximum(g - g ** 2 * inv_diag, 0.0)
