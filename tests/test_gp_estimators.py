"""Tests of hetpg.gp.estimators: the leverage moments against their closed forms and Monte
Carlo, each estimator's z against its definition, and the registry."""

import numpy as np
import pytest

from hetpg.gp import ESTIMATORS, estimators, leverage_moments


def test_leverage_moments_are_the_log_chi_square_ones_at_full_leverage_and_match_monte_carlo():
    """b(1) = digamma(1/2) + log 2 and v(1) = pi^2 / 2 (the log-chi-square bias and variance),
    b(0) = v(0) = 0, and at rho = 0.3, 0.9, 0.999 the Monte-Carlo mean and variance of
    log(rho u^2 + 1 - rho) over 2e6 draws, within 5 standard errors (plus the 1e-3
    interpolation error)."""
    from scipy.special import digamma

    b, v = leverage_moments(np.array([1.0, 0.0]))
    assert b[0] == pytest.approx(digamma(0.5) + np.log(2.0), abs=1e-9)
    assert v[0] == pytest.approx(np.pi ** 2 / 2, abs=1e-9)
    assert b[1] == pytest.approx(0.0, abs=1e-12) and v[1] == pytest.approx(0.0, abs=1e-12)
    u = np.random.default_rng(0).standard_normal(2_000_000)
    for rho in (0.3, 0.9, 0.999):
        logs = np.log(rho * u ** 2 + 1.0 - rho)
        (b,), (v,) = leverage_moments(np.array([rho]))
        se_mean = logs.std() / np.sqrt(u.size)
        se_var = np.sqrt(np.mean((logs - logs.mean()) ** 4) - logs.var() ** 2) / np.sqrt(u.size)
        assert abs(b - logs.mean()) < 5 * se_mean + 1e-3, rho
        assert abs(v - logs.var()) < 5 * se_var + 1e-3, rho


def test_each_estimators_z_is_its_definition():
    """Paper: Alg. 1 line 7 from the given draws (no known noise); leverage: log of the exact
    expectation minus b(rho), with v(rho) as its noise, on a hand-made posterior."""
    rng = np.random.default_rng(3)
    y, mean = rng.standard_normal(7), 0.3 * rng.standard_normal(7)
    latent, noise = np.full(7, 0.2), np.linspace(0.3, 1.0, 7)
    base = rng.standard_normal((7, 500))
    z, z_noise = estimators.get("paper").observations(y, mean, latent, noise, base)
    samples = mean[:, None] + np.sqrt(latent + noise)[:, None] * base
    np.testing.assert_allclose(z, np.log(np.mean(0.5 * (y[:, None] - samples) ** 2, axis=1)),
                               rtol=1e-12)
    assert np.all(z_noise == 0)
    z, z_noise = estimators.get("leverage").observations(y, mean, latent, noise, base)
    b, v = leverage_moments(1.0 - latent / noise)
    np.testing.assert_allclose(z, np.log((y - mean) ** 2 + latent) - b, rtol=1e-12)
    np.testing.assert_allclose(z_noise, v, rtol=1e-12)


def test_registry_and_defaults():
    assert [estimators.get(name).name for name in ESTIMATORS] == list(ESTIMATORS)
    assert (estimators.get("paper").h_optimize, estimators.get("paper").h_restarts) == ("every", 0)
    assert (estimators.get("leverage").h_optimize,
            estimators.get("leverage").h_restarts) == ("first", 4)
    for bad in ("kersting", None, ["paper"]):
        with pytest.raises(ValueError, match="estimator must be one of"):
            estimators.get(bad)
