"""The one place the models' arguments are checked: constructor settings (resolved once) and
input data. Every check raises ValueError naming the argument.

Supported input range: training ``X`` and ``Y`` must satisfy ``|value| <= MAX_ABS_VALUE``
(1e150), so that the standardisation's sum of squares cannot overflow (for any n below 4e7);
query inputs ``Xs`` must lie within ``MAX_STANDARDISED_INPUT`` (1e100) training standard
deviations of the training mean in every column, so that the kernel's squared distances stay
finite at every length scale above 1e-50 (the box allows 1e-3). Beyond about 40 length scales
the kernel is exactly 0 anyway, so within the box the bound changes no prediction.

Size. An exact fit holds a few dense (n, n) float64 matrices (``FIT_MATRICES``, measured:
docs/notes/gp.md); ``check_fit_memory`` refuses a fit that needs more than the memory the system
reports available (``available_memory``) before anything of that size is allocated.

Copies. ``warn_duplicate_rows`` warns where rows of (X, Y) repeat exactly: the likelihood reads
copies as independent observations that agree exactly, i.e. as evidence of no noise.
"""

import contextlib
import contextvars
import os
import warnings

import numpy as np

from hetpg.gp import estimators
from hetpg.gp.search import OPTIMIZERS

H_OPTIMIZE = ("first", "every")
"""The values of ``HeteroscedasticGP(h_optimize=...)``."""

SEARCHES = ("carried", "full")
"""The values of ``HeteroscedasticGP(search=...)`` (None: carried where supported, else full)."""

MAX_ABS_VALUE = 1e150
"""Largest |value| of training X and Y: their standardisation (a sum of squares) stays finite."""

MAX_STANDARDISED_INPUT = 1e100
"""Largest |(x - mean) / std| of a query input: squared distances over length scales down to
1e-50 stay finite (float64 overflows at 1.8e308)."""

_OPTIMIZERS = OPTIMIZERS + (None,)

FIT_MATRICES = {"GP": (1, 3), "HeteroscedasticGP": (2, 5)}
"""{model: (a, b)}: a fit of m outputs holds at most a m + b float64 (n, n) matrices at once
(the fitted factors, a per output, and one evidence evaluation's kernel, factor and inverse
with their temporaries); measured peaks: docs/notes/gp.md. HeteroscedasticGP adds its (m, n,
n_samples) base draws, and a warm start from a HeteroscedasticGP of n_init rows its noise
predicted at the new inputs: the init's L^-1 per output and a (n, n_init) cross-kernel and
product."""

FIT_OVERHEAD = 2 ** 20
"""Bytes of a fit that do not grow as n^2 (optimiser state, (n,) and (n, d) arrays): they
matter at small n only, where the check never refuses."""


class FitMemoryError(MemoryError, ValueError):
    """An exact fit would need more memory than is available; raised before allocating it."""


class DuplicateRowsWarning(UserWarning):
    """Rows of the training data repeat exactly (the same x and the same y)."""


# True inside a fit whose data were checked: the standard GP that starts Alg. 1 sees the same
# data and need not check (or warn) again.
_CHECKED = contextvars.ContextVar("hetpg_gp_fit_checked", default=False)


# -- settings ------------------------------------------------------------------------------


def gp_settings(optimizer, n_restarts, jitter, max_jitter):
    """The settings both models share, checked: {name: value}."""
    if optimizer not in _OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {_OPTIMIZERS}; got {optimizer!r}")
    if not (np.isfinite(jitter) and jitter >= 0):
        raise ValueError(f"jitter must be a finite number >= 0; got {jitter}")
    if not (np.isfinite(max_jitter) and max_jitter >= 0):
        raise ValueError(f"max_jitter must be a finite number >= 0; got {max_jitter}")
    if int(n_restarts) != n_restarts or n_restarts < 0:
        raise ValueError(f"n_restarts must be an integer >= 0; got {n_restarts}")
    return {"optimizer": optimizer, "n_restarts": int(n_restarts), "jitter": jitter,
            "max_jitter": max_jitter}


def carries(optimizer, h_optimize):
    """Whether the EM's maximisations can carry their curvature (search="carried"): with
    L-BFGS-B and theta_h maximised in the first E step of a fit only."""
    return optimizer == "L-BFGS-B" and h_optimize == "first"


def heteroscedastic_settings(n_samples, tol, max_iter, optimizer, n_restarts, jitter,
                             max_jitter, h_optimize, search, estimator, h_restarts):
    """HeteroscedasticGP's settings checked and resolved: {name: value}, with h_optimize and
    h_restarts the estimator's defaults where None, and search "carried" or "full" (None:
    carried where supported). An explicit search="carried" that cannot carry is refused."""
    settings = gp_settings(optimizer, n_restarts, jitter, max_jitter)
    strategy = estimators.get(estimator)
    given_h_optimize = h_optimize
    h_optimize = strategy.h_optimize if h_optimize is None else h_optimize
    h_restarts = strategy.h_restarts if h_restarts is None else h_restarts
    if h_optimize not in H_OPTIMIZE:
        raise ValueError(f"h_optimize must be one of {H_OPTIMIZE}; got {h_optimize!r}")
    if isinstance(h_restarts, bool) or int(h_restarts) != h_restarts or h_restarts < 0:
        raise ValueError(f"h_restarts must be an integer >= 0; got {h_restarts}")
    if search is not None and search not in SEARCHES:
        raise ValueError(f"search must be one of {SEARCHES} or None; got {search!r}")
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples must be an integer >= 1; got {n_samples}")
    if not (np.isfinite(tol) and tol > 0):
        raise ValueError(f"tol must be a finite number > 0; got {tol}")
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"max_iter must be an integer >= 1; got {max_iter}")
    can_carry = carries(optimizer, h_optimize)
    if search == "carried" and not can_carry:
        default = (f" (the default of estimator={estimator!r})" if given_h_optimize is None
                   else "")
        raise ValueError(
            f"search='carried' needs optimizer='L-BFGS-B' and h_optimize='first'; got "
            f"optimizer={optimizer!r} and h_optimize={h_optimize!r}{default}: pass "
            f"search='full', or search=None (carried where supported)")
    settings.update(n_samples=int(n_samples), tol=tol, max_iter=int(max_iter),
                    h_optimize=h_optimize, estimator=estimator, h_restarts=int(h_restarts),
                    search=search or ("carried" if can_carry else "full"))
    return settings


# -- data ----------------------------------------------------------------------------------


def as_inputs(X, name="X", n_features=None):
    """Return X as a float (n, d) array or raise ValueError naming the argument."""
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array of shape (n, d); got shape {X.shape}")
    if n_features is not None and X.shape[1] != n_features:
        raise ValueError(
            f"{name} must have {n_features} columns (the number of training features); "
            f"got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError(f"{name} contains NaN or inf")
    return X


def _largest_excess(A, limit, scale=1.0):
    """None if every |A| / scale <= limit, else (largest |A| / scale, its column).

    The comparison is made as |A| > limit * scale, so huge values are refused without
    overflowing (and warning) first.
    """
    magnitude = np.abs(A)
    if not np.any(magnitude > limit * scale):
        return None
    with np.errstate(over="ignore"):
        worst = np.max(magnitude / scale, axis=0)
    column = int(np.argmax(worst))
    return worst[column], column


def _check_training_magnitude(A, name):
    """Refuse training values A: (n, p) whose standardisation would overflow."""
    excess = _largest_excess(A, MAX_ABS_VALUE)
    if excess is not None:
        raise ValueError(
            f"{name} has values of magnitude up to {excess[0]:.3g} (column {excess[1]}); "
            f"supported are |{name}| <= {MAX_ABS_VALUE:.0e} (larger values overflow the "
            f"standardisation)")


def as_training_data(X, Y):
    """Validate training data; return X (n, d), Y (n, m) and whether Y was 1-D."""
    X = as_inputs(X, "X")
    Y = np.asarray(Y, dtype=float)
    if Y.ndim not in (1, 2):
        raise ValueError(f"Y must have shape (n,) or (n, m); got shape {Y.shape}")
    if Y.shape[0] != X.shape[0]:
        raise ValueError(
            f"X and Y must have the same number of rows; got X {X.shape} and Y {Y.shape}")
    if not np.all(np.isfinite(Y)):
        raise ValueError("Y contains NaN or inf")
    if X.shape[0] < 2:
        raise ValueError(f"at least 2 training points are needed; got {X.shape[0]}")
    if X.shape[1] < 1 or (Y.ndim == 2 and Y.shape[1] < 1):
        raise ValueError(f"X and Y need at least one column; got X {X.shape} and Y {Y.shape}")
    _check_training_magnitude(X, "X")
    _check_training_magnitude(Y[:, None] if Y.ndim == 1 else Y, "Y")
    return X, (Y[:, None] if Y.ndim == 1 else Y), Y.ndim == 1


def as_query(Xs, n_features, x_mean, x_std):
    """Query inputs Xs: (k, d) validated and standardised with the training x_mean, x_std."""
    centred = as_inputs(Xs, "Xs", n_features) - x_mean
    excess = _largest_excess(centred, MAX_STANDARDISED_INPUT, x_std)
    if excess is not None:
        raise ValueError(
            f"Xs has values {excess[0]:.3g} training standard deviations from the training "
            f"mean (column {excess[1]}); supported are at most {MAX_STANDARDISED_INPUT:.0e} "
            f"(farther ones overflow the kernel's squared distances)")
    return centred / x_std


def as_hyperparameters(theta, n_outputs, n_params, name):
    """Return theta as a finite (m, p) float array (a (p,) vector is broadcast to all outputs)."""
    theta = np.array(theta, dtype=float)
    if theta.ndim == 1:
        theta = np.tile(theta, (n_outputs, 1))
    if theta.shape != (n_outputs, n_params):
        raise ValueError(
            f"{name} must have shape ({n_outputs}, {n_params}) or ({n_params},); "
            f"got shape {theta.shape}")
    if not np.all(np.isfinite(theta)):
        raise ValueError(f"{name} contains NaN or inf")
    return theta


# -- size and copies -----------------------------------------------------------------------


def _meminfo_available():
    """MemAvailable of /proc/meminfo in bytes, or None where there is none (not Linux)."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return None


def _cgroup_headroom():
    """The memory cgroup's limit minus its usage in bytes (v2, then v1), or None if unlimited."""
    for limit_file, usage_file in (("memory.max", "memory.current"),
                                   ("memory/memory.limit_in_bytes",
                                    "memory/memory.usage_in_bytes")):
        try:
            with open(f"/sys/fs/cgroup/{limit_file}") as f:
                limit = f.read().strip()
            with open(f"/sys/fs/cgroup/{usage_file}") as f:
                usage = int(f.read().strip())
        except (OSError, ValueError):
            continue
        # v2 says "max", v1 a number near 2**63, where no limit is set
        if limit == "max" or int(limit) >= 2 ** 60:
            return None
        return max(int(limit) - usage, 0)
    return None


def available_memory():
    """(bytes, where they were read) the system reports this process can still allocate:
    MemAvailable of /proc/meminfo, capped by the memory cgroup's headroom (containers), else
    the available physical pages of os.sysconf; (None, None) where none of them is known."""
    candidates = []
    meminfo = _meminfo_available()
    if meminfo is not None:
        candidates.append((meminfo, "MemAvailable in /proc/meminfo"))
    headroom = _cgroup_headroom()
    if headroom is not None:
        candidates.append((headroom, "the memory cgroup's limit minus its usage"))
    if not candidates:
        try:
            pages = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            return None, None
        if pages > 0:
            candidates.append((pages, "os.sysconf('SC_AVPHYS_PAGES')"))
    return min(candidates, default=(None, None))


def _format_bytes(size):
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if size < 1024 or unit == "PiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.3g} {unit}"
        size /= 1024


def fit_bytes(model, n, m, n_samples=0, n_init=0):
    """Bytes an exact fit of `model` ("GP" or "HeteroscedasticGP") on n rows and m outputs holds
    at its peak (``FIT_MATRICES``), with n_samples base draws per row and output and a warm
    start from a HeteroscedasticGP of n_init rows (0: none)."""
    per_output, shared = FIT_MATRICES[model]
    return FIT_OVERHEAD + 8 * ((per_output * m + shared) * n * n + m * n * n_samples
                               + m * n_init * n_init + 2 * n * n_init)


def check_fit_memory(model, n, m, n_samples=0, n_init=0):
    """Raise FitMemoryError if an exact fit of n rows, m outputs (see ``fit_bytes``) needs more
    memory than ``available_memory`` reports (no check where it reports none)."""
    if _CHECKED.get():
        return
    needed = fit_bytes(model, n, m, n_samples, n_init)
    limit, source = available_memory()
    if limit is None or needed <= limit:
        return
    per_output, shared = FIT_MATRICES[model]
    matrices = per_output * m + shared
    # the largest n whose cold fit fits: 8 (matrices n^2 + m n_samples n) <= limit - overhead
    b, room = m * n_samples, max(limit - FIT_OVERHEAD, 0) / 8
    n_max = int((-b + np.sqrt(b * b + 4.0 * matrices * room)) / (2 * matrices))
    raise FitMemoryError(
        f"X has n={n} rows: an exact {model} fit of {m} output(s) needs about "
        f"{_format_bytes(needed)} ({matrices} float64 (n, n) matrices), more than the "
        f"{_format_bytes(limit)} available ({source}): fit a subsample of at most {n_max} "
        f"rows{' without init' if n_init else ''}, or use a sparse GP (inducing points) for "
        f"data this large")


def warn_duplicate_rows(X, Y, stacklevel):
    """Warn (DuplicateRowsWarning) if rows of X: (n, d) with Y: (n, m) repeat exactly."""
    if _CHECKED.get():
        return
    n = X.shape[0]
    distinct = len(np.unique(np.column_stack([X, Y]), axis=0))
    if distinct == n:
        return
    warnings.warn(
        f"X, Y: {n - distinct} of {n} rows are exact copies of another row (the same x and the "
        f"same y; {distinct} distinct rows): a GP reads copies as independent observations "
        f"that agree exactly, i.e. as evidence of no noise, which pulls the learned noise "
        f"toward its floor (all the way when many rows are copies); "
        f"drop the copies (e.g. np.unique(np.column_stack([X, Y]), axis=0)) unless they are "
        f"real repeated measurements. Repeated inputs with different y are fine",
        DuplicateRowsWarning, stacklevel=stacklevel + 1)


@contextlib.contextmanager
def data_checked():
    """Within: fits skip ``check_fit_memory`` and ``warn_duplicate_rows`` (the caller did)."""
    token = _CHECKED.set(True)
    try:
        yield
    finally:
        _CHECKED.reset(token)
