"""Tests of hetpg.gp.search (the maximisation of Eq. 6): scikit-learn's optimum, L-BFGS-B's
evidence reached with fewer factorisations by the carried ascent, and points that cannot be
factorised."""

import numpy as np
import pytest
from gp_helpers import BOX, problem
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from hetpg.gp import evidence as evidence_module
from hetpg.gp import search
from hetpg.gp.evidence import Evidence, EvidencePoint
from hetpg.gp.linalg import DEFAULT_JITTER
from hetpg.gp.search import Stopping, ascend, maximise


def test_maximise_finds_the_sklearn_optimum():
    _, X, y = problem(8, n=50, d=2)
    bounds = [(np.log(1e-3), np.log(1e5))] * 2 + [(np.log(1e-3), np.log(1e2)),
                                                   (np.log(1e-4), np.log(1e1))]
    evidence = Evidence(X, y, bounds)
    sk = GaussianProcessRegressor(ConstantKernel(1.0) * RBF(np.ones(2)) + WhiteKernel(0.1),
                                  alpha=DEFAULT_JITTER, n_restarts_optimizer=3,
                                  random_state=0).fit(X, y)
    for method in ("L-BFGS-B", "CG"):
        theta, lml = maximise(evidence, np.zeros(4), method=method)
        assert lml == pytest.approx(evidence.value_and_grad(theta, False)[0], rel=1e-12)
        assert np.all(theta >= np.array(bounds)[:, 0]) and np.all(theta <= np.array(bounds)[:, 1])
        assert lml >= sk.log_marginal_likelihood_value_ - 1e-3
    with pytest.raises(ValueError, match="rng"):
        maximise(evidence, np.zeros(4), n_restarts=1)
    with pytest.raises(ValueError, match="method"):
        maximise(evidence, np.zeros(4), method="BFGS")


def test_maximise_optimises_only_the_best_of_the_extra_starts(monkeypatch):
    _, X, y = problem(9, n=30, d=2)
    evidence = Evidence(X, y, [BOX] * 4)
    bad, good = np.array([5.0, 5.0, -5.0, -6.0]), np.array([0.0, 0.0, 0.0, -1.0])
    assert evidence.value_and_grad(good, False)[0] > evidence.value_and_grad(bad, False)[0]
    starts = []
    real = search.optimize.minimize

    def recording(fun, x0, **options):
        starts.append(np.array(x0))
        return real(fun, x0, **options)

    monkeypatch.setattr(search.optimize, "minimize", recording)
    maximise(evidence, bad, extra_starts=[good])
    assert len(starts) == 1 and np.array_equal(starts[0], good)


def _fail_where_log_signal_exceeds_1(monkeypatch):
    """Make every Cholesky factorisation with theta[2] (log sigma_f for d = 2) > 1 fail, as
    far-out points of the box can."""
    real = evidence_module.cholesky

    def fragile(K, jitter, max_jitter, output, theta, diagonal=()):
        if theta[2] > 1.0:
            raise np.linalg.LinAlgError("not positive definite (test)")
        return real(K, jitter, max_jitter, output, theta, diagonal)

    monkeypatch.setattr(evidence_module, "cholesky", fragile)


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
    theta, lml = maximise(Evidence(X, y, bounds), np.zeros(4))
    assert np.isfinite(lml) and theta[2] <= 1.0 + 1e-9
    # A start that cannot be factorised still raises the named error.
    with pytest.raises(np.linalg.LinAlgError):
        maximise(Evidence(X, y, [(-1, 1), (-1, 1), (2, 3), (-9, 2)]),
                 np.array([0.0, 0.0, 2.0, -1.0]))


# ------------------------------------------------------------------------------------------------
# The carried ascent (ascend)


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
    first, curvature = ascend(Evidence(X, y, bounds, learn_noise=False, fixed_noise=noise),
                              np.zeros(3))
    assert curvature is not None and curvature.shape == (3, 3)
    np.linalg.cholesky(curvature)  # positive definite
    moved = Evidence(X, y, bounds, learn_noise=False, fixed_noise=noise * 1.05)
    counts = {"n": 0}
    real = EvidencePoint.__init__

    def counting(self, *args, **kwargs):
        counts["n"] += 1
        real(self, *args, **kwargs)

    monkeypatch.setattr(EvidencePoint, "__init__", counting)
    point, _ = ascend(moved, first.theta, curvature, stopping=Stopping(gain_tol=1e-6))
    carried, counts["n"] = counts["n"], 0
    _, reference = maximise(moved, first.theta)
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
    point, _ = ascend(evidence, start, np.eye(4) * 1e-3)  # a curvature that overshoots
    lo, hi = np.array(bounds).T
    assert np.all(point.theta >= lo) and np.all(point.theta <= hi) and point.theta[2] <= 1.0
    assert point.lml >= evidence.value_and_grad(start, False)[0]
