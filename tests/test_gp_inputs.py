"""What a fit checks of its data before the work: the memory an exact fit needs (refused before
anything of size n^2 is allocated) and rows that are exact copies of another (warned of), against
independent truths: tracemalloc's measured peak, scikit-learn's likelihood on the full data."""

import tracemalloc
import warnings

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from hetpg.gp import GP, HeteroscedasticGP, _validation
from hetpg.gp.models import DuplicateRowsWarning, FitMemoryError

MODELS = {
    "GP": lambda: GP(),
    "HeteroscedasticGP": lambda: HeteroscedasticGP(seed=0, n_samples=10, max_iter=2),
}


def _data(rng, n, d=2, m=1, noise=0.3):
    X = rng.uniform(-3.0, 3.0, (n, d))
    F = np.sin(X[:, :1]) * np.cos(X[:, -1:]) + np.arange(m)
    return X, F + noise * rng.standard_normal((n, m))


def _quiet_fit(model, X, Y, init=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ConvergenceWarning of a short EM
        return model.fit(X, Y, init=init)


# -- rows that are copies ----------------------------------------------------------------------


@pytest.mark.parametrize("name", MODELS)
def test_exact_copies_warn_once_naming_how_many_and_what_to_do(name):
    X, Y = _data(np.random.default_rng(0), 30)
    copies_X, copies_Y = np.repeat(X, 3, axis=0), np.repeat(Y, 3, axis=0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        MODELS[name]().fit(copies_X, copies_Y)
    duplicates = [w for w in record if issubclass(w.category, DuplicateRowsWarning)]
    # once per fit (the standard GP that starts Alg. 1 does not warn again), at the caller's line
    assert len(duplicates) == 1 and issubclass(duplicates[0].category, UserWarning)
    assert duplicates[0].filename == __file__
    message = str(duplicates[0].message)
    assert "60 of 90 rows are exact copies" in message and "30 distinct" in message
    assert "np.unique" in message and "noise" in message


def test_copies_are_evidence_of_no_noise_for_scikit_learn_too():
    """Why a warning and not a fix: the likelihood itself, scikit-learn's as ours, prefers a
    vanishing noise on copied rows over the noise the distinct rows carry."""
    X, Y = _data(np.random.default_rng(1), 30)
    y = Y[:, 0]
    theta = _quiet_fit(GP(), X, y).hyperparameters_[0]
    floor = theta.copy()
    floor[-1] = np.log(1e-3)  # noise sd 1e-3 in standardised units
    copies_X, copies_y = np.repeat(X, 3, axis=0), np.repeat(y, 3)
    with pytest.warns(DuplicateRowsWarning):
        gp = GP(optimizer=None).fit(copies_X, copies_y)
    ours = [gp.log_marginal_likelihood(t) for t in (theta, floor)]
    theirs = [_sklearn_lml(t, copies_X, copies_y) for t in (theta, floor)]
    np.testing.assert_allclose(ours, theirs, rtol=1e-8)
    assert theirs[1] > theirs[0] + 50.0
    # on the distinct rows, the fitted noise is the better one
    assert _sklearn_lml(theta, X, y) > _sklearn_lml(floor, X, y)


def _sklearn_lml(theta, X, y):
    """scikit-learn's log evidence of (X, y) at our log-hyperparameters (standardised units),
    in original units: on the standardised data, minus n log std(y)."""
    d = X.shape[1]
    kernel = (ConstantKernel(np.exp(2 * theta[d]), "fixed") * RBF(np.exp(theta[:d]), "fixed")
              + WhiteKernel(np.exp(2 * theta[d + 1]), "fixed"))
    Xs = (X - X.mean(0)) / X.std(0)
    ys = (y - y.mean()) / y.std()
    sk = GaussianProcessRegressor(kernel, alpha=1e-10, optimizer=None).fit(Xs, ys)
    return sk.log_marginal_likelihood_value_ - len(y) * np.log(y.std())


def test_replicated_inputs_with_different_y_are_fine_and_match_scikit_learn():
    """Replicates (one x, several noisy y) are ordinary data: no warning, and the evidence and
    the fit are those of the full data (scikit-learn on every row as the oracle)."""
    rng = np.random.default_rng(2)
    X, _ = _data(rng, 40)
    X = np.repeat(X, 3, axis=0)
    y = np.sin(X[:, 0]) * np.cos(X[:, 1]) + 0.3 * rng.standard_normal(len(X))
    with warnings.catch_warnings():
        warnings.simplefilter("error", DuplicateRowsWarning)
        gp = GP(n_restarts=2, seed=0).fit(X, y)
    theta = gp.hyperparameters_[0]
    np.testing.assert_allclose(gp.log_marginal_likelihood(), _sklearn_lml(theta, X, y),
                               rtol=1e-8)
    kernel = ConstantKernel() * RBF(np.ones(2)) + WhiteKernel()
    sk = GaussianProcessRegressor(kernel, alpha=1e-10, normalize_y=True, n_restarts_optimizer=2,
                                  random_state=0).fit(X, y)
    assert gp.log_marginal_likelihood() >= (sk.log_marginal_likelihood_value_
                                            - len(y) * np.log(y.std()) - 1e-4)
    # the noise the replicates show: sd 0.3, in original units
    noise_sd = np.exp(theta[-1]) * y.std()
    assert 0.22 < noise_sd < 0.38


def test_the_learners_data_have_no_copies():
    """The transitions the learner fits (a tiny run's first update, every domain) draw no
    warning: continuous states under a noisy sensor never repeat exactly."""
    from hetpg.pg import Config, Trainer

    for domain in ("point", "usv", "auv"):
        trainer = Trainer(Config(domain=domain, trajectories=2, seed=3))
        log = trainer.collect(seed=5)
        X, Y = log.inputs(), log.targets(trainer.config.target)
        with warnings.catch_warnings():
            warnings.simplefilter("error", DuplicateRowsWarning)
            _validation.warn_duplicate_rows(*_validation.as_training_data(X, Y)[:2],
                                            stacklevel=1)


# -- memory ------------------------------------------------------------------------------------


def _limit(monkeypatch, limit):
    monkeypatch.setattr(_validation, "available_memory", lambda: (limit, "a test limit"))


@pytest.mark.parametrize("name", MODELS)
def test_a_fit_too_large_for_the_limit_is_refused_before_allocating(name, monkeypatch):
    X, Y = _data(np.random.default_rng(3), 400, m=2)
    _limit(monkeypatch, 3 * 10 ** 6)
    tracemalloc.start()
    try:
        with pytest.raises(FitMemoryError) as raised:
            MODELS[name]().fit(X, Y)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10 ** 5  # no (400, 400) float64 (1.28 MB) was allocated
    error = raised.value
    assert isinstance(error, MemoryError) and isinstance(error, ValueError)
    needed = _validation.fit_bytes(name, 400, 2, 10 if name != "GP" else 0)
    message = str(error)
    assert f"X has n=400 rows: an exact {name} fit of 2 output(s)" in message
    assert f"{needed / 2 ** 20:.3g} MiB" in message
    assert "2.86 MiB available (a test limit)" in message
    assert "subsample" in message and "sparse GP" in message
    # the subsample it names is the largest that fits
    n_max = int(message.split("at most ")[1].split()[0])
    samples = 10 if name != "GP" else 0
    assert _validation.fit_bytes(name, n_max, 2, samples) <= 3 * 10 ** 6
    assert _validation.fit_bytes(name, n_max + 1, 2, samples) > 3 * 10 ** 6
    _quiet_fit(MODELS[name](), X[:n_max], Y[:n_max])


def test_a_million_rows_are_refused_on_this_machine():
    """The issue's case (an attempt to allocate 7.28 TiB): refused by the machine's own limit."""
    X = np.random.default_rng(4).uniform(size=(10 ** 6, 1))
    with pytest.raises(FitMemoryError, match=r"n=1000000 rows.*29.1 TiB.*available \("):
        GP().fit(X, X[:, 0])


def test_an_unknown_limit_checks_nothing(monkeypatch):
    _limit(monkeypatch, None)
    X, Y = _data(np.random.default_rng(5), 50)
    assert GP(optimizer=None).fit(X, Y).n_features_in_ == 2


def test_the_available_memory_is_read_where_the_system_reports_it():
    limit, source = _validation.available_memory()
    if limit is None:
        pytest.skip("this system reports no available memory")
    assert 0 < limit and isinstance(source, str)


def _measured_peak(fit):
    tracemalloc.start()
    try:
        fit()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("m", [1, 3])
def test_the_estimate_bounds_the_measured_peak_of_a_fit(name, m):
    """fit_bytes against tracemalloc (numpy reports its buffers to it), cold and warm-started
    from either model: an upper bound, and not a loose one."""
    rng = np.random.default_rng(6)
    X, Y = _data(rng, 300, m=m)
    model = MODELS[name]
    samples = 0 if name == "GP" else model().n_samples
    for init in (None, *(_quiet_fit(make(), *_data(rng, 250, m=m)) for make in MODELS.values())):
        n_init = 250 if isinstance(init, HeteroscedasticGP) else 0
        estimate = _validation.fit_bytes(name, 300, m, samples, n_init)
        peak = _measured_peak(lambda: _quiet_fit(model(), X, Y, init=init))
        assert 0.5 * estimate < peak <= estimate, (type(init).__name__, peak / estimate)
