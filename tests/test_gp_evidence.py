"""Tests of hetpg.gp.evidence (Eq. 6 and its gradient) against scikit-learn's evidence and
gradient, finite differences and dense linear algebra."""

import numpy as np
import pytest
from gp_helpers import BOX, central_differences, dense_kernel, problem
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from hetpg.gp.evidence import Evidence
from hetpg.gp.linalg import DEFAULT_JITTER, Posterior


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_evidence_and_gradient_match_sklearn(seed):
    """Eq. 6 with a learned noise against GaussianProcessRegressor at the same point.

    scikit-learn's theta is [log sigma_f^2, log l, log sigma_n^2]: our log sigma gradients are
    twice its.
    """
    rng, X, y = problem(seed)
    d = X.shape[1]
    theta = rng.normal(0.0, 0.7, d + 2)
    lml, grad = Evidence(X, y, [BOX] * (d + 2)).value_and_grad(theta)
    kernel = (ConstantKernel(1.0) * RBF(np.ones(d)) + WhiteKernel(1.0))
    sk = GaussianProcessRegressor(kernel, alpha=DEFAULT_JITTER, optimizer=None).fit(X, y)
    sk_theta = np.r_[2 * theta[d], theta[:d], 2 * theta[d + 1]]
    sk_lml, sk_grad = sk.log_marginal_likelihood(sk_theta, eval_gradient=True)
    np.testing.assert_allclose(lml, sk_lml, rtol=1e-10)
    np.testing.assert_allclose(grad, np.r_[sk_grad[1:d + 1], 2 * sk_grad[0], 2 * sk_grad[-1]],
                               rtol=1e-7, atol=1e-9)


def test_evidence_with_fixed_noise_matches_sklearn():
    rng, X, y = problem(3)
    d = X.shape[1]
    fixed = np.exp(rng.normal(-2.0, 0.5, len(y)))
    theta = rng.normal(0.0, 0.5, d + 1)
    lml, grad = Evidence(X, y, [BOX] * (d + 1), learn_noise=False,
                         fixed_noise=fixed).value_and_grad(theta)
    sk = GaussianProcessRegressor(ConstantKernel(1.0) * RBF(np.ones(d)),
                                  alpha=fixed + DEFAULT_JITTER, optimizer=None).fit(X, y)
    sk_lml, sk_grad = sk.log_marginal_likelihood(np.r_[2 * theta[d], theta[:d]],
                                                 eval_gradient=True)
    np.testing.assert_allclose(lml, sk_lml, rtol=1e-10)
    np.testing.assert_allclose(grad, np.r_[sk_grad[1:], 2 * sk_grad[0]], rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("learn_noise", [True, False])
def test_evidence_gradient_matches_finite_differences(learn_noise):
    rng, X, y = problem(4, n=30, d=2)
    p = X.shape[1] + 1 + learn_noise
    fixed = None if learn_noise else np.full(len(y), 0.05)
    evidence = Evidence(X, y, [BOX] * p, learn_noise=learn_noise, fixed_noise=fixed)
    theta = rng.normal(0.0, 0.7, p)
    lml, grad = evidence.value_and_grad(theta)
    assert evidence.value_and_grad(theta, eval_gradient=False) == (lml, None)
    numeric = central_differences(lambda t: evidence.value_and_grad(t, False)[0], theta)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6)


def test_evidence_point_matches_value_and_grad_and_keeps_what_the_e_step_needs():
    """The point's lml, gradient, alpha and inv_diag against sklearn-independent dense algebra:
    np.linalg.solve/inv of K_f + K_g + jitter I."""
    rng, X, y = problem(11, n=60)
    fixed = 0.05 + 0.1 * rng.uniform(size=60)
    evidence = Evidence(X, y, [BOX] * 4, learn_noise=False, fixed_noise=fixed)
    theta = np.array([0.2, -0.4, 0.6, 0.1])
    point = evidence.point(theta, keep_factor=True)
    Ky = dense_kernel(X, X, theta) + np.diag(fixed + point.jitter)
    np.testing.assert_allclose(point.alpha, np.linalg.solve(Ky, y), rtol=1e-9)
    sign, logdet = np.linalg.slogdet(Ky)
    assert point.lml == pytest.approx(
        -0.5 * y @ np.linalg.solve(Ky, y) - 0.5 * logdet - 30 * np.log(2 * np.pi), rel=1e-10)
    numeric = central_differences(lambda t: evidence.value_and_grad(t, False)[0], theta)
    np.testing.assert_allclose(point.gradient(), numeric, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(point.inv_diag, np.diag(np.linalg.inv(Ky)), rtol=1e-9)
    assert point.L is not None  # kept
    post = Posterior.from_point(point, X, y)
    np.testing.assert_array_equal(post.alpha, point.alpha)
    other = rng.standard_normal(60)
    np.testing.assert_allclose(post.conditioned_on(other).alpha, np.linalg.solve(Ky, other),
                               rtol=1e-9)
    released = evidence.point(theta, keep_factor=False)
    released.gradient()
    assert released.L is None
    with pytest.raises(ValueError, match="keep_factor"):
        Posterior.from_point(released, X, y)
