"""Every supported combination of HeteroscedasticGP's options (estimator x h_optimize x search x
optimizer), cold and warm, fits and reaches what it promises, checked against scikit-learn's
evidence; every unsupported one is refused by the constructor.

Independent truths: at the fitted K_g, the fitted theta_f is a local maximum of scikit-learn's
Eq. 6 (scipy's L-BFGS-B from there gains less than 1e-5 per point; measured at most 9e-7, for
search="carried"); with h_optimize="every" the fitted theta_h is one of the h-process evidence
on the last z (measured at most 5e-8 per point, where "first" leaves 2e-3 to 8e-2); with
"first" theta_h is the first E step's (a fit stopped after one EM iteration has the same);
optimizer=None keeps the starting hyperparameters.
"""

import itertools
import warnings

import numpy as np
import pytest
from scipy import optimize
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from hetpg.gp import ESTIMATORS, H_OPTIMIZE, ConvergenceWarning, HeteroscedasticGP, box

OPTIMIZERS = ("L-BFGS-B", "CG", None)
SUPPORTED = [(e, h, s, o) for e, h, s, o in itertools.product(ESTIMATORS, H_OPTIMIZE,
                                                               ("carried", "full"), OPTIMIZERS)
             if s == "full" or (o == "L-BFGS-B" and h == "first")]
UNSUPPORTED = [(e, h, "carried", o) for e, h, o in itertools.product(ESTIMATORS, H_OPTIMIZE,
                                                                      OPTIMIZERS)
               if (e, h, "carried", o) not in SUPPORTED]
WIDE = (1e-300, 1e300)


def _data(seed, n=50):
    """y = sin(3 x_1) + noise of sd 0.05 + 0.4 x_1^2 on x in [-1, 1]^2 (x_2 irrelevant)."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, (n, 2))
    return X, np.sin(3.0 * X[:, 0]) + (0.05 + 0.4 * X[:, 0] ** 2) * rng.standard_normal(n)


def _fit(model, X, y, init=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return model.fit(X, y, init=init)


def _sklearn_gain(X, y, theta, alpha, learn_noise, bounds):
    """Evidence per point that scipy's L-BFGS-B gains on scikit-learn's Eq. 6 of y: (n,) at X:
    (n, d) with diagonal alpha: (n,), starting at our theta (log l, log sigma_f[, log
    sigma_n]) and kept in our box `bounds`."""
    d = X.shape[1]
    kernel = ConstantKernel(1.0, WIDE) * RBF(np.ones(d), WIDE)
    if learn_noise:
        kernel = kernel + WhiteKernel(1.0, WIDE)
    sk = GaussianProcessRegressor(kernel, alpha=alpha, optimizer=None).fit(X, y)
    # scikit-learn's theta: [log sigma_f^2, log l, (log sigma_n^2)]; ours: log sigma
    to_sk = [d] + list(range(d)) + ([d + 1] if learn_noise else [])
    scale = np.array([2.0] + [1.0] * d + ([2.0] if learn_noise else []))

    def negative(ours):
        lml, grad = sk.log_marginal_likelihood(ours[to_sk] * scale, eval_gradient=True)
        out = np.empty_like(ours)
        out[to_sk] = grad * scale
        return -lml, -out

    start = np.clip(theta, *np.array(bounds).T)
    result = optimize.minimize(negative, start, jac=True, method="L-BFGS-B", bounds=bounds,
                               options={"maxiter": 2000, "ftol": 1e-14, "gtol": 1e-10})
    return (-result.fun + negative(start)[0]) / len(y)


def _f_gain(model, X, y):
    Xs, ys = (X - X.mean(0)) / X.std(0), (y - y.mean()) / y.std()
    return _sklearn_gain(Xs, ys, model.f_hyperparameters_[0], model._train_noise[:, 0] + 1e-10,
                         False, box.bounds(2, False))


def _h_gain(model, X):
    Xs, z = (X - X.mean(0)) / X.std(0), model.z_[:, 0]
    zs = (z - z.mean()) / z.std()
    if model.estimator == "paper":
        return _sklearn_gain(Xs, zs, model.h_hyperparameters_[0], np.full(len(z), 1e-10), True,
                             box.bounds(2, True, box.LOG_H_NOISE_BOUNDS))
    return _sklearn_gain(Xs, zs, model.h_hyperparameters_[0, :3],
                         model.z_noise_[:, 0] / z.std() ** 2 + 1e-10, False,
                         box.bounds(2, False))


@pytest.fixture(scope="module")
def problems():
    return _data(0), _data(1)


@pytest.mark.parametrize("estimator, h_optimize, search, optimizer", SUPPORTED)
def test_every_supported_combination_fits_cold_and_warm(problems, estimator, h_optimize, search,
                                                        optimizer):
    (X, y), (X2, y2) = problems
    settings = dict(estimator=estimator, h_optimize=h_optimize, search=search,
                    optimizer=optimizer, max_iter=5, n_samples=30)
    model = HeteroscedasticGP(seed=0, **settings)
    assert (model.estimator, model.h_optimize, model.search, model.optimizer) == (
        estimator, h_optimize, search, optimizer)
    cold = _fit(model, X, y)
    warm = _fit(HeteroscedasticGP(seed=1, **settings), X2, y2, init=cold)
    for fitted, data, start in ((cold, (X, y), None), (warm, (X2, y2), cold)):
        assert np.all(np.isfinite(fitted.predict(data[0])[1]))
        assert 1 <= fitted.n_iter_ <= 5
        if optimizer is None:
            assert fitted.n_iter_ == 1 and fitted.converged_
            f0 = np.zeros((1, 3)) if start is None else start.f_hyperparameters_
            h0 = [[0.0, 0.0, 0.0]] if start is None else start.h_hyperparameters_[:, :3]
            np.testing.assert_array_equal(fitted.f_hyperparameters_, f0)
            np.testing.assert_array_equal(fitted.h_hyperparameters_[:, :3], h0)
            continue
        assert _f_gain(fitted, *data) < 1e-5
        if h_optimize == "every":
            assert _h_gain(fitted, data[0]) < 1e-5
        else:
            one = _fit(HeteroscedasticGP(seed=fitted.seed, **{**settings, "max_iter": 1}),
                       *data, init=start)
            np.testing.assert_array_equal(one.h_hyperparameters_[:, :3],
                                          fitted.h_hyperparameters_[:, :3])


@pytest.mark.parametrize("estimator, h_optimize, search, optimizer", UNSUPPORTED)
def test_every_unsupported_combination_is_refused(estimator, h_optimize, search, optimizer):
    with pytest.raises(ValueError, match=r"search='carried' needs optimizer='L-BFGS-B' and "
                                         r"h_optimize='first'; got optimizer="):
        HeteroscedasticGP(estimator=estimator, h_optimize=h_optimize, search=search,
                          optimizer=optimizer)


@pytest.mark.parametrize("estimator, h_optimize, optimizer, expected", [
    ("leverage", None, "L-BFGS-B", ("first", "carried")),
    ("paper", None, "L-BFGS-B", ("every", "full")),
    ("paper", "first", "L-BFGS-B", ("first", "carried")),
    ("leverage", "every", "L-BFGS-B", ("every", "full")),
    ("leverage", None, "CG", ("first", "full")),
    ("paper", "first", None, ("first", "full"))])
def test_search_none_is_carried_where_supported_else_full(estimator, h_optimize, optimizer,
                                                          expected):
    model = HeteroscedasticGP(estimator=estimator, h_optimize=h_optimize, optimizer=optimizer)
    assert (model.h_optimize, model.search) == expected


def test_the_refusal_names_the_default_it_resolved():
    with pytest.raises(ValueError, match="h_optimize='every' \\(the default of "
                                         "estimator='paper'\\)"):
        HeteroscedasticGP(estimator="paper", search="carried")
    with pytest.raises(ValueError, match="search must be one of"):
        HeteroscedasticGP(search="fast")
