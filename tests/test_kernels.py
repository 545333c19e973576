"""Tests of hetpg.kernels against independent truths: scikit-learn's evidence and gradient,
finite differences and dense linear algebra."""

import pickle

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from hetpg import kernels
from hetpg.kernels import (Evidence, Posterior, cholesky, cross_kernel, gram, inverse_lower,
                           triangular_inverse)

BOX = (-7.0, 7.0)


def _problem(seed, n=40, d=3):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d))
    y = np.sin(X[:, 0]) + 0.5 * X[:, -1] + 0.1 * rng.standard_normal(n)
    return rng, X, (y - y.mean()) / y.std()


def _dense_kernel(A, B, theta):
    d = A.shape[1]
    diff = (A[:, None, :] - B[None, :, :]) / np.exp(theta[:d])
    return np.exp(2 * theta[d] - 0.5 * np.sum(diff ** 2, axis=-1))


def _central_differences(f, theta, step=1e-5):
    grad = np.zeros_like(theta)
    for k in range(theta.size):
        e = np.zeros_like(theta)
        e[k] = step
        grad[k] = (f(theta + e) - f(theta - e)) / (2 * step)
    return grad


def test_kernels_match_dense_formula():
    rng = np.random.default_rng(0)
    A, B = rng.normal(size=(7, 3)), rng.normal(size=(5, 3))
    theta = np.array([0.3, -0.2, 0.1, 0.4])
    np.testing.assert_allclose(gram(A, theta[:3], theta[3]), _dense_kernel(A, A, theta),
                               rtol=1e-12)
    np.testing.assert_allclose(cross_kernel(A, B, theta[:3], theta[3]),
                               _dense_kernel(A, B, theta), rtol=1e-12)
    assert np.all(np.diag(gram(A, theta[:3], theta[3])) == np.exp(2 * theta[3]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_evidence_and_gradient_match_sklearn(seed):
    """Eq. 6 with a learned noise against GaussianProcessRegressor at the same point.

    scikit-learn's theta is [log sigma_f^2, log l, log sigma_n^2]: our log sigma gradients are
    twice its.
    """
    rng, X, y = _problem(seed)
    d = X.shape[1]
    theta = rng.normal(0.0, 0.7, d + 2)
    lml, grad = Evidence(X, y, [BOX] * (d + 2)).value_and_grad(theta)
    kernel = (ConstantKernel(1.0) * RBF(np.ones(d)) + WhiteKernel(1.0))
    sk = GaussianProcessRegressor(kernel, alpha=kernels.DEFAULT_JITTER, optimizer=None).fit(X, y)
    sk_theta = np.r_[2 * theta[d], theta[:d], 2 * theta[d + 1]]
    sk_lml, sk_grad = sk.log_marginal_likelihood(sk_theta, eval_gradient=True)
    np.testing.assert_allclose(lml, sk_lml, rtol=1e-10)
    np.testing.assert_allclose(grad, np.r_[sk_grad[1:d + 1], 2 * sk_grad[0], 2 * sk_grad[-1]],
                               rtol=1e-7, atol=1e-9)


def test_evidence_with_fixed_noise_matches_sklearn():
    rng, X, y = _problem(3)
    d = X.shape[1]
    fixed = np.exp(rng.normal(-2.0, 0.5, len(y)))
    theta = rng.normal(0.0, 0.5, d + 1)
    lml, grad = Evidence(X, y, [BOX] * (d + 1), learn_noise=False,
                         fixed_noise=fixed).value_and_grad(theta)
    sk = GaussianProcessRegressor(ConstantKernel(1.0) * RBF(np.ones(d)),
                                  alpha=fixed + kernels.DEFAULT_JITTER, optimizer=None).fit(X, y)
    sk_lml, sk_grad = sk.log_marginal_likelihood(np.r_[2 * theta[d], theta[:d]],
                                                 eval_gradient=True)
    np.testing.assert_allclose(lml, sk_lml, rtol=1e-10)
    np.testing.assert_allclose(grad, np.r_[sk_grad[1:], 2 * sk_grad[0]], rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("learn_noise", [True, False])
def test_evidence_gradient_matches_finite_differences(learn_noise):
    rng, X, y = _problem(4, n=30, d=2)
    p = X.shape[1] + 1 + learn_noise
    fixed = None if learn_noise else np.full(len(y), 0.05)
    evidence = Evidence(X, y, [BOX] * p, learn_noise=learn_noise, fixed_noise=fixed)
    theta = rng.normal(0.0, 0.7, p)
    lml, grad = evidence.value_and_grad(theta)
    assert evidence.value_and_grad(theta, eval_gradient=False) == (lml, None)
    numeric = _central_differences(lambda t: evidence.value_and_grad(t, False)[0], theta)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6)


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
    rng, X, y = _problem(6, n=30)
    d = X.shape[1]
    theta = np.r_[rng.normal(0.0, 0.3, d), 0.2]
    noise = np.exp(rng.normal(-2.0, 0.5, len(y)))
    post = Posterior(X, y, theta, noise)
    K = _dense_kernel(X, X, theta)
    Ky = K + np.diag(noise + post.jitter)
    np.testing.assert_allclose(post.training_mean(y, noise), K @ np.linalg.solve(Ky, y),
                               rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(post.training_latent_variance(noise),
                               np.diag(K - K @ np.linalg.solve(Ky, K)), rtol=1e-6, atol=1e-12)
    Xs = rng.normal(size=(9, d))
    Ks = _dense_kernel(Xs, X, theta)
    mean, var = post.predict(Xs, X)
    np.testing.assert_allclose(mean, Ks @ np.linalg.solve(Ky, y), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(var, np.exp(2 * theta[d]) - np.sum(Ks.T * np.linalg.solve(Ky, Ks.T),
                                                                  axis=0), rtol=1e-6, atol=1e-12)


def test_pickled_posterior_leaves_out_its_prediction_cache():
    _, X, y = _problem(7, n=50)
    post = Posterior(X, y, np.zeros(4), 0.1)
    before = len(pickle.dumps(post))
    first = post.predict(X[:3], X)
    assert len(pickle.dumps(post)) == before
    again = pickle.loads(pickle.dumps(post)).predict(X[:3], X)
    assert all(np.array_equal(a, b) for a, b in zip(first, again))


def test_maximise_finds_the_sklearn_optimum():
    _, X, y = _problem(8, n=50, d=2)
    bounds = [(np.log(1e-3), np.log(1e5))] * 2 + [(np.log(1e-3), np.log(1e2)),
                                                   (np.log(1e-4), np.log(1e1))]
    evidence = Evidence(X, y, bounds)
    sk = GaussianProcessRegressor(ConstantKernel(1.0) * RBF(np.ones(2)) + WhiteKernel(0.1),
                                  alpha=kernels.DEFAULT_JITTER, n_restarts_optimizer=3,
                                  random_state=0).fit(X, y)
    for method in ("L-BFGS-B", "CG"):
        theta, lml = evidence.maximise(np.zeros(4), method=method)
        assert lml == pytest.approx(evidence.value_and_grad(theta, False)[0], rel=1e-12)
        assert np.all(theta >= np.array(bounds)[:, 0]) and np.all(theta <= np.array(bounds)[:, 1])
        assert lml >= sk.log_marginal_likelihood_value_ - 1e-3
    with pytest.raises(ValueError, match="rng"):
        evidence.maximise(np.zeros(4), n_restarts=1)
    with pytest.raises(ValueError, match="method"):
        evidence.maximise(np.zeros(4), method="BFGS")


def test_maximise_optimises_only_the_best_of_the_extra_starts(monkeypatch):
    _, X, y = _problem(9, n=30, d=2)
    evidence = Evidence(X, y, [BOX] * 4)
    bad, good = np.array([5.0, 5.0, -5.0, -6.0]), np.array([0.0, 0.0, 0.0, -1.0])
    assert evidence.value_and_grad(good, False)[0] > evidence.value_and_grad(bad, False)[0]
    starts = []
    real = kernels.optimize.minimize

    def recording(fun, x0, **options):
        starts.append(np.array(x0))
        return real(fun, x0, **options)

    monkeypatch.setattr(kernels.optimize, "minimize", recording)
    evidence.maximise(bad, extra_starts=[good])
    assert len(starts) == 1 and np.array_equal(starts[0], good)


def _fail_where_log_signal_exceeds_1(monkeypatch):
    """Make every Cholesky factorisation with theta[2] (log sigma_f for d = 2) > 1 fail, as
    far-out points of the box can."""
    real = kernels.cholesky

    def fragile(K, jitter, max_jitter, output, theta, diagonal=()):
        if theta[2] > 1.0:
            raise np.linalg.LinAlgError("not positive definite (test)")
        return real(K, jitter, max_jitter, output, theta, diagonal)

    monkeypatch.setattr(kernels, "cholesky", fragile)


def test_search_survives_points_that_cannot_be_factorised(monkeypatch):
    # y of sd 100 puts the evidence optimum at log sigma_f ~ 4.6; make every K with
    # log sigma_f > 1 fail, as far-out points of the box can. The search must back off and
    # return a factorisable optimum, not raise.
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (40, 2))
    y = 100.0 * np.sin(2 * X[:, 0])
    _fail_where_log_signal_exceeds_1(monkeypatch)
    bounds = [(np.log(1e-3), np.log(1e5))] * 2 + [(np.log(1e-3), np.log(1e2)),
                                                   (np.log(1e-4), np.log(1e1))]
    theta, lml = Evidence(X, y, bounds).maximise(np.zeros(4))
    assert np.isfinite(lml) and theta[2] <= 1.0 + 1e-9
    # A start that cannot be factorised still raises the named error.
    with pytest.raises(np.linalg.LinAlgError):
        Evidence(X, y, [(-1, 1), (-1, 1), (2, 3), (-9, 2)]).maximise(np.array([0.0, 0.0, 2.0,
                                                                               -1.0]))


# ------------------------------------------------------------------------------------------------
# EvidencePoint and the carried ascent (Evidence.ascend)


def test_evidence_point_matches_value_and_grad_and_keeps_what_the_e_step_needs():
    """The point's lml, gradient, alpha and inv_diag against sklearn-independent dense algebra:
    np.linalg.solve/inv of K_f + K_g + jitter I."""
    rng, X, y = _problem(11, n=60)
    fixed = 0.05 + 0.1 * rng.uniform(size=60)
    evidence = Evidence(X, y, [BOX] * 4, learn_noise=False, fixed_noise=fixed)
    theta = np.array([0.2, -0.4, 0.6, 0.1])
    point = evidence.point(theta, keep_factor=True)
    Ky = _dense_kernel(X, X, theta) + np.diag(fixed + point.jitter)
    np.testing.assert_allclose(point.alpha, np.linalg.solve(Ky, y), rtol=1e-9)
    sign, logdet = np.linalg.slogdet(Ky)
    assert point.lml == pytest.approx(
        -0.5 * y @ np.linalg.solve(Ky, y) - 0.5 * logdet - 30 * np.log(2 * np.pi), rel=1e-10)
    numeric = _central_differences(lambda t: evidence.value_and_grad(t, False)[0], theta)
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


def test_ascend_with_carried_curvature_reaches_the_lbfgsb_optimum_in_fewer_evaluations(
        monkeypatch):
    """An M step whose K_g moved a little, started from the last optimum with its curvature,
    reaches L-BFGS-B's evidence (to 1e-6 per point) with fewer factorisations."""
    rng = np.random.default_rng(2)
    X = rng.uniform(-1.0, 1.0, (150, 2))
    y = 2.0 * np.sin(3.0 * X[:, 0]) + (X[:, 0] + 1.2) * 0.3 * rng.standard_normal(150)
    y = (y - y.mean()) / y.std()
    noise = 0.1 * (X[:, 0] + 1.2) ** 2
    bounds = [(-7.0, 7.0)] * 3
    first, curvature = Evidence(X, y, bounds, learn_noise=False, fixed_noise=noise).ascend(
        np.zeros(3))
    assert curvature is not None and curvature.shape == (3, 3)
    np.linalg.cholesky(curvature)  # positive definite
    moved = Evidence(X, y, bounds, learn_noise=False, fixed_noise=noise * 1.05)
    counts = {"n": 0}
    real = kernels.EvidencePoint.__init__

    def counting(self, *args, **kwargs):
        counts["n"] += 1
        real(self, *args, **kwargs)

    monkeypatch.setattr(kernels.EvidencePoint, "__init__", counting)
    point, _ = moved.ascend(first.theta, curvature,
                            stopping=kernels.Stopping(gain_tol=1e-6))
    carried, counts["n"] = counts["n"], 0
    _, reference = moved.maximise(first.theta)
    assert point.lml >= reference - 1e-6 * 150
    assert carried < counts["n"]
    assert point.inv_diag is not None  # the gradient of the result is computed


def test_ascend_respects_the_box_and_survives_points_that_cannot_be_factorised(monkeypatch):
    """A curvature that points out of the box and into a region where K fails: the ascent
    stays in the box, backs off (or hands over to L-BFGS-B) and ends at a factorisable
    point at least as good as its start."""
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (40, 2))
    y = 100.0 * np.sin(2 * X[:, 0])
    _fail_where_log_signal_exceeds_1(monkeypatch)
    bounds = [(-1.0, 1.0), (-1.0, 1.0), (-7.0, 7.0), (-9.0, 2.0)]
    evidence = Evidence(X, y, bounds)
    start = np.array([0.0, 0.0, 0.5, -1.0])
    point, _ = evidence.ascend(start, np.eye(4) * 1e-3)  # a curvature that overshoots
    lo, hi = np.array(bounds).T
    assert np.all(point.theta >= lo) and np.all(point.theta <= hi) and point.theta[2] <= 1.0
    assert point.lml >= evidence.value_and_grad(start, False)[0]
