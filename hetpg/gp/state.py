"""The saved state of a fitted model: its layout, the encoder (``model.state()``), the
validator and ``from_state``.

A state is a flat dict whose values are numpy arrays (float64 or int64, never object arrays)
or JSON scalars (str, int, float, bool, None), independent of the models' private attributes. A
run checkpoint stores the arrays in an ``.npz`` (read back with ``allow_pickle=False``) and the
rest as JSON; ``from_state(state)`` rebuilds the fitted model, recomputing its Cholesky factors
from the data and hyperparameters, and it predicts, evaluates and warm-starts bit for bit as
the original. ``STATE_VERSION`` is bumped whenever the layout changes; ``from_state`` reads the
current version only. n training points, d inputs, m outputs; "standardised" as in
``hetpg.gp.models``:

=====================  =========  ===============================================================
key                    value      meaning
=====================  =========  ===============================================================
``format``             str        ``"hetpg.gp"`` (``STATE_FORMAT``)
``version``            int        ``STATE_VERSION`` (2)
``class``              str        ``"GP"`` or ``"HeteroscedasticGP"``
constructor arguments  scalars    every ``__init__`` argument by name, as the constructor
                                  resolved it (``h_optimize``, ``h_restarts``: the estimator's
                                  defaults filled in; ``search``: "carried" or "full", the one
                                  the EM ran); ``seed`` an int or None
``X``                  (n, d)     standardised training inputs (float64)
``Y``                  (n, m)     standardised training targets (float64)
``x_mean, x_std``      (d,)       input standardisation (std > 0; 1 for constant columns)
``y_mean, y_std``      (m,)       target standardisation (std > 0)
``y_was_1d``           bool       Y was (n,): outputs are returned as (k,) and floats
GP only:
``hyperparameters``    (m, d+2)   ``hyperparameters_``
HeteroscedasticGP only:
``f_hyperparameters``  (m, d+1)   ``f_hyperparameters_``
``h_hyperparameters``  (m, d+2)   ``h_hyperparameters_``
``z``                  (n, m)     ``z_``, the last E step's log-variance observations
``z_mean, z_std``      (m,)       the standardisation of z the h-process is conditioned on
``z_noise``            (n, m)     ``z_noise_``, the known noise of z (zeros for "paper")
``n_iter_per_output``  (m,) int   ``n_iter_per_output_``
``delta_theta``        (m,)       ``delta_theta_``
``n_iter``             int        ``n_iter_`` (= max of ``n_iter_per_output``)
``converged``          bool       ``converged_``
``f_curvature``        (m, d+1,   per output, the -Hessian estimate (BFGS) of the f-process
                       d+1)       evidence a warm start carries over (``search="carried"``); a
                                  zero matrix: none
``h_curvature``        (m, d+2,   the same for the h-process evidence
                       d+2)
=====================  =========  ===============================================================

A state written before the constructor resolved ``search`` (same version) may hold
``search="carried"`` for a combination that cannot carry (``h_optimize="every"``, or an
optimizer other than L-BFGS-B): that EM searched in full, and such a state is read as
``search="full"``, which refits bit for bit as it did.
"""

import dataclasses
import numbers

import numpy as np

from hetpg.gp import estimators
from hetpg.gp._validation import carries

__all__ = ["DATA_ARRAYS", "LAYOUTS", "STATE_FORMAT", "STATE_VERSION", "from_state"]

STATE_FORMAT = "hetpg.gp"
"""The ``format`` entry of every ``state()``."""

STATE_VERSION = 2
"""The layout version of ``state()``; bumped whenever the layout changes."""


@dataclasses.dataclass(frozen=True)
class Layout:
    """The keys of one class's state besides the header and the data: settings (name, kind),
    arrays (name, axis names, kind) and fitted scalars (name, kind)."""

    settings: tuple
    arrays: tuple
    scalars: tuple
    check: object = None
    """check(model, values): the fitted values against the constructed model's settings."""


def _check_em(model, values):
    """The counts and the noise of z of a HeteroscedasticGP state against its settings."""
    counts = values["n_iter_per_output"]
    if np.any(counts > model.max_iter):
        raise ValueError(f"state key 'n_iter_per_output' must hold EM iteration counts in "
                         f"[1, max_iter={model.max_iter}]; got {counts.tolist()}")
    if values["n_iter"] != counts.max():
        raise ValueError(f"state key 'n_iter' must be the maximum of 'n_iter_per_output' "
                         f"({counts.max()}); got {values['n_iter']}")
    if not estimators.get(model.estimator).valid_z_noise(values["z_noise"]):
        raise ValueError(f"state key 'z_noise' must be > 0 for estimator={model.estimator!r} "
                         f"(the known noise of z)")


LAYOUTS = {
    "GP": Layout(
        settings=(("optimizer", "optimizer"), ("n_restarts", "int"), ("seed", "seed"),
                  ("jitter", "number"), ("max_jitter", "number")),
        arrays=(("hyperparameters", ("m", "d+2"), "finite"),),
        scalars=()),
    "HeteroscedasticGP": Layout(
        settings=(("n_samples", "int"), ("tol", "number"), ("max_iter", "int"),
                  ("seed", "seed"), ("optimizer", "optimizer"), ("n_restarts", "int"),
                  ("jitter", "number"), ("max_jitter", "number"), ("h_optimize", "str"),
                  ("search", "str"), ("estimator", "str"), ("h_restarts", "int")),
        arrays=(("f_hyperparameters", ("m", "d+1"), "finite"),
                ("h_hyperparameters", ("m", "d+2"), "finite"),
                ("z", ("n", "m"), "finite"), ("z_mean", ("m",), "finite"),
                ("z_std", ("m",), "positive"), ("n_iter_per_output", ("m",), "count"),
                ("delta_theta", ("m",), "nonnegative"),
                ("f_curvature", ("m", "d+1", "d+1"), "finite"),
                ("h_curvature", ("m", "d+2", "d+2"), "finite"),
                ("z_noise", ("n", "m"), "nonnegative")),
        scalars=(("n_iter", "int"), ("converged", "bool")),
        check=_check_em),
}
"""Per class (the state's ``class``), its keys (table in the module docstring)."""

_HEADER = ("format", "version", "class")
DATA_ARRAYS = (("X", ("n", "d"), "finite"), ("Y", ("n", "m"), "finite"),
               ("x_mean", ("d",), "finite"), ("x_std", ("d",), "positive"),
               ("y_mean", ("m",), "finite"), ("y_std", ("m",), "positive"))
"""The arrays every model state holds: (key, axes, bound), as ``LAYOUTS``' per-class ones."""
_DATA_SCALARS = (("y_was_1d", "bool"),)
_ARRAY_BOUNDS = {"positive": (0, "> 0"), "nonnegative": (0, ">= 0"), "count": (1, ">= 1")}
_SETTING_TYPES = {"int": "an integer", "number": "a number", "seed": "an integer or None",
                  "optimizer": "a string or None", "str": "a string", "bool": "true or false"}
_CLASSES = {}


def restorable(cls):
    """Class decorator: ``from_state`` rebuilds a state whose class is cls._STATE_CLASS (a key
    of LAYOUTS) as cls."""
    _CLASSES[cls._STATE_CLASS] = cls
    return cls


def encode(model, values):
    """The state of a fitted `model`: the header, its settings (read off the model by the
    names of its layout) and `values`, {key: array or scalar} of the data and the fit; the
    arrays as float64 / int64 copies. Raises ValueError for a seed that cannot be saved."""
    name = model._STATE_CLASS
    state = {"format": STATE_FORMAT, "version": STATE_VERSION, "class": name}
    for key, kind in LAYOUTS[name].settings:
        state[key] = _setting_to_state(kind, getattr(model, key))
    state.update(values)
    return {key: np.array(value, dtype=np.int64 if value.dtype.kind in "iu" else np.float64)
            if isinstance(value, np.ndarray) else value for key, value in state.items()}


def _setting_to_state(kind, value):
    """A constructor argument as the JSON scalar a state stores."""
    if kind == "seed":
        if value is None or (isinstance(value, numbers.Integral)
                             and not isinstance(value, bool)):
            return None if value is None else int(value)
        raise ValueError(
            f"seed={value!r} cannot be saved in a model state: only an int seed or None can "
            f"(a {type(value).__name__} carries a stream position); construct the model with "
            f"seed=<int> to save it")
    if kind == "int":
        return int(value)
    if kind == "number":
        return float(value)
    return None if value is None else str(value)


def _plain(value):
    """A numpy scalar or 0-d array as the Python scalar it holds."""
    if isinstance(value, np.generic) or (isinstance(value, np.ndarray) and value.ndim == 0):
        return value.item()
    return value


def _scalar_from_state(state, key, kind):
    """state[key] as a Python scalar of `kind`, or ValueError naming the key."""
    value = _plain(state[key])
    is_int = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    valid = {"int": is_int,
             "number": is_int or isinstance(value, float),
             "seed": value is None or is_int,
             "optimizer": value is None or isinstance(value, str),
             "str": isinstance(value, str),
             "bool": isinstance(value, bool)}[kind]
    if not valid:
        raise ValueError(f"state key {key!r} must be {_SETTING_TYPES[kind]}; got {value!r}")
    return float(value) if kind == "number" else value


def _array_from_state(state, key, shape, kind, dims):
    """state[key] as a float64 (int64 for counts) copy of shape `shape`, or ValueError naming
    the key. shape: axis names "n", "d", "m" (an unknown one is read off this array into `dims`)
    or "d+1", "d+2"."""
    expected = "(" + ", ".join(shape) + ")"
    try:
        array = np.asarray(state[key])
    except (TypeError, ValueError) as error:
        raise ValueError(f"state key {key!r} must be an array of shape {expected}; "
                         f"got {error}") from None
    integer = kind == "count"
    if array.dtype.kind not in ("iu" if integer else "iuf"):
        raise ValueError(f"state key {key!r} must be {'an integer' if integer else 'a numeric'} "
                         f"array of shape {expected}; got dtype {array.dtype}")
    if array.ndim != len(shape):
        raise ValueError(f"state key {key!r} must have shape {expected}; got {array.shape}")
    for axis, name in zip(array.shape, shape):
        if "+" not in name:
            dims.setdefault(name, axis)
    want = tuple(dims[name[0]] + int(name[2:]) if "+" in name else dims[name] for name in shape)
    if array.shape != want:
        raise ValueError(f"state key {key!r} must have shape {expected} = {want}; "
                         f"got {array.shape}")
    array = np.array(array, dtype=np.int64 if integer else np.float64)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"state key {key!r} contains NaN or inf")
    if kind in _ARRAY_BOUNDS:
        low, text = _ARRAY_BOUNDS[kind]
        if not np.all(array > low if kind == "positive" else array >= low):
            raise ValueError(f"state key {key!r} must be {text}; got {array.tolist()}")
    return array


def _read_header(state):
    """The state's class name, or ValueError naming a wrong header key."""
    for key in _HEADER:
        if key not in state:
            raise ValueError(f"state has no key {key!r}: expected a {STATE_FORMAT!r} model "
                             f"state, version {STATE_VERSION}")
    form, version, name = (_plain(state[key]) for key in _HEADER)
    if form != STATE_FORMAT:
        raise ValueError(f"state key 'format' is {form!r}; expected {STATE_FORMAT!r}")
    if isinstance(version, bool) or version != STATE_VERSION:
        older = (" (version 1, written before the carried search, is no longer read: refit "
                 "the model)" if version == 1 and not isinstance(version, bool) else "")
        raise ValueError(f"state key 'version' is {version!r}; this hetpg reads version "
                         f"{STATE_VERSION} only{older}")
    if not isinstance(name, str) or name not in _CLASSES:
        raise ValueError(f"state key 'class' is {name!r}; expected one of {sorted(_CLASSES)}")
    return name


def from_state(state):
    """The fitted GP or HeteroscedasticGP that ``state()`` described (module docstring).

    state: a mapping with the keys of the layout (numpy arrays and Python or numpy scalars, as
    read back from an ``.npz`` and JSON). The Cholesky factors are recomputed from the data and
    hyperparameters; the model predicts, evaluates and warm-starts bit for bit as the one
    saved. Raises ValueError naming the key for a wrong or missing ``format``, a ``version``
    other than ``STATE_VERSION``, an unknown ``class``, a missing or unexpected key, a wrong
    type or shape, non-finite values, or inconsistent counts (numpy.linalg.LinAlgError, a
    ValueError too, if the hyperparameters do not give a positive definite kernel matrix).
    """
    if not hasattr(state, "keys") or not hasattr(state, "__getitem__"):
        raise ValueError(f"state must be a dict as returned by state(); got {type(state)}")
    name = _read_header(state)
    cls, layout = _CLASSES[name], LAYOUTS[name]
    arrays = DATA_ARRAYS + layout.arrays
    scalars = layout.settings + _DATA_SCALARS + layout.scalars
    keys = _HEADER + tuple(key for key, *_ in arrays) + tuple(key for key, _ in scalars)
    missing = [key for key in keys if key not in state]
    if missing:
        raise ValueError(f"state key {missing[0]!r} is missing (a {name} state of version "
                         f"{STATE_VERSION} has the keys {list(keys)})")
    unexpected = sorted(set(state.keys()) - set(keys))
    if unexpected:
        raise ValueError(f"state has unexpected key(s) {unexpected} (a {name} state of "
                         f"version {STATE_VERSION} has the keys {list(keys)})")
    values = {key: _scalar_from_state(state, key, kind) for key, kind in scalars}
    dims = {}
    for key, shape, kind in arrays:
        values[key] = _array_from_state(state, key, shape, kind, dims)
    if dims["n"] < 2 or dims["d"] < 1 or dims["m"] < 1:
        raise ValueError(f"state keys 'X' and 'Y' must hold at least 2 points, 1 input and 1 "
                         f"output; got X {values['X'].shape} and Y {values['Y'].shape}")
    if values["y_was_1d"] and dims["m"] != 1:
        raise ValueError(f"state key 'y_was_1d' is true but 'Y' has {dims['m']} outputs")
    settings = {key: values[key] for key, _ in layout.settings}
    if settings.get("search") == "carried" and not carries(settings["optimizer"],
                                                           settings["h_optimize"]):
        settings["search"] = "full"  # what such an EM computed (module docstring)
    try:
        model = cls(**settings)
    except ValueError as error:  # the constructor's message names the argument, i.e. the key
        raise ValueError(f"state: {error}") from None
    if layout.check is not None:
        layout.check(model, values)
    model._restore(values)
    return model
