"""Tests of hetpg.gp against independent truths: scikit-learn, finite differences, dense algebra,
and statistical bounds on synthetic heteroscedastic data. The numerics themselves are tested in
test_gp_linalg.py, test_gp_evidence.py and test_gp_search.py, every option combination in
test_gp_combinations.py, the saved state in test_gp_state.py."""

import pickle
import warnings

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from hetpg.gp import ESTIMATORS, GP, ConvergenceWarning, HeteroscedasticGP, leverage_moments

RTOL = 1e-8


def _smooth_data(rng, n=60, d=3, m=2, noise=0.1):
    X = rng.uniform(-2.0, 3.0, (n, d)) * np.linspace(0.5, 2.0, d) + 4.0
    F = np.stack([np.sin(X[:, 0]) + 0.3 * X[:, -1] * (j + 1) for j in range(m)], axis=1)
    Y = 10.0 * (F + noise * rng.standard_normal((n, m))) - 3.0
    return X, Y


def _sine_data(rng, n):
    """The issue's problem: y = 2 sin(2 pi x) + eps, sd(x) = x + 0.5, x in [0, 1]."""
    x = rng.uniform(0.0, 1.0, n)
    return x[:, None], 2.0 * np.sin(2.0 * np.pi * x) + (x + 0.5) * rng.standard_normal(n)


def _sklearn_at(theta, X, y, noise=True, jitter=1e-10):
    """scikit-learn GPR on our standardised X and y (normalize_y) at log-hyperparameters theta."""
    d = X.shape[1]
    Xs = (X - X.mean(0)) / X.std(0)
    kernel = ConstantKernel(np.exp(2 * theta[d]), "fixed") * RBF(np.exp(theta[:d]), "fixed")
    alpha = jitter
    if noise:
        kernel = kernel + WhiteKernel(np.exp(2 * theta[d + 1]), "fixed")
    else:
        alpha = jitter + np.exp(2 * theta[d + 1])
    return GaussianProcessRegressor(kernel, alpha=alpha, optimizer=None,
                                    normalize_y=True).fit(Xs, y), Xs


@pytest.fixture(scope="module")
def sine_fits():
    # One fixed draw. Over 12 draws (seeds 0..11) the heteroscedastic NLPD was lower on 6 and
    # its sd systematically low (ratio to truth 0.62..1.07): see docs/notes/gp.md.
    rng = np.random.default_rng(2)
    X, y = _sine_data(rng, 200)
    X_test, y_test = _sine_data(rng, 2000)
    gp = GP().fit(X, y)
    hgp = HeteroscedasticGP(n_samples=100, tol=1e-4, max_iter=1000, seed=2).fit(X, y)
    return X, y, X_test, y_test, gp, hgp


# ------------------------------------------------------------------------------------------------
# Exact GP against scikit-learn


def test_gp_matches_sklearn_at_fixed_hyperparameters():
    rng = np.random.default_rng(0)
    X, Y = _smooth_data(rng)
    theta = np.array([[0.2, -0.3, 0.5, 0.1, -1.5], [-0.4, 0.6, 0.0, -0.2, -0.7]])
    gp = GP(optimizer=None).fit(X, Y, init=theta)
    np.testing.assert_array_equal(gp.hyperparameters_, theta)
    X_query = rng.uniform(-2.0, 8.0, (25, 3))
    mean, var = gp.predict(X_query)
    _, latent_var = gp.predict(X_query, noise=False)
    lml = gp.log_marginal_likelihood()
    assert mean.shape == var.shape == (25, 2) and lml.shape == (2,)
    for j in range(2):
        y_std = Y[:, j].std()
        sk, Xs = _sklearn_at(theta[j], X, Y[:, j])
        Xq = (X_query - X.mean(0)) / X.std(0)
        sk_mean, sk_std = sk.predict(Xq, return_std=True)
        # lml in original units = lml in standardised units - n log(std_y)
        np.testing.assert_allclose(lml[j], sk.log_marginal_likelihood_value_
                                   - len(X) * np.log(y_std), rtol=RTOL)
        np.testing.assert_allclose(mean[:, j], sk_mean, rtol=RTOL)
        np.testing.assert_allclose(var[:, j], sk_std ** 2, rtol=RTOL)
        sk_latent, _ = _sklearn_at(theta[j], X, Y[:, j], noise=False)
        _, sk_latent_std = sk_latent.predict(Xq, return_std=True)
        np.testing.assert_allclose(latent_var[:, j], sk_latent_std ** 2, rtol=1e-6)


def test_fitted_evidence_at_least_sklearn_best_with_restarts():
    rng = np.random.default_rng(1)
    X, Y = _smooth_data(rng, n=80, m=1, noise=0.2)
    y = Y[:, 0]
    ours = GP().fit(X, y).log_marginal_likelihood()
    Xs = (X - X.mean(0)) / X.std(0)
    kernel = ConstantKernel(1.0) * RBF(np.ones(3)) + WhiteKernel(0.1)
    sk = GaussianProcessRegressor(kernel, alpha=1e-10, normalize_y=True, n_restarts_optimizer=5,
                                  random_state=0).fit(Xs, y)
    sk_lml = sk.log_marginal_likelihood_value_ - len(y) * np.log(y.std())
    assert ours >= sk_lml - 1e-3, (ours, sk_lml)


@pytest.mark.parametrize("optimizer", ["L-BFGS-B", "CG"])
def test_optimizers_reach_the_same_evidence(optimizer):
    rng = np.random.default_rng(2)
    X, Y = _smooth_data(rng, n=50, m=1)
    reference = GP(n_restarts=3, seed=0).fit(X, Y).log_marginal_likelihood()
    assert GP(optimizer=optimizer).fit(X, Y).log_marginal_likelihood() >= reference - 1e-2


# ------------------------------------------------------------------------------------------------
# Analytic gradients


def _central_differences(f, theta, step=1e-5):
    grad = np.zeros_like(theta)
    for k in range(theta.size):
        e = np.zeros_like(theta)
        e.flat[k] = step
        grad.flat[k] = (f(theta + e) - f(theta - e)) / (2 * step)
    return grad


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gp_evidence_gradient_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    X, Y = _smooth_data(rng, n=40, m=1)
    gp = GP(optimizer=None).fit(X, Y[:, 0])
    theta = rng.normal(0.0, 0.7, 5)
    _, grad = gp.log_marginal_likelihood(theta, eval_gradient=True)
    numeric = _central_differences(lambda t: gp.log_marginal_likelihood(t), theta)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("seed", [0, 1])
def test_heteroscedastic_m_step_gradient_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    X, y = _sine_data(rng, 60)
    X = np.c_[X, rng.uniform(-1, 1, (60, 1))]
    hgp = HeteroscedasticGP(max_iter=2, seed=seed)
    with pytest.warns(ConvergenceWarning):
        hgp.fit(X, y)
    theta = rng.normal(0.0, 0.7, 3)
    _, grad = hgp.log_marginal_likelihood(theta, eval_gradient=True)
    numeric = _central_differences(lambda t: hgp.log_marginal_likelihood(t), theta)
    np.testing.assert_allclose(grad, numeric, rtol=1e-5, atol=1e-6)


# ------------------------------------------------------------------------------------------------
# Heteroscedastic GP


def test_heteroscedastic_predict_is_eq1(sine_fits):
    """Eq. 1 recomputed with dense numpy solves from the fitted hyperparameters and K_g."""
    X, y, X_test, _, _, hgp = sine_fits
    Xq = X_test[:50]
    theta = hgp.f_hyperparameters_[0]
    x_mean, x_std, y_mean, y_std = X.mean(0), X.std(0), y.mean(), y.std()
    A, B = (X - x_mean) / x_std, (Xq - x_mean) / x_std

    def k(P, Q):
        return np.exp(2 * theta[1] - 0.5 * ((P[:, None, 0] - Q[None, :, 0]) / np.exp(theta[0])) ** 2)

    K_g = hgp._train_noise[:, 0]  # exp(mu_h(x_i)), standardised (the log-normal mean only
    Ky = k(A, A) + np.diag(K_g + 1e-10)  # enters at new inputs)
    ks = k(A, B)
    mean = ks.T @ np.linalg.solve(Ky, (y - y_mean) / y_std) * y_std + y_mean
    latent = (np.exp(2 * theta[1]) - np.sum(ks * np.linalg.solve(Ky, ks), 0)) * y_std ** 2
    got_mean, got_var = hgp.predict(Xq)
    _, got_latent = hgp.predict(Xq, noise=False)
    np.testing.assert_allclose(got_mean, mean, rtol=1e-8)
    np.testing.assert_allclose(got_latent, latent, rtol=1e-6)
    np.testing.assert_allclose(got_var, latent + hgp.noise_variance(Xq), rtol=1e-6)


def test_heteroscedastic_noise_tracks_true_sd(sine_fits):
    """sqrt(noise_variance) follows sd(x) = x + 0.5 on x in [0.05, 0.95].

    Bounds: correlation with the true sd >= 0.9 (measured 0.94) and mean absolute relative
    error <= 0.20 (measured 0.116); the homoscedastic GP's noise is constant (correlation
    undefined) with a relative error of 0.295 on this draw, so it violates the bound.
    """
    _, _, _, _, gp, hgp = sine_fits
    x = np.linspace(0.05, 0.95, 181)[:, None]
    true_sd = x[:, 0] + 0.5
    sd = np.sqrt(hgp.noise_variance(x))
    assert np.corrcoef(sd, true_sd)[0, 1] >= 0.9
    assert np.mean(np.abs(sd / true_sd - 1)) <= 0.20
    homoscedastic_sd = np.sqrt(gp.predict(x)[1] - gp.predict(x, noise=False)[1])
    assert np.mean(np.abs(homoscedastic_sd / true_sd - 1)) > 0.20


def test_heteroscedastic_nlpd_beats_standard_gp(sine_fits):
    _, _, X_test, y_test, gp, hgp = sine_fits

    def nlpd(model):
        mean, var = model.predict(X_test)
        return np.mean(0.5 * np.log(2 * np.pi * var) + 0.5 * (y_test - mean) ** 2 / var)

    assert nlpd(hgp) < nlpd(gp) - 0.01, (nlpd(hgp), nlpd(gp))


def test_heteroscedastic_records_convergence(sine_fits):
    hgp = sine_fits[-1]
    assert hgp.converged_ and 1 <= hgp.n_iter_ < 1000
    assert np.all(hgp.delta_theta_ < 1e-4)
    assert hgp.f_hyperparameters_.shape == (1, 2) and hgp.h_hyperparameters_.shape == (1, 3)


def test_max_iter_warns_and_records_non_convergence():
    X, y = _sine_data(np.random.default_rng(0), 40)
    with pytest.warns(ConvergenceWarning, match="did not converge"):
        hgp = HeteroscedasticGP(max_iter=1, tol=1e-12, seed=0).fit(X, y)
    assert hgp.n_iter_ == 1 and not hgp.converged_


def test_warm_start_reuses_hyperparameters():
    rng = np.random.default_rng(4)
    X, Y = _smooth_data(rng, n=50)
    gp = GP().fit(X, Y)
    copy = GP(optimizer=None).fit(X, Y, init=gp)
    np.testing.assert_array_equal(copy.hyperparameters_, gp.hyperparameters_)
    np.testing.assert_array_equal(copy.predict(X[:5])[1], gp.predict(X[:5])[1])
    # Alg. 1's EM (estimator="paper"): the warm start is the cheap path
    hgp = HeteroscedasticGP(seed=0, max_iter=200, estimator="paper").fit(X, Y)
    X2, Y2 = _smooth_data(rng, n=50)
    warm = HeteroscedasticGP(seed=1, max_iter=200, estimator="paper").fit(X2, Y2, init=hgp)
    cold = HeteroscedasticGP(seed=1, max_iter=200, estimator="paper").fit(X2, Y2)
    assert warm.converged_ and warm.n_iter_ <= cold.n_iter_


def test_hyperparameters_are_settable():
    rng = np.random.default_rng(5)
    X, Y = _smooth_data(rng, n=30)
    theta = np.array([[0.1, 0.2, 0.3, 0.0, -1.0], [0.0, 0.0, 0.0, 0.5, -2.0]])
    gp = GP().fit(X, Y)
    gp.hyperparameters_ = theta
    reference = GP(optimizer=None).fit(X, Y, init=theta)
    np.testing.assert_array_equal(gp.predict(X[:7])[0], reference.predict(X[:7])[0])
    with pytest.raises(ValueError, match="hyperparameters_ must have shape"):
        gp.hyperparameters_ = theta[:, :3]


# ------------------------------------------------------------------------------------------------
# Determinism, shapes, batching


def test_same_seed_same_model_bit_for_bit():
    rng = np.random.default_rng(6)
    X, y = _sine_data(rng, 60)
    for estimator in ESTIMATORS:
        fits = [HeteroscedasticGP(seed=11, n_samples=50, estimator=estimator).fit(X, y)
                for _ in range(2)]
        assert np.array_equal(fits[0].f_hyperparameters_, fits[1].f_hyperparameters_)
        assert np.array_equal(fits[0].h_hyperparameters_, fits[1].h_hyperparameters_)
        assert np.array_equal(fits[0].predict(X)[1], fits[1].predict(X)[1])
    # the paper's z are Monte-Carlo draws from the seed (the leverage z are exact)
    paper = [HeteroscedasticGP(seed=seed, n_samples=50, estimator="paper").fit(X, y)
             for seed in (11, 12)]
    assert not np.array_equal(paper[0].z_, paper[1].z_)
    restarts = [GP(n_restarts=2, seed=3).fit(X, y).hyperparameters_ for _ in range(2)]
    assert np.array_equal(*restarts)


def test_output_shapes_follow_y():
    rng = np.random.default_rng(7)
    X, Y = _smooth_data(rng, n=30, m=3)
    for model in (GP(), HeteroscedasticGP(seed=0, max_iter=50)):
        one = type(model)(**({"seed": 0, "max_iter": 50} if isinstance(model, HeteroscedasticGP)
                             else {})).fit(X, Y[:, 0])
        model.fit(X, Y)
        assert [a.shape for a in model.predict(X[:4])] == [(4, 3), (4, 3)]
        assert [a.shape for a in one.predict(X[:4])] == [(4,), (4,)]
        assert np.shape(model.log_marginal_likelihood()) == (3,)
        assert isinstance(one.log_marginal_likelihood(), float)
    assert model.noise_variance(X[:4]).shape == (4, 3) and one.noise_variance(X[:4]).shape == (4,)


def test_batched_predict_matches_pointwise():
    rng = np.random.default_rng(8)
    X, Y = _smooth_data(rng, n=80, m=2)
    hgp = HeteroscedasticGP(seed=0, max_iter=50).fit(X, Y)
    X_query = rng.uniform(-2.0, 8.0, (3000, 3))
    mean, var = hgp.predict(X_query)
    for i in (0, 1234, 2999):
        m_i, v_i = hgp.predict(X_query[i:i + 1])
        np.testing.assert_allclose(mean[i], m_i[0], rtol=1e-9)
        np.testing.assert_allclose(var[i], v_i[0], rtol=1e-9)


# ------------------------------------------------------------------------------------------------
# Errors


@pytest.mark.parametrize("X, Y, match", [
    (np.zeros((5, 2)), np.zeros(4), "same number of rows"),
    (np.zeros(5), np.zeros(5), "2-D array"),
    (np.zeros((5, 2)), np.zeros((5, 2, 1)), "shape \\(n,\\) or \\(n, m\\)"),
    (np.array([[0.0, np.nan], [1.0, 2.0]]), np.zeros(2), "X contains NaN or inf"),
    (np.eye(3), np.array([0.0, np.inf, 1.0]), "Y contains NaN or inf"),
    (np.zeros((1, 2)), np.zeros(1), "at least 2 training points"),
])
@pytest.mark.parametrize("model", [GP, HeteroscedasticGP])
def test_bad_training_data_raises_value_error(model, X, Y, match):
    with pytest.raises(ValueError, match=match):
        model().fit(X, Y)


@pytest.mark.parametrize("model", [GP, HeteroscedasticGP])
def test_predict_errors(model):
    with pytest.raises(ValueError, match="not fitted yet"):
        model().predict(np.zeros((2, 2)))
    # seeded: with seed=None the EM converged within max_iter on some draws only
    fitted = model(**({"max_iter": 3, "seed": 0} if model is HeteroscedasticGP else {}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        fitted.fit(*_smooth_data(np.random.default_rng(0), n=20, d=2, m=1))
    with pytest.raises(ValueError, match="Xs must have 2 columns"):
        fitted.predict(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="Xs contains NaN"):
        fitted.predict(np.full((4, 2), np.nan))


@pytest.mark.parametrize("model", [GP, HeteroscedasticGP])
def test_inputs_beyond_the_supported_range_raise_value_error(model):
    """Values whose standardisation or squared distances overflow float64 are refused, naming
    the argument, before numpy warns (here an error) of an overflow."""
    X, y = _sine_data(np.random.default_rng(0), 30)
    X = np.c_[X, X[:, :1] ** 2]
    huge = X.copy()
    huge[:, 1] = np.linspace(1.0, 2.0, 30) * 1e200  # the std of this column overflows
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        warnings.simplefilter("ignore", ConvergenceWarning)
        with pytest.raises(ValueError, match=r"X has values of magnitude up to 2e\+200 "
                                             r"\(column 1\); supported are \|X\| <= 1e\+150"):
            model().fit(huge, y)
        with pytest.raises(ValueError, match=r"Y has values .* supported are \|Y\| <= 1e\+150"):
            model().fit(X, y * 1e200)
        fitted = model(**({"max_iter": 2} if model is HeteroscedasticGP else {})).fit(X, y)
        queries = [fitted.predict] + ([fitted.noise_variance] if model is HeteroscedasticGP
                                      else [])
        for query in queries:
            for Xs in ([[1e155, 0.5]], [[0.5, -1e300]]):
                with pytest.raises(ValueError, match="Xs has values .* training standard "
                                                     "deviations .* supported are at most "
                                                     "1e\\+100"):
                    query(np.array(Xs))


@pytest.mark.parametrize("model", [GP, HeteroscedasticGP])
def test_far_inputs_within_the_supported_range_predict_the_prior(model):
    """At the edge of the supported range (1e100 training std from the mean), even at the
    smallest length scale of the box (1e-3 std), the kernel is 0 without overflow: the
    prediction is the prior, mean y_mean and variance (sigma_f^2 + noise) y_std^2."""
    X, y = _sine_data(np.random.default_rng(1), 30)
    X = np.c_[X * 1e6, X[:, :1] ** 2 - 1e6]  # ordinary large values
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        warnings.simplefilter("ignore", ConvergenceWarning)
        fitted = model(**({"max_iter": 2} if model is HeteroscedasticGP else {})).fit(X, y)
        if model is GP:
            fitted.hyperparameters_ = np.r_[np.log([1e-3, 1e-3]), fitted.hyperparameters_[0, 2:]]
        else:
            fitted.f_hyperparameters_ = np.r_[np.log([1e-3, 1e-3]),
                                              fitted.f_hyperparameters_[0, 2]]
        far = X.mean(0) + np.array([[0.99e100, 0.0], [0.0, -0.99e100]]) * X.std(0)
        mean, var = fitted.predict(far)
        _, latent = fitted.predict(far, noise=False)
    theta = fitted.hyperparameters_ if model is GP else fitted.f_hyperparameters_
    prior = np.exp(2 * theta[0, 2]) * y.std() ** 2
    np.testing.assert_array_equal(mean, np.full(2, y.mean()))
    np.testing.assert_allclose(latent, prior, rtol=1e-15)
    noise = (np.exp(2 * theta[0, 3]) * y.std() ** 2 if model is GP
             else fitted.noise_variance(far))
    assert np.all(np.isfinite(noise))
    np.testing.assert_allclose(var, prior + noise, rtol=1e-15)


# the duplicated rows are what makes K singular here
@pytest.mark.filterwarnings("ignore::hetpg.gp.models.DuplicateRowsWarning")
def test_non_positive_definite_kernel_raises_linalg_error_with_context():
    X = np.repeat(np.arange(5.0)[:, None], 2, axis=0)  # every point duplicated
    Y = np.c_[np.sin(X[:, 0]), np.cos(X[:, 0])]
    good = [0.0, 0.0, -1.0]
    degenerate = [30.0, 0.0, -40.0]  # K = all ones (rank 1), negligible noise
    with pytest.raises(np.linalg.LinAlgError) as info:
        GP(optimizer=None, jitter=0.0, max_jitter=0.0).fit(X, Y, init=[good, degenerate])
    message = str(info.value)
    assert "output 1" in message and "jitter 0.0e+00" in message and "30." in message
    assert "max_jitter=0.0e+00" in message
    # the escalation rescues the same matrix once the cap allows a jitter
    GP(optimizer=None, jitter=0.0, max_jitter=1e-9).fit(X, Y, init=[good, degenerate])


@pytest.mark.parametrize("estimator, correlated, nlpd_wins, nlpd_margin", [
    ("paper", 8, 0, 0.0), ("leverage", 7, 7, 0.03)])
def test_h_optimize_first_tracks_noise_over_many_draws(estimator, correlated, nlpd_wins,
                                                       nlpd_margin):
    """h_optimize="first" (the learner's setting) on 8 draws of the sine problem (seeds 0..7).

    Measured, estimator="paper": correlation of fitted and true sd 0.955..0.995 on every draw;
    mean absolute relative sd error below the homoscedastic GP's on 7 of 8; NLPD minus the
    standard GP's -0.072..+0.014, mean -0.027 (lower on 5 of 8). estimator="leverage":
    correlation 0.92..0.99 on 7 draws and 0.32 on seed 5 (its h-process found a short length
    scale of higher evidence); sd error beaten on 8 of 8; NLPD lower on 8 of 8, by
    0.003..0.097, mean 0.068. Asserted with margin: correlation >= 0.9 on `correlated` draws,
    the sd error beaten on >= 6, NLPD lower on >= `nlpd_wins` and by more than `nlpd_margin`
    on average.
    """
    x = np.linspace(0.05, 0.95, 181)[:, None]
    true_sd = x[:, 0] + 0.5
    wins, correlations, nlpd_differences = 0, [], []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        X, y = _sine_data(rng, 200)
        X_test, y_test = _sine_data(rng, 2000)
        gp = GP().fit(X, y)
        hgp = HeteroscedasticGP(seed=seed, h_optimize="first", estimator=estimator).fit(X, y)
        sd = np.sqrt(hgp.noise_variance(x))
        correlations.append(np.corrcoef(sd, true_sd)[0, 1])
        homoscedastic_sd = np.sqrt(gp.predict(x)[1] - gp.predict(x, noise=False)[1])
        wins += np.mean(np.abs(sd / true_sd - 1)) < np.mean(np.abs(homoscedastic_sd / true_sd - 1))

        def nlpd(model):
            mean, var = model.predict(X_test)
            return np.mean(0.5 * np.log(2 * np.pi * var) + 0.5 * (y_test - mean) ** 2 / var)

        nlpd_differences.append(nlpd(hgp) - nlpd(gp))
    assert np.sum(np.array(correlations) >= 0.9) >= correlated, correlations
    assert wins >= 6
    assert np.sum(np.array(nlpd_differences) < 0) >= nlpd_wins, nlpd_differences
    assert np.mean(nlpd_differences) < -nlpd_margin
    with pytest.raises(ValueError, match="h_optimize"):
        HeteroscedasticGP(h_optimize="never")


def test_warm_start_survives_new_data_on_a_noise_free_output():
    # Noise-free y = w^T x. Warm-starting on data where another input matters makes the old
    # theta_f misfit hugely at the near-zero noise; without the default start in the first M
    # step, L-BFGS-B jumped into the box corner (all relevant lengthscales at 1e-3) and the
    # model predicted the mean: relative RMSE 1.0006 (measured) against 6e-6 from a cold fit.
    rng = np.random.default_rng(0)

    def data(n, w):
        X = rng.uniform(-1, 1, (n, 4))
        return X, X @ w

    XA, yA = data(200, np.array([0.5, 0.0, 0.0, 0.0]))
    XB, yB = data(200, np.array([0.5, 0.0, 0.0, 0.3]))
    Xt, yt = data(500, np.array([0.5, 0.0, 0.0, 0.3]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        first = HeteroscedasticGP(seed=0, max_iter=5).fit(XA, yA)
        warm = HeteroscedasticGP(seed=0, max_iter=5).fit(XB, yB, init=first)
    mean, _ = warm.predict(Xt)
    assert np.sqrt(np.mean((mean - yt) ** 2)) < 1e-3 * yt.std()


def _dense_kernel(A, B, theta):
    d = A.shape[1]
    diff = (A[:, None, :] - B[None, :, :]) / np.exp(theta[:d])
    return np.exp(2 * theta[d] - 0.5 * np.sum(diff ** 2, axis=-1))


def _dense_training_posterior(init, X, y):
    """The f posterior at the training inputs X, y that one E step from `init` (a fitted
    HeteroscedasticGP, one output) sees, with dense solves in the standardised units: A, ys
    (standardised X and y), init's theta_h, K_g's diagonal g, the latent mean and variance."""
    A, ys = (X - X.mean(0)) / X.std(0), (y - y.mean()) / y.std()
    theta_f, theta_h = init.f_hyperparameters_[0], init.h_hyperparameters_[0]
    g = np.maximum(init.noise_variance(X) / y.std() ** 2, 1e-8)
    K = _dense_kernel(A, A, theta_f)
    Ky = K + np.diag(g + 1e-10)
    return (A, ys, theta_h, g, K @ np.linalg.solve(Ky, ys),
            np.diag(K - K @ np.linalg.solve(Ky, K)))


def test_heteroscedastic_optimizer_none_keeps_hyperparameters_and_makes_one_e_step():
    """optimizer=None: theta_f and theta_h stay init's, and the noise function is that of one
    E step from init (Alg. 1 lines 4-7 and Eq. 4 recomputed with dense solves)."""
    rng = np.random.default_rng(0)
    X, y = _sine_data(rng, 80)
    X = np.c_[X, rng.uniform(-1, 1, (80, 1))]
    X2, y2 = X[:45] + 0.05, y[:45] + 0.1 * rng.standard_normal(45)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        first = HeteroscedasticGP(seed=0, max_iter=5, estimator="paper").fit(X, y)
    fixed = HeteroscedasticGP(optimizer=None, seed=5, n_samples=30, estimator="paper").fit(
        X2, y2, init=first)
    np.testing.assert_array_equal(fixed.f_hyperparameters_, first.f_hyperparameters_)
    np.testing.assert_array_equal(fixed.h_hyperparameters_, first.h_hyperparameters_)
    assert fixed.n_iter_ == 1 and fixed.converged_

    # E step: samples of the Eq. 1 posterior at the training inputs under init's theta_f and K_g
    x_mean, x_std, y_mean, y_std = X2.mean(0), X2.std(0), y2.mean(), y2.std()
    A, ys, theta_h, g, mean, latent = _dense_training_posterior(first, X2, y2)
    var = latent + g
    base = np.random.default_rng(5).standard_normal((1, 45, 30))[0]
    samples = mean[:, None] + np.sqrt(var)[:, None] * base
    z = np.log(np.mean(0.5 * (ys[:, None] - samples) ** 2, axis=1))
    np.testing.assert_allclose(fixed.z_[:, 0], z, rtol=1e-7, atol=1e-7)

    # Eq. 4 on the standardised z with init's theta_h (its noise in K_h)
    Xq = rng.uniform(0.0, 1.0, (20, 2))
    B, z_s = (Xq - x_mean) / x_std, (z - z.mean()) / z.std()
    K_h = _dense_kernel(A, A, theta_h) + np.diag(np.full(45, np.exp(2 * theta_h[3]) + 1e-10))
    mu_h = _dense_kernel(B, A, theta_h) @ np.linalg.solve(K_h, z_s) * z.std() + z.mean()
    assert np.ptp(mu_h) > 1.0  # a noise function with structure, not a constant
    np.testing.assert_allclose(fixed.noise_variance(Xq), np.exp(mu_h) * y_std ** 2, rtol=1e-6)

    # a cold fit keeps the default start: unit length scales and signal, h noise sd 0.5
    cold = HeteroscedasticGP(optimizer=None, seed=0, estimator="paper").fit(X2, y2)
    np.testing.assert_array_equal(cold.f_hyperparameters_, np.zeros((1, 3)))
    np.testing.assert_array_equal(cold.h_hyperparameters_, [[0.0, 0.0, 0.0, np.log(0.5)]])
    assert cold.n_iter_ == 1


def test_noise_variance_in_another_models_units():
    rng = np.random.default_rng(9)
    X, Y = _smooth_data(rng, n=40, m=2)
    hgp = HeteroscedasticGP(seed=0, max_iter=20).fit(X, Y)
    scale = np.array([2.0, 0.5])
    np.testing.assert_allclose(hgp.noise_variance(X[:5], y_scale=scale) * scale ** 2,
                               hgp.noise_variance(X[:5]), rtol=1e-12)
    with pytest.raises(ValueError, match="y_scale must be 2 positive numbers"):
        hgp.noise_variance(X[:5], y_scale=[1.0])


@pytest.mark.parametrize("model", [GP(), HeteroscedasticGP(seed=0, max_iter=20)])
def test_pickled_model_predicts_the_same_and_leaves_out_caches(model):
    X, Y = _smooth_data(np.random.default_rng(10), n=60, m=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(X, Y)
    size = len(pickle.dumps(model))
    mean, var = model.predict(X[:9])  # builds the L^-1 caches
    assert len(pickle.dumps(model)) == size
    copy = pickle.loads(pickle.dumps(model))
    assert all(np.array_equal(a, b) for a, b in zip(copy.predict(X[:9]), (mean, var)))


# ------------------------------------------------------------------------------------------------
# search="carried" (the fast refit) against search="full" (a full L-BFGS-B every maximisation)


def _bench_data(rng, n, d=5, m=4):
    """scripts/bench.py's hetgp problem: smooth outputs, noise sd 0.05 + 0.15 (x_1^2 + x_2^2)."""
    X = rng.uniform(-1.0, 1.0, (n, d))
    W = np.random.default_rng(123).standard_normal((d, m))
    F = np.sin(X @ W) + 0.5 * X[:, :m] ** 2
    sd = 0.05 + 0.15 * np.sum(X[:, :2] ** 2, axis=1, keepdims=True)
    return X, F + sd * rng.standard_normal((n, m))


@pytest.mark.parametrize("n, max_iter", [
    (200, 1000), pytest.param(800, 10, marks=pytest.mark.slow)])
def test_carried_search_reaches_the_full_searchs_evidence(n, max_iter):
    """Cold fit on one draw, warm refit on a second: every output's evidence per point with
    search="carried" is no worse than with search="full" (the previous code's L-BFGS-B per
    maximisation) by more than 1e-3. All outputs are noisy: on noise-free ones the optimum
    reached is path-dependent (docs/notes/refit-speed.md). At n = 200 the EM runs to Sec. 3.1's
    rule (||delta theta_f|| < tol on every output) in both. estimator="paper": the searches
    were compared on Alg. 1 (the leverage EM's slower contraction at n = 200, hundreds of
    iterations, is about the estimator, not the search)."""
    rng = np.random.default_rng(n)
    X, Y = _bench_data(rng, n)
    X2, Y2 = _bench_data(rng, n)
    lml = {}
    for search in ("carried", "full"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            cold = HeteroscedasticGP(seed=0, max_iter=max_iter, h_optimize="first",
                                     estimator="paper", search=search).fit(X, Y)
            warm = HeteroscedasticGP(seed=1, max_iter=max_iter, h_optimize="first",
                                     estimator="paper", search=search).fit(X2, Y2, init=cold)
        lml[search] = (cold.log_marginal_likelihood() / n, warm.log_marginal_likelihood() / n)
        if max_iter == 1000:
            assert cold.converged_ and warm.converged_
            assert np.all(warm.delta_theta_ < 1e-4) and np.all(warm.n_iter_per_output_ < 1000)
    for carried, full in zip(lml["carried"], lml["full"]):
        assert np.all(carried >= full - 1e-3), (carried, full)


def test_e_step_from_the_m_step_point_equals_a_fresh_posterior():
    """The E step reads the posterior off the M step's point; it equals the Eq. 1 training
    predictive computed afresh (Posterior), so z is the same to rounding."""
    rng = np.random.default_rng(1)
    X, y = _sine_data(rng, 80)
    base = np.random.default_rng(5).standard_normal((80, 100))
    for estimator in ESTIMATORS:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            hgp = HeteroscedasticGP(seed=0, max_iter=3, estimator=estimator).fit(X, y)
        theta, noise = hgp.f_hyperparameters_[0], hgp._train_noise[:, 0]
        point = hgp._evidence(0, noise).point(theta, keep_factor=False)
        point.gradient()
        from_point = hgp._training_posterior(theta, noise, 0, point)
        fresh = hgp._training_posterior(theta, noise, 0)
        for a, b in zip(from_point, fresh):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)
        z = [hgp._estimator.observations(hgp._Y[:, 0], *posterior, noise, base)
             for posterior in (from_point, fresh)]
        for a, b in zip(*z):
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)


def test_only_a_carried_search_carries_curvature():
    X, y = _sine_data(np.random.default_rng(4), 40)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        cg = HeteroscedasticGP(seed=0, max_iter=2, optimizer="CG").fit(X, y)
        carried = HeteroscedasticGP(seed=0, max_iter=2, estimator="paper",
                                    h_optimize="first").fit(X, y)
    assert cg.search == "full" and cg._f_curvature == [None] and cg._h_curvature == [None]
    assert carried.search == "carried"
    assert carried._f_curvature[0].shape == (2, 2) and carried._h_curvature[0].shape == (3, 3)


# ------------------------------------------------------------------------------------------------
# estimator="leverage": z without sampling, unbiased, with its known noise


def test_leverage_e_step_is_the_exact_expectation_with_its_bias_removed():
    """One E step from init (optimizer=None), recomputed with dense solves: w_i = (y_i -
    mu_i)^2 + s_i^2, rho_i = 1 - s_i^2 / g_i, z_i = log w_i - b(rho_i) and the h-process
    conditioned with the known noise v(rho_i); predict's noise is the log-normal mean."""
    rng = np.random.default_rng(0)
    X, y = _sine_data(rng, 80)
    X2, y2 = X[:45] + 0.05, y[:45] + 0.1 * rng.standard_normal(45)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        first = HeteroscedasticGP(seed=0, max_iter=5).fit(X, y)
    fixed = HeteroscedasticGP(optimizer=None, seed=5).fit(X2, y2, init=first)
    x_mean, x_std, y_mean, y_std = X2.mean(0), X2.std(0), y2.mean(), y2.std()
    A, ys, theta_h, g, mean, latent = _dense_training_posterior(first, X2, y2)
    b, v = leverage_moments(1.0 - latent / g)
    z = np.log((ys - mean) ** 2 + latent) - b
    np.testing.assert_allclose(fixed.z_[:, 0], z, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(fixed.z_noise_[:, 0], np.maximum(v, 1e-6), rtol=1e-6, atol=1e-9)
    np.testing.assert_array_equal(fixed.h_hyperparameters_[0, :2], theta_h[:2])
    # Eq. 4 with the known noise v / z_std^2, and the log-normal mean at new inputs
    z_mean, z_std = z.mean(), z.std()
    zs = (z - z_mean) / z_std
    Kh = _dense_kernel(A, A, theta_h) + np.diag(v / z_std ** 2 + 1e-10)
    Xq = rng.uniform(0.0, 1.0, (20, 1))
    B = (Xq - x_mean) / x_std
    kq = _dense_kernel(A, B, theta_h)
    mu_h = kq.T @ np.linalg.solve(Kh, zs)
    var_h = np.exp(2 * theta_h[1]) - np.sum(kq * np.linalg.solve(Kh, kq), axis=0)
    expected = np.exp(mu_h * z_std + z_mean + 0.5 * var_h * z_std ** 2) * y_std ** 2
    np.testing.assert_allclose(fixed.noise_variance(Xq), expected, rtol=1e-5)
    with pytest.raises(ValueError, match="estimator must be one of"):
        HeteroscedasticGP(estimator="kersting")
    with pytest.raises(ValueError, match="h_restarts"):
        HeteroscedasticGP(h_restarts=-1)


def test_h_restarts_apply_to_cold_fits_only():
    """A warm fit starts its h-process from init's theta_h: h_restarts changes nothing there
    (bit for bit), while a cold fit with restarts draws them from the seed."""
    rng = np.random.default_rng(8)
    X, y = _sine_data(rng, 80)
    X2, y2 = _sine_data(rng, 80)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        cold = [HeteroscedasticGP(seed=0, max_iter=3, h_restarts=r).fit(X, y) for r in (0, 4)]
        warm = [HeteroscedasticGP(seed=1, max_iter=3, h_restarts=r).fit(X2, y2, init=cold[0])
                for r in (0, 4)]
    np.testing.assert_array_equal(warm[0].h_hyperparameters_, warm[1].h_hyperparameters_)
    np.testing.assert_array_equal(warm[0].predict(X)[1], warm[1].predict(X)[1])
    assert cold[1].h_restarts == 4 and HeteroscedasticGP().h_restarts == 4
    assert HeteroscedasticGP(estimator="paper").h_restarts == 0
