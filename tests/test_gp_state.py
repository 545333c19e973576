"""Tests of the saved state of hetpg.gp models (``state()`` / ``from_state``): a restored model
must be indistinguishable from the original, bit for bit, also after the trip through an
``.npz`` read without pickles and JSON that a run checkpoint makes; bad states are refused with
a message naming the key."""

import json
import warnings

import numpy as np
import pytest

from hetpg.gp import GP, STATE_VERSION, ConvergenceWarning, HeteroscedasticGP, from_state
from hetpg.gp.state import LAYOUTS

JSON_TYPES = (str, int, float, bool, type(None))


def _data(seed, n, d, m):
    """Smooth multi-output data with input-dependent noise; Y is (n,) for m = 1."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2.0, 3.0, (n, d)) * np.linspace(0.5, 2.0, d) + 4.0
    F = np.stack([np.sin(X[:, 0]) + 0.3 * (j + 1) * X[:, -1] for j in range(m)], axis=1)
    Y = 10.0 * (F + (0.05 + 0.1 * np.abs(X[:, :1] - 4.0)) * rng.standard_normal((n, m))) - 3.0
    return X, (Y[:, 0] if m == 1 else Y)


DATASETS = {"m1": dict(n=40, d=2, m=1), "m3": dict(n=36, d=3, m=3)}
MODELS = {
    "GP": lambda: GP(n_restarts=1, seed=3),
    "HeteroscedasticGP": lambda: HeteroscedasticGP(seed=0, max_iter=4, n_samples=30),
    "HeteroscedasticGP-first": lambda: HeteroscedasticGP(seed=np.int64(5), max_iter=3,
                                                         h_optimize="first", tol=1e-3),
}


def _fit(model, X, Y, init=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return model.fit(X, Y, init=init)


@pytest.fixture(scope="module", params=[(m, d) for m in MODELS for d in DATASETS],
                ids=lambda p: f"{p[0]}-{p[1]}")
def fitted(request):
    model_name, data_name = request.param
    X, Y = _data(0, **DATASETS[data_name])
    return _fit(MODELS[model_name](), X, Y), data_name


def _through_checkpoint(state, directory):
    """The state as a run checkpoint stores it: the arrays in an .npz read back with
    allow_pickle=False, everything else as one strict JSON string."""
    arrays = {key: value for key, value in state.items() if isinstance(value, np.ndarray)}
    text = json.dumps({key: value for key, value in state.items() if key not in arrays},
                      allow_nan=False)
    np.savez(directory / "model.npz", **arrays)
    with np.load(directory / "model.npz", allow_pickle=False) as data:
        loaded = {key: data[key] for key in data.files}
    return {**loaded, **json.loads(text)}


def _observables(model, Xq):
    """Everything a caller can read from a fitted model, as a flat list of arrays / scalars."""
    lml, grad = model.log_marginal_likelihood(eval_gradient=True)
    out = [*model.predict(Xq), *model.predict(Xq, noise=False), lml, grad,
           model.log_marginal_likelihood(), model.n_features_in_, model.n_outputs_]
    if isinstance(model, GP):
        return out + [model.hyperparameters_]
    return out + [model.noise_variance(Xq), model.noise_variance(Xq, y_scale=[2.0] *
                                                                 model.n_outputs_),
                  model.f_hyperparameters_, model.h_hyperparameters_, model.z_, model.n_iter_,
                  model.n_iter_per_output_, model.converged_, model.delta_theta_]


def _assert_identical(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert type(x) is type(y)
        assert np.shape(x) == np.shape(y) and np.array_equal(x, y), (x, y)


@pytest.mark.parametrize("transport", ["dict", "checkpoint"])
def test_restored_model_is_bit_identical(fitted, transport, tmp_path):
    model, data_name = fitted
    state = model.state()
    if transport == "checkpoint":
        state = _through_checkpoint(state, tmp_path)
    restored = from_state(state)
    assert type(restored) is type(model)
    Xq = np.random.default_rng(1).uniform(0.0, 9.0, (23, model.n_features_in_))
    _assert_identical(_observables(restored, Xq), _observables(model, Xq))
    settings = [name for name, _ in LAYOUTS[type(model).__name__].settings]
    assert [getattr(restored, s) for s in settings] == [getattr(model, s) for s in settings]
    # the restored model's state is the saved one
    again = restored.state()
    assert again.keys() == model.state().keys()
    assert all(np.array_equal(again[k], v) for k, v in model.state().items())


@pytest.mark.parametrize("refit", ["GP", "HeteroscedasticGP", "HeteroscedasticGP-first"])
def test_warm_start_from_restored_model_is_bit_identical(fitted, refit, tmp_path):
    """h_optimize="first" refits start from the curvatures the state carries."""
    model, data_name = fitted
    restored = from_state(_through_checkpoint(model.state(), tmp_path))
    X2, Y2 = _data(7, **DATASETS[data_name])
    new = {"GP": lambda: GP(),
           "HeteroscedasticGP": lambda: HeteroscedasticGP(seed=1, max_iter=3),
           "HeteroscedasticGP-first": lambda: HeteroscedasticGP(seed=1, max_iter=3,
                                                                h_optimize="first")}[refit]
    from_original = _fit(new(), X2, Y2, init=model)
    from_restored = _fit(new(), X2, Y2, init=restored)
    Xq = np.random.default_rng(2).uniform(0.0, 9.0, (11, model.n_features_in_))
    _assert_identical(_observables(from_restored, Xq), _observables(from_original, Xq))


def test_state_holds_only_numeric_arrays_and_json_scalars(fitted):
    model, _ = fitted
    state = model.state()
    assert (state["format"], state["version"]) == ("hetpg.gp", STATE_VERSION)
    assert state["class"] == type(model).__name__
    for key, value in state.items():
        if isinstance(value, np.ndarray):
            assert value.dtype in (np.float64, np.int64), key
        else:
            assert type(value) in JSON_TYPES, (key, type(value))
    if isinstance(model, HeteroscedasticGP):
        assert state["seed"] == int(model.seed) and type(state["seed"]) is int
    json.dumps({k: v for k, v in state.items() if not isinstance(v, np.ndarray)},
               allow_nan=False)


def test_state_and_restored_model_share_no_arrays(fitted):
    model, _ = fitted
    Xq = np.random.default_rng(3).uniform(0.0, 9.0, (5, model.n_features_in_))
    before = _observables(model, Xq)
    state = model.state()
    restored = from_state(state)
    for value in state.values():
        if isinstance(value, np.ndarray):
            value[...] = 0  # neither the original nor the restored model may change
    _assert_identical(_observables(model, Xq), before)
    _assert_identical(_observables(restored, Xq), before)


@pytest.mark.parametrize("model", [GP(), HeteroscedasticGP()])
def test_unfitted_state_raises_not_fitted(model):
    with pytest.raises(ValueError, match="not fitted yet"):
        model.state()


@pytest.mark.parametrize("cls", [GP, HeteroscedasticGP])
def test_a_generator_seed_cannot_be_saved(cls):
    X, Y = _data(0, n=20, d=2, m=1)
    model = _fit(cls(seed=np.random.default_rng(0), **({"max_iter": 2} if cls is
                                                      HeteroscedasticGP else {})), X, Y)
    with pytest.raises(ValueError, match="seed=Generator.*only an int seed or None"):
        model.state()


@pytest.fixture(scope="module")
def states():
    X, Y = _data(0, **DATASETS["m3"])
    return {"GP": _fit(GP(), X, Y).state(),
            "HeteroscedasticGP": _fit(HeteroscedasticGP(seed=0, max_iter=2), X, Y).state()}


def _without(key):
    return lambda s: {k: v for k, v in s.items() if k != key}


def _with(key, value):
    return lambda s: {**s, key: value(s[key]) if callable(value) else value}


def _nan_at_first(a):
    a = a.copy()
    a.flat[0] = np.nan
    return a


@pytest.mark.parametrize("cls, change, match", [
    ("GP", _without("format"), "no key 'format'"),
    ("GP", _with("format", "sklearn"), "'format' is 'sklearn'; expected 'hetpg.gp'"),
    ("GP", _with("version", 3), "'version' is 3; this hetpg reads version 2 only$"),
    ("GP", _with("version", True), "'version' is True"),
    ("GP", _with("class", "SVR"), "'class' is 'SVR'; expected one of"),
    ("GP", _with("class", ["GP"]), "'class' is \\['GP'\\]; expected one of"),
    ("GP", _without("hyperparameters"), "'hyperparameters' is missing"),
    ("GP", _with("z", np.zeros((36, 3))), "unexpected key\\(s\\) \\['z'\\]"),
    ("GP", _with("hyperparameters", lambda a: a[:, :-1]),
     "'hyperparameters' must have shape \\(m, d\\+2\\) = \\(3, 5\\); got \\(3, 4\\)"),
    ("GP", _with("hyperparameters", _nan_at_first), "'hyperparameters' contains NaN or inf"),
    ("GP", _with("X", lambda a: a[:, 0]), "'X' must have shape \\(n, d\\); got \\(36,\\)"),
    ("GP", _with("X", lambda a: a.astype(object)), "'X' must be a numeric array"),
    ("GP", _with("Y", lambda a: a[:-1]), "'Y' must have shape \\(n, m\\) = \\(36, 3\\)"),
    ("GP", _with("x_std", lambda a: 0 * a), "'x_std' must be > 0"),
    ("GP", _with("y_was_1d", True), "'y_was_1d' is true but 'Y' has 3 outputs"),
    ("GP", _with("y_was_1d", "no"), "'y_was_1d' must be true or false"),
    ("GP", _with("seed", "abc"), "'seed' must be an integer or None"),
    ("GP", _with("n_restarts", 1.5), "'n_restarts' must be an integer"),
    ("GP", _with("jitter", -1.0), "jitter must be a finite number >= 0"),
    ("GP", _with("optimizer", "Adam"), "optimizer must be one of"),
    ("HeteroscedasticGP", _without("z_std"), "'z_std' is missing"),
    ("HeteroscedasticGP", _with("h_hyperparameters", lambda a: np.inf * a),
     "'h_hyperparameters' contains NaN or inf"),
    ("HeteroscedasticGP", _with("f_hyperparameters", lambda a: a[:2]),
     "'f_hyperparameters' must have shape \\(m, d\\+1\\) = \\(3, 4\\); got \\(2, 4\\)"),
    ("HeteroscedasticGP", _with("n_iter_per_output", lambda a: a.astype(float)),
     "'n_iter_per_output' must be an integer array"),
    ("HeteroscedasticGP", _with("n_iter_per_output", lambda a: a + 5),
     "'n_iter_per_output' must hold EM iteration counts in \\[1, max_iter=2\\]"),
    ("HeteroscedasticGP", _with("n_iter", 7), "'n_iter' must be the maximum"),
    ("HeteroscedasticGP", _with("delta_theta", lambda a: -a), "'delta_theta' must be >= 0"),
    ("HeteroscedasticGP", _with("converged", 1), "'converged' must be true or false"),
    ("HeteroscedasticGP", _with("h_optimize", "never"), "h_optimize must be one of"),
])
def test_bad_state_raises_value_error_naming_the_key(states, cls, change, match):
    with pytest.raises(ValueError, match=match):
        from_state(change(dict(states[cls])))


def test_from_state_needs_a_mapping():
    with pytest.raises(ValueError, match="state must be a dict"):
        from_state([("format", "hetpg.gp")])


def test_state_scalars_may_be_numpy_scalars(states):
    """A reader that keeps every value in an array (0-d) still gets the same model."""
    state = {k: v if isinstance(v, np.ndarray) else np.array(v) if v is not None else v
             for k, v in states["HeteroscedasticGP"].items()}
    restored = from_state(state)
    assert restored.state().keys() == states["HeteroscedasticGP"].keys()
    assert all(np.array_equal(restored.state()[k], v)
               for k, v in states["HeteroscedasticGP"].items())


def test_a_version_1_state_is_refused_naming_the_version():
    """Version 1 (before the carried search: no search, estimator, h_restarts, curvatures or
    z_noise) is no longer read, whatever keys it has."""
    X, Y = _data(0, **DATASETS["m3"])
    state = _fit(HeteroscedasticGP(seed=0, max_iter=2, estimator="paper", h_optimize="first"),
                 X, Y).state()
    old = {k: v for k, v in state.items()
           if k not in ("search", "estimator", "h_restarts", "f_curvature", "h_curvature",
                        "z_noise")}
    for version_1 in ({**old, "version": 1}, {**state, "version": 1}):
        with pytest.raises(ValueError, match="state key 'version' is 1; this hetpg reads "
                                             "version 2 only \\(version 1, written before"):
            from_state(version_1)


def test_a_state_that_says_carried_where_the_em_searched_in_full_is_read_as_full(tmp_path):
    """Before the constructor resolved search, a model that could not carry (here
    estimator="paper", whose h_optimize is "every") was saved with search="carried" and
    searched in full: such a state restores as search="full" and predicts and warm-starts bit
    for bit as the model saved (a refit with search="full" is what its EM ran)."""
    X, Y = _data(0, **DATASETS["m3"])
    model = _fit(HeteroscedasticGP(seed=0, max_iter=3, estimator="paper"), X, Y)
    assert model.search == "full" and model.h_optimize == "every"
    written_before = {**_through_checkpoint(model.state(), tmp_path), "search": "carried"}
    restored = from_state(written_before)
    assert restored.search == "full"
    Xq = np.random.default_rng(2).uniform(0.0, 9.0, (5, 3))
    _assert_identical(_observables(restored, Xq), _observables(model, Xq))
    X2, Y2 = _data(7, **DATASETS["m3"])
    refits = [_fit(HeteroscedasticGP(seed=1, max_iter=2, estimator="paper"), X2, Y2, init=m)
              for m in (model, restored)]
    _assert_identical(*(_observables(r, Xq) for r in refits))
    # a combination that carries keeps its search
    carried = _fit(HeteroscedasticGP(seed=0, max_iter=2, estimator="paper", h_optimize="first"),
                   X, Y)
    assert from_state(carried.state()).search == "carried"
