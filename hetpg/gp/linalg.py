"""The linear algebra of exact GP inference with the exponentiated quadratic kernel (Sec. 2.5).

Works in whatever units it is given (the models pass standardised ones) and knows nothing of
standardisation, outputs or the EM. X: (n, d) inputs, theta the natural-log hyperparameters of
one output, ``[log l_1 .. log l_d, log sigma_f]`` (+ ``[log sigma_n]`` where a noise is learned).

* ``gram``, ``cross_kernel``: ``k(x, x') = sigma_f^2 exp(-0.5 (x - x')^T L (x - x'))`` with
  ``L = diag(l_1^-2 .. l_d^-2)``.
* ``cholesky``: lower factor of ``K + jitter I``; the jitter escalates by factors of 10 from
  ``max(jitter, DEFAULT_JITTER)`` up to ``max_jitter``, beyond which a
  ``numpy.linalg.LinAlgError`` names the output, the jitters tried and theta.
* ``triangular_inverse``, ``inverse_lower``: ``L^-1`` and the lower triangle of ``(L L^T)^-1``.
* ``Posterior``: the GP conditioned on (X, y): predictions (Eq. 1 without ``k_g``, Eq. 4) and the
  posterior at the training inputs themselves (the E step of Alg. 1).
"""

import numpy as np
from scipy import linalg
from scipy.linalg import blas, lapack

__all__ = ["DEFAULT_JITTER", "DEFAULT_MAX_JITTER", "Posterior", "cholesky", "cross_kernel",
           "gram", "inverse_lower", "triangular_inverse"]

DEFAULT_JITTER = 1e-10
"""Fixed diagonal jitter (like scikit-learn's ``alpha``), and the first level of its escalation."""

DEFAULT_MAX_JITTER = 1e-4
"""Cap of the jitter escalation."""

TRTRI_LEAF = 64
"""Block size up to which ``triangular_inverse`` hands over to LAPACK dtrtri."""


def gram(X, log_length, log_signal):
    """Kernel matrix of X: (n, d) with itself, (n, n), with an exact zero self-distance.

    log_length: (d,), log_signal: scalar.
    """
    # log k(x_i, x_j) = (log sigma_f^2 - |s_i|^2 / 2) + (same for j) + s_i . s_j, s = x / l:
    # one GEMM. Rounding can make a squared distance slightly negative (k above sigma_f^2 by
    # ~1e-16 relative), which is harmless; the diagonal is set exactly.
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
    triangular matrix products (BLAS dtrmm) per level and LAPACK dtrtri on blocks up to `leaf`,
    so that dtrtri's arithmetic runs in larger BLAS-3 calls (timings: docs/notes/gp.md).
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
    (equal to rounding and faster: docs/notes/refit-speed.md).
    """
    P, info = lapack.dlauum(triangular_inverse(L), lower=1, overwrite_c=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"dlauum failed with info={info}")
    return P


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
        """The Posterior of a ``hetpg.gp.evidence.EvidencePoint`` that kept its factor (no new
        factorisation). X, y: those of the point's Evidence; the noise is the Evidence's K_g.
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
        # L^-1 is a cache, rebuilt on the next predict: pickles leave it out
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
