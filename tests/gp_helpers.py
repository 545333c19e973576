"""Shared helpers of the hetpg.gp numerics tests (test_gp_linalg, test_gp_evidence,
test_gp_search)."""

import numpy as np

BOX = (-7.0, 7.0)


def problem(seed, n=40, d=3):
    """rng, X: (n, d) and standardised y: (n,) of a smooth function with small noise."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d))
    y = np.sin(X[:, 0]) + 0.5 * X[:, -1] + 0.1 * rng.standard_normal(n)
    return rng, X, (y - y.mean()) / y.std()


def dense_kernel(A, B, theta):
    """The exponentiated quadratic kernel between A and B, by broadcasting."""
    d = A.shape[1]
    diff = (A[:, None, :] - B[None, :, :]) / np.exp(theta[:d])
    return np.exp(2 * theta[d] - 0.5 * np.sum(diff ** 2, axis=-1))


def central_differences(f, theta, step=1e-5):
    """The gradient of f at theta by central differences."""
    grad = np.zeros_like(theta)
    for k in range(theta.size):
        e = np.zeros_like(theta)
        e[k] = step
        grad[k] = (f(theta + e) - f(theta - e)) / (2 * step)
    return grad
