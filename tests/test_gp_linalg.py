"""Tests of hetpg.gp.linalg against dense linear algebra: kernels, Cholesky with escalating
jitter, the triangular inverses and the conditioned Posterior."""

import pickle

import numpy as np
import pytest
from gp_helpers import dense_kernel, problem

from hetpg.gp.linalg import (
    Posterior,
    cholesky,
    cross_kernel,
    gram,
    inverse_lower,
    triangular_inverse,
)


def test_kernels_match_dense_formula():
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(7, 3)), rng.normal(size=(5, 3))
    theta = np.array([0.3, -0.2, 0.1, 0.4])
    np.testing.assert_allclose(gram(A, theta[:3], theta[3]), dense_kernel(A, A, theta),
                               rtol=1e-12)
    np.testing.assert_allclose(cross_kernel(A, B, theta[:3], theta[3]),
                               dense_kernel(A, B, theta), rtol=1e-12)
    assert np.all(np.diag(gram(A, theta[:3], theta[3])) == np.exp(2 * theta[3]))


@pytest.mark.parametrize("n", [6, 300])
def test_inverse_lower_is_the_lower_triangle_of_k_inverse(n):
    """inverse_lower against numpy's inverse (and triangular_inverse against the identity),
    across the recursion's leaves (n = 300 with leaf 64 and 7)."""
    rng = np.random.default_rng(5)
    A = rng.normal(size=(n, n))
    K = A @ A.T + n * np.eye(n)
    L, jitter = cholesky(K, 0.0, 0.0, 0, [])
    assert jitter == 0.0
    P = inverse_lower(L)
    expected = np.linalg.inv(K)
    np.testing.assert_allclose(P, np.tril(expected), rtol=1e-9,
                               atol=1e-12 * np.abs(expected).max())
    assert np.all(np.triu(P, 1) == 0.0)
    for leaf in (64, 7):
        np.testing.assert_allclose(triangular_inverse(L, leaf=leaf) @ L, np.eye(n), atol=1e-12)


def test_cholesky_escalates_and_names_what_it_tried():
    K = np.ones((4, 4)) - 1e-6 * np.eye(4)  # smallest eigenvalue -1e-6
    with pytest.raises(np.linalg.LinAlgError) as info:
        cholesky(K, 0.0, 1e-9, 3, np.array([1.5, -2.0]))
    message = str(info.value)
    assert "output 3" in message and "0.0e+00, 1.0e-10, 1.0e-09" in message
    assert "max_jitter=1.0e-09" in message and "1.5" in message
    L, jitter = cholesky(K, 0.0, 1e-5, 3, [])
    assert jitter == pytest.approx(1e-5)
    np.testing.assert_allclose(L @ L.T, K + jitter * np.eye(4), atol=1e-12)


def test_posterior_matches_dense_algebra():
    rng, X, y = problem(6, n=30)
    d = X.shape[1]
    theta = np.r_[rng.normal(0.0, 0.3, d), 0.2]
    noise = np.exp(rng.normal(-2.0, 0.5, len(y)))
    post = Posterior(X, y, theta, noise)
    K = dense_kernel(X, X, theta)
    Ky = K + np.diag(noise + post.jitter)
    np.testing.assert_allclose(post.training_mean(y, noise), K @ np.linalg.solve(Ky, y),
                               rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(post.training_latent_variance(noise),
                               np.diag(K - K @ np.linalg.solve(Ky, K)), rtol=1e-6, atol=1e-12)
    Xs = rng.normal(size=(9, d))
    Ks = dense_kernel(Xs, X, theta)
    mean, var = post.predict(Xs, X)
    np.testing.assert_allclose(mean, Ks @ np.linalg.solve(Ky, y), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(var, np.exp(2 * theta[d]) - np.sum(Ks.T * np.linalg.solve(Ky, Ks.T),
                                                                  axis=0), rtol=1e-6, atol=1e-12)


def test_pickled_posterior_leaves_out_its_prediction_cache():
    _, X, y = problem(7, n=50)
    post = Posterior(X, y, np.zeros(4), 0.1)
    before = len(pickle.dumps(post))
    first = post.predict(X[:3], X)
    assert len(pickle.dumps(post)) == before
    again = pickle.loads(pickle.dumps(post)).predict(X[:3], X)
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
