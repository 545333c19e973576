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
  gradient wrt theta (``EvidencePoint``: the factor on construction, the gradient on demand),
  its maximisation in a box (``maximise``: L-BFGS-B, or the paper's CG) and, for the EM's
  repeated maximisations of one output, ``ascend``: a trust-region BFGS ascent that starts
  from a curvature carried over from the last maximisation and stops as ``Stopping`` says.
* ``Posterior``: the GP conditioned on (X, y): predictions (Eq. 1 without ``k_g``, Eq. 4) and
  the posterior at the training inputs themselves (the E step of Alg. 1).

Only numpy and scipy are used here.
"""

import dataclasses

import numpy as np
from scipy import linalg, optimize
from scipy.linalg import blas, lapack

__all__ = ["DEFAULT_JITTER", "DEFAULT_MAX_JITTER", "OPTIMIZERS", "Evidence", "EvidencePoint",
           "Posterior", "Stopping", "cholesky", "cross_kernel", "gram", "inverse_lower",
           "triangular_inverse"]

LOG_2PI = np.log(2.0 * np.pi)

DEFAULT_JITTER = 1e-10
"""Fixed diagonal jitter (like scikit-learn's ``alpha``), and the first level of its escalation."""

DEFAULT_MAX_JITTER = 1e-4
"""Cap of the jitter escalation."""

OPTIMIZERS = ("L-BFGS-B", "CG")
"""The methods ``Evidence.maximise`` accepts."""

TRTRI_LEAF = 64
"""Block size up to which ``triangular_inverse`` hands over to LAPACK dtrtri."""

# The trust-region BFGS ascent of Evidence.ascend (gains are in nats; "per point" ones are
# multiplied by n). Tuned on the learner's refits (docs/notes/refit-speed.md).
TRUST_RADIUS = 1.0
"""Initial trust radius (log units)."""

MAX_STEP = 4.0
"""Largest trust radius (log units)."""

TRIALS = 6
"""Rejected trial steps in a row after which the ascent gives up (or hands over)."""

STALL_GAIN = 1e-4
"""Per point: an ascent whose trial steps keep failing with more predicted gain than this hands
over to L-BFGS-B (a carried curvature that misleads); below it, the failures are the evidence's
rounding noise near the optimum (a stop)."""

PGTOL = 1e-5
"""An ascent that has not moved stops only where the free gradient is below this (scipy's
L-BFGS-B projected-gradient test), or its step below ``Stopping.step_tol``."""

GAIN_FRACTION = 0.01
"""An ascent that has moved stops when the gain it predicts is below this fraction of the gain
it made (and below ``Stopping.gain_tol``): about 10 % of its distance on a quadratic."""


def gram(X, log_length, log_signal):
    """Kernel matrix of X: (n, d) with itself, (n, n), with an exact zero self-distance.

    log_length: (d,), log_signal: scalar.
    """
    # log k(x_i, x_j) = (log sigma_f^2 - |s_i|^2 / 2) + (same for j) + s_i . s_j, s = x / l:
    # one GEMM and three passes over (n, n). Rounding can make a squared distance slightly
    # negative (k above sigma_f^2 by ~1e-16 relative), which is harmless; the diagonal is set.
    Xs = X * np.exp(-log_length)
    half = log_signal - 0.5 * np.einsum("ij,ij->i", Xs, Xs)
    K = Xs @ Xs.T
    K += half[:, None]
    K += half[None, :]
    np.exp(K, out=K)
    np.fill_diagonal(K, np.exp(2.0 * log_signal))
    return K


def cross_kernel(A, B, log_length, log_signal):
    """Kernel between A: (k, d) and B: (n, d), (k, n), one GEMM."""
    scale = np.exp(-log_length)
    As, Bs = A * scale, B * scale
    sq = (As ** 2).sum(1)[:, None] + (Bs ** 2).sum(1)[None, :] - 2.0 * (As @ Bs.T)
    np.maximum(sq, 0.0, out=sq)
    return np.exp(2.0 * log_signal - 0.5 * sq)


def cholesky(K, jitter, max_jitter, output, theta, diagonal=()):
    """Lower Cholesky factor of K + sum(diagonal) I + jitter I, K: (n, n), with escalating jitter.

    diagonal: scalars or (n,) arrays added to the diagonal in turn (K itself is not modified:
    one copy per attempt). Returns (L, jitter_used). Raises numpy.linalg.LinAlgError naming
    `output`, the jitters tried and `theta` (the hyperparameters that built K).
    """
    tried = []
    level = jitter
    diag = np.arange(K.shape[0])
    while True:
        Kj = K.copy()
        for extra in diagonal:
            Kj[diag, diag] += extra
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


def triangular_inverse(L, leaf=TRTRI_LEAF):
    """Inverse of the lower triangular L: (n, n) (upper triangle zero), as a new array.

    Recursive halving, inv([[A, 0], [B, C]]) = [[A^-1, 0], [-C^-1 B A^-1, C^-1]]: two
    triangular matrix products (BLAS dtrmm) per level and LAPACK dtrtri on blocks up to `leaf`.
    dtrtri's arithmetic in larger BLAS-3 calls: 1.8x faster than OpenBLAS dtrtri at n = 400
    and 800 on one thread (docs/notes/refit-speed.md).
    """
    n = L.shape[0]
    if n <= leaf:
        inverse, info = lapack.dtrtri(L, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"dtrtri failed with info={info}")
        return inverse
    h = n // 2
    inverse = np.zeros_like(L)
    inverse[:h, :h] = triangular_inverse(L[:h, :h], leaf)
    inverse[h:, h:] = triangular_inverse(L[h:, h:], leaf)
    block = blas.dtrmm(1.0, inverse[:h, :h], L[h:, :h], side=1, lower=1)  # B A^-1
    inverse[h:, :h] = blas.dtrmm(-1.0, inverse[h:, h:], block, side=0, lower=1)
    return inverse


def inverse_lower(L):
    """Lower triangle of (L L^T)^-1 with the upper triangle zero: (n, n), L lower triangular.

    What LAPACK dpotri returns, computed as L^-T L^-1 with ``triangular_inverse`` and dlauum
    (1.2-1.6x faster than dpotri, equal to rounding).
    """
    P, info = lapack.dlauum(triangular_inverse(L), lower=1, overwrite_c=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"dlauum failed with info={info}")
    return P


@dataclasses.dataclass(frozen=True)
class Stopping:
    """When ``Evidence.ascend`` stops. Gains are per data point (``ascend`` multiplies them by n).

    An ascent that has moved stops when the gain its quadratic model still predicts is below
    ``gain_floor`` (a crawl along a plateau), or below ``gain_tol`` and either below
    ``GAIN_FRACTION`` of the gain it made or with a quasi-Newton step below
    ``max(step_tol, rel_step_tol * distance moved)`` (directions flatter than ``flat_gain``
    over a unit step are not counted in that step, only their gain). Before its first step it
    stops only at an optimum: a free gradient below ``PGTOL``, a step below ``step_tol`` or a
    gain below ``start_gain_tol``. ``max_steps`` caps the accepted and rejected steps.
    """

    step_tol: float = 1e-5
    rel_step_tol: float = 0.0
    gain_tol: float = np.inf
    gain_floor: float = 0.0
    start_gain_tol: float = 0.0
    flat_gain: float = 1e-6
    max_steps: int = 200


class EvidencePoint:
    """Eq. 6 of an ``Evidence`` at one theta: factor, alpha and value on construction, the
    gradient on demand (``gradient()``, computed once).

    A search pays one factorisation per rejected trial point and the inverse only where it
    accepts. Attributes: theta; lml; L, the lower factor of K_f + K_g + jitter I (released by
    ``gradient()`` unless keep_factor); jitter, the jitter that factorised; alpha = (K_f + K_g
    + jitter I)^-1 y: (n,); inv_diag, diag((K_f + K_g + jitter I)^-1): (n,), set by
    ``gradient()`` (with alpha, what the E step of Alg. 1 needs). Raises the named
    numpy.linalg.LinAlgError of ``cholesky`` where K cannot be factorised.
    """

    def __init__(self, evidence, theta, keep_factor=True):
        X, y = evidence.X, evidence.y
        n, d = X.shape
        self.theta = theta
        self._evidence, self._keep_factor = evidence, keep_factor
        K = gram(X, theta[:d], theta[d])
        diagonal = []
        if evidence.learn_noise:
            self._noise_var = np.exp(2.0 * theta[d + 1])
            diagonal.append(self._noise_var)
        if evidence.fixed_noise is not None:
            diagonal.append(evidence.fixed_noise)
        self.L, self.jitter = cholesky(K, evidence.jitter, evidence.max_jitter, evidence.output,
                                       theta, diagonal)
        self.alpha = linalg.cho_solve((self.L, True), y, check_finite=False)
        # Eq. 6: -N/2 log 2 pi - 1/2 log|K_f + K_g| - 1/2 y^T (K_f + K_g)^-1 y
        self.lml = -0.5 * y @ self.alpha - np.log(np.diag(self.L)).sum() - 0.5 * n * LOG_2PI
        self._K = K
        self._grad = None
        self.inv_diag = None

    def gradient(self):
        """d lml / d theta: theta's shape."""
        if self._grad is not None:
            return self._grad
        X, theta, alpha, K = self._evidence.X, self.theta, self.alpha, self._K
        n, d = X.shape
        # d lml / d theta_k = 1/2 tr(W dK/dtheta_k), W = alpha alpha^T - Ky^-1, and
        # dK/dlog l_k = K * D_k / l_k^2 with D_k[i, j] = (x_ik - x_jk)^2, dK/dlog sigma_f = 2 K.
        # For symmetric WK = W * K, sum(WK * D_k) = sum_i x_ik^2 (r_i + c_i) - 2 x_k^T WK x_k
        # (r, c: row and column sums), so WK enters through its sums, its products with X and
        # its total. WK = A - S with A = alpha alpha^T * K, whose sums are K @ [alpha,
        # alpha * X], and S = Ky^-1 * K, built from the lower triangle of Ky^-1 only.
        KB = K @ np.column_stack([alpha, alpha[:, None] * X])
        P = inverse_lower(self.L)
        if not self._keep_factor:
            self.L = None
        self.inv_diag = np.diag(P).copy()
        S = np.multiply(P, K, out=P)  # lower triangle of S (the upper one of P is zero)
        self._K = None
        s_diag = np.diag(S).copy()
        SB = S @ np.column_stack([np.ones(n), X])  # row sums and S X of the lower triangle
        rows_cols = 2.0 * alpha * KB[:, 0] - 2.0 * (SB[:, 0] + S.sum(axis=0) - s_diag)
        quad = (np.einsum("ik,ik->k", alpha[:, None] * X, KB[:, 1:])
                - 2.0 * np.einsum("ik,ik->k", X, SB[:, 1:]) + s_diag @ X ** 2)
        grad = np.empty_like(theta)
        grad[:d] = 0.5 * ((X ** 2).T @ rows_cols - 2.0 * quad) * np.exp(-2.0 * theta[:d])
        grad[d] = alpha @ KB[:, 0] - (2.0 * SB[:, 0].sum() - s_diag.sum())
        if self._evidence.learn_noise:  # dK/dlog sigma_n = 2 sigma_n^2 I
            grad[d + 1] = self._noise_var * (alpha @ alpha - self.inv_diag.sum())
        self._grad = grad
        return grad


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

    def point(self, theta, keep_factor=True):
        """The ``EvidencePoint`` at theta (one Cholesky factorisation)."""
        return EvidencePoint(self, theta, keep_factor)

    def value_and_grad(self, theta, eval_gradient=True):
        """Eq. 6 at theta and its gradient wrt theta (None without eval_gradient).

        One Cholesky factorisation per call; raises numpy.linalg.LinAlgError where K cannot be
        factorised (see ``cholesky``).
        """
        point = EvidencePoint(self, theta, keep_factor=False)
        return point.lml, (point.gradient() if eval_gradient else None)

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


    def ascend(self, start, curvature=None, extra_starts=(), stopping=Stopping(),
               keep_factor=False):
        """Maximise Eq. 6 in the box from a carried curvature, as exactly as `stopping` asks.

        For the EM's repeated maximisations of one output, whose optimum moves a little from
        one to the next: starts from the best (one factorisation each) of `start` and
        `extra_starts`; with `curvature` (p, p), an approximation of the -Hessian left by the
        last maximisation of this output (or None), runs a projected trust-region BFGS ascent
        from it, where a Newton step or two reach a nearby optimum. Without a curvature (a cold
        start), or when the ascent stalls with much gain predicted (a curvature that misleads),
        runs L-BFGS-B as ``maximise`` does and keeps its final curvature estimate.
        Returns (point, curvature): the ``EvidencePoint`` reached, its gradient computed (so
        its alpha and inv_diag serve the E step; keep_factor keeps its factor L too), and the
        curvature to carry on (None if L-BFGS-B left none that is positive definite).
        """
        lo, hi = np.array(self.bounds, dtype=float).T
        n = len(self.y)

        def evaluate(theta):
            try:
                return EvidencePoint(self, theta, keep_factor)
            except np.linalg.LinAlgError:
                return None  # rejected like an infinitely bad point (see maximise)

        candidates = [np.clip(start, lo, hi)] + [np.clip(s, lo, hi) for s in extra_starts]
        points = [evaluate(c) for c in candidates]
        values = [-np.inf if p is None else p.lml for p in points]
        point = points[int(np.argmax(values))]
        if point is None:  # nothing could be factorised: raise the named LinAlgError
            EvidencePoint(self, candidates[0])
        if curvature is not None and curvature.shape == (len(lo), len(lo)):
            point, curvature, stalled = _bfgs_ascent(point, evaluate, lo, hi, curvature,
                                                     stopping, n)
            if not stalled:
                return point, curvature
        # No curvature to carry, or the ascent stalled far from an optimum: L-BFGS-B from
        # there. (Stopping it early and polishing with the ascent was tried: its end point then
        # differs and later fits land in other optima, measured worse on the noisy outputs.)
        return _lbfgsb(point, evaluate, self.bounds)


def _lbfgsb(point, evaluate, bounds):
    """L-BFGS-B from `point` as ``Evidence.maximise`` runs it; returns (final point, gradient
    computed; the inverse of L-BFGS-B's last inverse-Hessian estimate, or None)."""
    last = {"point": point}

    def objective(theta):
        p = last["point"]
        if p is None or not np.array_equal(p.theta, theta):
            p = evaluate(np.array(theta))
            last["point"] = p
        if p is None:
            return np.inf, np.zeros_like(theta)
        return -p.lml, -p.gradient()

    result = optimize.minimize(objective, point.theta, jac=True, method="L-BFGS-B",
                               bounds=bounds, options={"maxiter": 1000})
    final = last["point"]
    if final is None or not np.array_equal(final.theta, result.x):
        final = evaluate(np.array(result.x))
        if final is None:
            final = point
    final.gradient()
    try:
        inverse = result.hess_inv.todense()
        curvature = np.linalg.inv(0.5 * (inverse + inverse.T))
        curvature = 0.5 * (curvature + curvature.T)
        np.linalg.cholesky(curvature)
    except (AttributeError, np.linalg.LinAlgError):
        curvature = None
    return final, curvature


def _trust_region_step(w, V, g, radius):
    """argmax g.s - s.H.s / 2 subject to ||s|| <= radius; H = V diag(w) V^T, w > 0."""
    c = V.T @ g
    mu = 0.0  # Newton's method on 1 / ||s(mu)|| - 1 / radius (the secular equation)
    for _ in range(50):
        s = c / (w + mu)
        norm = np.linalg.norm(s)
        if norm <= radius * (1 + 1e-3) and (mu == 0.0 or norm >= radius * (1 - 1e-3)):
            break
        mu = max(mu + (norm / radius - 1.0) * norm ** 2 / np.sum(c ** 2 / (w + mu) ** 3), 0.0)
    return V @ (c / (w + mu))


def _bfgs_ascent(point, evaluate, lo, hi, curvature, stopping, n):
    """Projected trust-region BFGS ascent on the box [lo, hi] from `point` with the -Hessian
    approximation `curvature` (see ``Evidence.ascend``; `stopping` per point, n points).

    The trust region (radius TRUST_RADIUS at first, at most MAX_STEP) keeps the steps short
    along directions the curvature knows little about (a length scale on a plateau); a
    rejected trial costs one factorisation, no inverse. Powell's damping keeps the BFGS update
    positive definite. Returns (final point, updated curvature, stalled): stalled when TRIALS
    trials in a row were rejected while the predicted gain exceeded STALL_GAIN (a failure at a
    smaller gain is the evidence's rounding noise near the optimum: a stop).
    """
    first, H = point, curvature.copy()
    gain_tol, gain_floor = stopping.gain_tol * n, stopping.gain_floor * n
    start_gain_tol, flat_gain = stopping.start_gain_tol * n, stopping.flat_gain * n
    g = point.gradient()
    radius, rejected = TRUST_RADIUS, 0
    for _ in range(stopping.max_steps):
        x = point.theta
        free = ~(((x <= lo) & (g < 0)) | ((x >= hi) & (g > 0)))
        if not free.any():
            break
        w, V = np.linalg.eigh(H[np.ix_(free, free)])
        if not w[0] > 1e-12 * abs(w[-1]):  # lost definiteness: restart from a scaled identity
            H = np.eye(len(x)) * max(np.linalg.norm(g), 1e-8)
            w, V = np.linalg.eigh(H[np.ix_(free, free)])
        c = V.T @ g[free]
        gains = 0.5 * c ** 2 / w
        # Plateaus (curvature below 2 flat_gain: less than flat_gain of evidence over a unit
        # step, e.g. the length scale of an irrelevant input) are not crawled along: their gain
        # must be small, their step length does not count.
        flat = w < 2.0 * flat_gain
        size = np.linalg.norm((c / w)[~flat])
        gain, flat_ok = gains.sum(), gains[flat].sum() <= flat_gain
        if point is first:  # no step taken: stop only at an optimum (L-BFGS-B's pgtol)
            if (np.abs(g[free]).max() <= PGTOL or (size <= stopping.step_tol and flat_ok)
                    or gain <= start_gain_tol):
                break
        elif (gain <= gain_floor
              or (gain <= gain_tol and gain <= GAIN_FRACTION * (point.lml - first.lml))
              or (gain <= gain_tol and flat_ok
                  and size <= max(stopping.step_tol,
                                  stopping.rel_step_tol * np.linalg.norm(x - first.theta)))):
            break
        step = np.zeros_like(x)
        step[free] = V @ (c / w) if np.linalg.norm(c / w) <= radius else \
            _trust_region_step(w, V, g[free], radius)
        s = np.clip(x + step, lo, hi) - x
        predicted = g @ s - 0.5 * s @ H @ s
        trial = evaluate(x + s) if predicted > 0 else None
        ratio = -np.inf if trial is None else (trial.lml - point.lml) / predicted
        if ratio < 0.25:
            radius = 0.25 * np.linalg.norm(s)
        elif ratio > 0.75 and np.linalg.norm(s) > 0.99 * radius:
            radius = min(2.0 * radius, MAX_STEP)
        if not ratio > 1e-4:
            rejected += 1
            if rejected >= TRIALS or radius < 1e-10:
                return point, H, gain > STALL_GAIN * n
            continue
        rejected = 0
        g_new = trial.gradient()
        v = g - g_new  # change of the gradient of -lml
        Hs = H @ s
        sHs, sv = s @ Hs, s @ v
        if sHs > 0:
            if sv < 0.2 * sHs:  # Powell's damping keeps H positive definite
                w = 0.8 * sHs / (sHs - sv)
                v = w * v + (1.0 - w) * Hs
                sv = s @ v
            H = H - np.outer(Hs, Hs) / sHs + np.outer(v, v) / sv
        point, g = trial, g_new
    return point, H, False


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

    @classmethod
    def from_point(cls, point, X, y):
        """The Posterior of an ``EvidencePoint`` that kept its factor (no new factorisation).

        X, y: those of the point's Evidence; the Posterior's noise is the Evidence's K_g.
        """
        if point.L is None:
            raise ValueError("the EvidencePoint released its factor: build it with keep_factor")
        post = cls.__new__(cls)
        d = X.shape[1]
        post.L, post.jitter, post.alpha = point.L, point.jitter, point.alpha
        post.log_length, post.log_signal, post.theta = point.theta[:d], point.theta[d], point.theta
        post._L_inv = None
        return post

    def conditioned_on(self, y):
        """The same GP (inputs, theta, noise: the same factor) conditioned on other targets y:
        (n,), with one triangular solve."""
        post = type(self).__new__(type(self))
        post.__dict__.update(self.__dict__)
        post.alpha = linalg.cho_solve((self.L, True), y, check_finite=False)
        return post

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
        L_inv = triangular_inverse(self.L)
        inv_diag = np.einsum("ij,ij->j", L_inv, L_inv)
        return np.maximum(g - g ** 2 * inv_diag, 0.0)
