"""Held-out calibration of HeteroscedasticGP against the standard GP and against hetgpy
(Binois, Gramacy & Ludkovski's hetGP, a reference implementation of a heteroscedastic GP).

hetgpy is not a test dependency (its fits take seconds); its held-out NLPD on the very same
splits was measured once and is recorded here with its version and call. ``scripts/bench.py
--only calibration`` measures it again beside ours when hetgpy is installed.
"""

import pathlib
import warnings

import numpy as np
import pytest

from hetpg.gp import GP, ConvergenceWarning, HeteroscedasticGP

MCYCLE = pathlib.Path(__file__).parent / "data" / "mcycle.csv"

# The motorcycle data hold one exact copy of a row (rounded accelerations): a real repeated
# measurement, which the fit's DuplicateRowsWarning rightly reports; the splits keep it.
pytestmark = pytest.mark.filterwarnings("ignore::hetpg.gp.DuplicateRowsWarning")

# hetgpy 1.0.6, hetGP().mle(X, y) with its defaults (Gaussian kernel, automatic bounds);
# predictive variance sd2 + nugs; measured 2026-12-14 on the splits below.
HETGPY_MCYCLE = [4.2642, 4.3568, 4.2153, 4.4459, 4.5745, 4.6653, 4.4328, 4.466, 4.1552, 4.0836]
HETGPY_GOLDBERG = [1.4406, 1.4911, 1.3882, 1.4369, 1.4011, 1.4938, 1.439, 1.4333, 1.4529,
                   1.4151]


def _nlpd(model, X, y):
    """Mean held-out negative log predictive density and the largest squared z."""
    mean, var = model.predict(X)
    return (np.mean(0.5 * np.log(2 * np.pi * var) + 0.5 * (y - mean) ** 2 / var),
            np.max((y - mean) ** 2 / var))


def _mcycle_splits():
    """Ten random 90/10 splits (seeds 0..9): 120 training points, 13 held out."""
    data = np.loadtxt(MCYCLE, delimiter=",", comments="#", skiprows=4)
    X, y = data[:, :1], data[:, 1]
    for seed in range(10):
        order = np.random.default_rng(seed).permutation(len(y))
        yield X[order[13:]], y[order[13:]], X[order[:13]], y[order[:13]]


def _goldberg(rng, n):
    """Kersting et al.'s synthetic problem after Goldberg et al.: y = 2 sin(2 pi x) + (x +
    0.5) eps, x ~ U(0, 1)."""
    x = rng.uniform(0.0, 1.0, n)
    return x[:, None], 2.0 * np.sin(2.0 * np.pi * x) + (x + 0.5) * rng.standard_normal(n)


def _goldberg_splits():
    """Seeds 0..9: 200 training points, 1000 test points."""
    for seed in range(10):
        rng = np.random.default_rng(seed)
        yield (*_goldberg(rng, 200), *_goldberg(rng, 1000))


def _scores(make, splits):
    nlpd, z2 = [], []
    for X, y, X_test, y_test in splits():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            a, b = _nlpd(make().fit(X, y), X_test, y_test)
        nlpd.append(a)
        z2.append(b)
    return np.array(nlpd), np.array(z2)


def test_mcycle_data_is_silvermans():
    data = np.loadtxt(MCYCLE, delimiter=",", comments="#", skiprows=4)
    assert data.shape == (133, 2)
    assert data[0].tolist() == [2.4, 0.0] and data[-1].tolist() == [57.6, 10.7]


def test_motorcycle_heldout_nlpd_beats_the_gp_and_is_within_bounds_of_hetgpy():
    """Measured (seed 0): ours 4.447 +- 0.075 (mean +- se over the 10 splits), largest squared
    z 9.9; the standard GP 4.581 +- 0.073; hetgpy 4.366 +- 0.059 (recorded). The paper's
    estimator scored 4.751 +- 0.258 with a squared z of 41 (and 15.6 +- 11.0, squared z 1448,
    with seed=None in the issue's trial). Asserted: below the GP's mean, within 0.15 of
    hetgpy's mean (about 1.6 combined standard errors; measured 0.081), and no held-out point
    beyond sqrt(30) predicted sd."""
    ours, z2 = _scores(lambda: HeteroscedasticGP(seed=0), _mcycle_splits)
    gp, _ = _scores(GP, _mcycle_splits)
    assert ours.mean() < gp.mean(), (ours.mean(), gp.mean())
    assert ours.mean() <= np.mean(HETGPY_MCYCLE) + 0.15, ours.mean()
    assert z2.max() < 30.0, z2.max()


def test_goldberg_heldout_nlpd_beats_the_gp_and_hetgpy():
    """Measured (seed 0): ours 1.415 +- 0.008, lower than the GP on 10 of 10 seeds (GP 1.485
    +- 0.007); hetgpy 1.439 +- 0.011 (recorded), ours lower on 8 of 10. Asserted: lower than
    the GP on >= 9 of 10 and no worse than hetgpy's mean + 0.01."""
    ours, z2 = _scores(lambda: HeteroscedasticGP(seed=0), _goldberg_splits)
    gp, _ = _scores(GP, _goldberg_splits)
    assert np.sum(ours < gp) >= 9, (ours, gp)
    assert ours.mean() <= np.mean(HETGPY_GOLDBERG) + 0.01, ours.mean()
    assert z2.max() < 30.0


@pytest.mark.parametrize("estimator", ["leverage", "paper"])
def test_each_estimator_is_deterministic_under_a_seed(estimator):
    X, y, X_test, _ = next(_mcycle_splits())
    a = HeteroscedasticGP(seed=3, estimator=estimator).fit(X, y).predict(X_test)
    b = HeteroscedasticGP(seed=3, estimator=estimator).fit(X, y).predict(X_test)
    np.testing.assert_array_equal(a, b)
