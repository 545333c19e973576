"""Eq. 6, the log evidence of one output, and its analytic gradient.

``log p(y | X) = -n/2 log 2 pi - 1/2 log|K_f + K_g| - 1/2 y^T (K_f + K_g)^-1 y`` with ``K_g =
sigma_n^2 I`` (learned) and/or a fixed diagonal, as a function of the natural-log
hyperparameters theta (layout in ``hetpg.gp.linalg``). ``Evidence`` is the function;
``EvidencePoint`` its value at one theta (the factor on construction, the gradient on demand).
Its maximisation is ``hetpg.gp.search``.
"""

import dataclasses

import numpy as np
from scipy import linalg

from hetpg.gp.linalg import DEFAULT_JITTER, DEFAULT_MAX_JITTER, cholesky, gram, inverse_lower

__all__ = ["Evidence", "EvidencePoint"]

LOG_2PI = np.log(2.0 * np.pi)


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
        # Eq. 6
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

    X: (n, d); y: (n,); bounds: one (low, high) per entry of theta (log space), the box its
    maximisation (``hetpg.gp.search``) keeps to; learn_noise: theta ends with log sigma_n and
    K_g includes sigma_n^2 I; fixed_noise: (n,) diagonal added to K_g, or None; jitter,
    max_jitter: as for ``hetpg.gp.linalg.cholesky``; output: the index named in errors. theta
    has d + 1 + learn_noise entries.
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
