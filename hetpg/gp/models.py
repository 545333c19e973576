"""The exact GP and what both models share: standardisation, output shapes, the evidence report.

Standardisation. ``fit`` standardises every input column and every output column with the
training mean and (population, ddof=0) standard deviation; a column whose standard deviation is
below ``STD_FLOOR`` is only centred. All hyperparameters live in these standardised units.
``predict``, ``noise_variance`` and ``log_marginal_likelihood`` return the user's (original)
units: for output j, ``lml_original = lml_standardised - n log(std_y_j)`` (the Jacobian of the
affine map), which is what scikit-learn reports on the unscaled targets.

Hyperparameters are plain numpy arrays in natural logarithms, standardised units, one row per
output; assigning to them re-conditions the model (the Cholesky factors are recomputed).

Before a fit allocates anything of size n^2, it refuses data whose exact fit needs more memory
than is available (``FitMemoryError``, a MemoryError and a ValueError) and warns of rows of
(X, Y) that are exact copies of another (``DuplicateRowsWarning``): hetpg.gp._validation.
"""

import numpy as np

from hetpg.gp import _validation, box
from hetpg.gp._validation import DuplicateRowsWarning, FitMemoryError
from hetpg.gp.evidence import Evidence
from hetpg.gp.linalg import DEFAULT_JITTER, DEFAULT_MAX_JITTER, Posterior
from hetpg.gp.search import maximise
from hetpg.gp.state import encode, restorable

__all__ = ["GP", "DuplicateRowsWarning", "FitMemoryError"]

STD_FLOOR = 1e-12
"""Standard deviations below this are replaced by 1 when standardising (constant columns)."""


def standardiser(A):
    """Column means and floored standard deviations of A: (p,), (p,)."""
    mean = A.mean(axis=0)
    std = A.std(axis=0)
    return mean, np.where(std > STD_FLOOR, std, 1.0)


class Standardised:
    """Shared fit/predict bookkeeping: standardisation, output shapes, the saved state and the
    evidence report.

    Subclasses define ``_evidence(j)`` (the Eq. 6 problem, ``hetpg.gp.evidence.Evidence``, of
    output j at the fitted noise), ``_fitted_state()``, ``_restore(values)`` and
    ``_gp_start(gp)`` (the (m, d + 2) hyperparameters a GP fit warm-started from them begins
    at).
    """

    def _set_data(self, X, Y, n_samples=0, init=None):
        """Validate and standardise the training data of a fit, refusing a fit too large for
        the available memory (n_samples: base draws per row and output; init: the fit's) and
        warning of rows that repeat exactly, before anything of size n^2 is allocated."""
        X, Y, self._y_was_1d = _validation.as_training_data(X, Y)
        # a HeteroscedasticGP init predicts its noise at X (a GP init gives numbers only)
        noise_init = isinstance(init, Standardised) and not isinstance(init, GP)
        n_init = getattr(init, "_X", np.empty((0, 0))).shape[0] if noise_init else 0
        _validation.check_fit_memory(self._STATE_CLASS, X.shape[0], Y.shape[1], n_samples,
                                     n_init)
        _validation.warn_duplicate_rows(X, Y, stacklevel=3)  # the caller of fit
        self._x_mean, self._x_std = standardiser(X)
        self._y_mean, self._y_std = standardiser(Y)
        self._X = (X - self._x_mean) / self._x_std
        self._Y = (Y - self._y_mean) / self._y_std
        self.n_features_in_ = X.shape[1]
        self.n_outputs_ = Y.shape[1]

    def _check_fitted(self):
        if getattr(self, "_posteriors", None) is None:
            raise ValueError(
                f"this {type(self).__name__} is not fitted yet: call fit(X, Y) before using it")

    def _query(self, Xs):
        """Xs: (k, d) validated and standardised (hetpg.gp._validation's supported range)."""
        self._check_fitted()
        return _validation.as_query(Xs, self.n_features_in_, self._x_mean, self._x_std)

    def _training_inputs(self):
        """The training inputs in user units, (n, d), as the standardised ones map back."""
        return self._X * self._x_std + self._x_mean

    def _noise_of(self, model):
        """A fitted HeteroscedasticGP's noise variance at our training inputs, (n, m), in our
        standardised target units: how a warm start carries K_g over."""
        X = self._training_inputs()
        return model.noise_variance(X, y_scale=self._y_std).reshape(len(X), -1)

    def _shape_output(self, A):
        """(k, m) -> (k,) if Y was 1-D."""
        return A[:, 0] if self._y_was_1d else A

    def _shape_per_output(self, a):
        return float(a[0]) if self._y_was_1d else a

    def state(self):
        """The fitted model as a flat dict of numpy arrays and JSON scalars, in the layout of
        ``hetpg.gp.state`` (version ``STATE_VERSION``); ``from_state`` rebuilds the model.

        The arrays are copies. Raises ValueError if the model is not fitted, or if its ``seed``
        is not an int or None (a numpy.random.Generator's stream position cannot be saved).
        """
        self._check_fitted()
        return encode(self, dict(X=self._X, Y=self._Y, x_mean=self._x_mean, x_std=self._x_std,
                                 y_mean=self._y_mean, y_std=self._y_std,
                                 y_was_1d=bool(self._y_was_1d), **self._fitted_state()))

    def _restore_data(self, values):
        """Set the training data and standardisation from validated state values."""
        self._X, self._Y = values["X"], values["Y"]
        self._x_mean, self._x_std = values["x_mean"], values["x_std"]
        self._y_mean, self._y_std = values["y_mean"], values["y_std"]
        self._y_was_1d = values["y_was_1d"]
        self.n_features_in_, self.n_outputs_ = self._X.shape[1], self._Y.shape[1]

    def _log_marginal_likelihood(self, theta, eval_gradient):
        """Eq. 6 of every output at theta: (m, p), in original units; see the public method."""
        lml = np.empty(self.n_outputs_)
        grad = np.empty_like(theta)
        for j in range(self.n_outputs_):
            lml[j], g = self._evidence(j).value_and_grad(theta[j], eval_gradient)
            if eval_gradient:
                grad[j] = g
        lml = lml - self._X.shape[0] * np.log(self._y_std)
        if eval_gradient:
            return self._shape_per_output(lml), (grad[0] if self._y_was_1d else grad)
        return self._shape_per_output(lml)


@restorable
class GP(Standardised):
    """Exact GP regression, one independent GP per output column (paper Sec. 2: "the analysis
    can be replicated for each additional dimension").

    Parameters
    ----------
    optimizer : "L-BFGS-B" (default), "CG" (the paper's conjugate gradients) or None (keep the
        starting hyperparameters, like scikit-learn's ``optimizer=None``).
    n_restarts : extra optimiser starts drawn uniformly (log space) from ``seed``; default 0.
    seed : int, numpy.random.Generator or None; only restarts use randomness.
    jitter, max_jitter : fixed diagonal jitter, always added (like scikit-learn's ``alpha``), and
        the cap of its escalation where the Cholesky factorisation fails (standardised units).

    Attributes (after fit)
    ----------------------
    hyperparameters_ : (m, d + 2) ``[log l_1..log l_d, log sigma_f, log sigma_n]``, standardised
        units, settable (re-conditions the model).
    n_features_in_, n_outputs_ : d and m.
    """

    _STATE_CLASS = "GP"

    def __init__(self, optimizer="L-BFGS-B", n_restarts=0, seed=None, jitter=DEFAULT_JITTER,
                 max_jitter=DEFAULT_MAX_JITTER):
        vars(self).update(_validation.gp_settings(optimizer, n_restarts, jitter, max_jitter))
        self.seed = seed
        self._posteriors = None

    def fit(self, X, Y, init=None):
        """Fit hyperparameters by maximising the evidence (Eq. 6 with K_g = sigma_n^2 I).

        X: (n, d); Y: (n,) or (n, m). init: None, a fitted GP / HeteroscedasticGP whose
        hyperparameters start the optimiser (warm start), or an array (m, d + 2) or (d + 2,)
        in the ``hyperparameters_`` layout. Returns self.
        """
        self._set_data(X, Y, init=init)
        theta0 = self._initial_hyperparameters(init)
        rng = np.random.default_rng(self.seed)
        theta = theta0.copy()
        if self.optimizer is not None:
            for j in range(self.n_outputs_):
                theta[j], _ = maximise(self._evidence(j), theta0[j], method=self.optimizer,
                                       n_restarts=self.n_restarts, rng=rng)
        self.hyperparameters_ = theta
        return self

    def _initial_hyperparameters(self, init):
        d, m = self.n_features_in_, self.n_outputs_
        if init is None:
            return np.tile(box.default_start(d, True), (m, 1))
        if isinstance(init, Standardised):
            return init._gp_start(self)
        return _validation.as_hyperparameters(init, m, d + 2, "init")

    def _gp_start(self, gp):
        return _validation.as_hyperparameters(self.hyperparameters_, gp.n_outputs_,
                                              gp.n_features_in_ + 2, "init.hyperparameters_")

    def _fitted_state(self):
        return {"hyperparameters": self._theta}

    def _restore(self, values):
        self._restore_data(values)
        self.hyperparameters_ = values["hyperparameters"]  # conditions the posteriors

    def _evidence(self, j):
        """Eq. 6 of output j with a learned homoscedastic noise (standardised units)."""
        return Evidence(self._X, self._Y[:, j], box.bounds(self.n_features_in_, True),
                        learn_noise=True, jitter=self.jitter, max_jitter=self.max_jitter,
                        output=j)

    @property
    def hyperparameters_(self):
        self._check_fitted()
        return self._theta.copy()

    @hyperparameters_.setter
    def hyperparameters_(self, theta):
        if getattr(self, "_X", None) is None:
            raise ValueError("hyperparameters_ can only be set after fit(X, Y)")
        d = self.n_features_in_
        theta = _validation.as_hyperparameters(theta, self.n_outputs_, d + 2, "hyperparameters_")
        posteriors = [
            Posterior(self._X, self._Y[:, j], theta[j], np.exp(2.0 * theta[j, d + 1]),
                      self.jitter, self.max_jitter, j)
            for j in range(self.n_outputs_)]
        self._theta, self._posteriors = theta, posteriors

    def predict(self, Xs, noise=True):
        """Predictive mean and variance at Xs: (k, d) -> mean, var of shape (k,) or (k, m).

        var is the variance of y (noise included) or, with noise=False, of the latent f.
        Original units.
        """
        Xs = self._query(Xs)
        d = self.n_features_in_
        mean = np.empty((Xs.shape[0], self.n_outputs_))
        var = np.empty_like(mean)
        for j, post in enumerate(self._posteriors):
            mean[:, j], var[:, j] = post.predict(Xs, self._X)
            if noise:
                var[:, j] += np.exp(2.0 * self._theta[j, d + 1])
        mean = mean * self._y_std + self._y_mean
        var = var * self._y_std ** 2
        return self._shape_output(mean), self._shape_output(var)

    def log_marginal_likelihood(self, hyperparameters=None, eval_gradient=False):
        """Log evidence per output (m,), or a float for 1-D Y, in original units.

        hyperparameters: None (the fitted ones) or an array in the ``hyperparameters_`` layout.
        With eval_gradient, also returns the gradient wrt the standardised log-hyperparameters,
        shape (m, d + 2) (or (d + 2,) for 1-D Y); the unit change only shifts lml by a constant.
        """
        self._check_fitted()
        theta = (self._theta if hyperparameters is None else
                 _validation.as_hyperparameters(hyperparameters, self.n_outputs_,
                                                self.n_features_in_ + 2, "hyperparameters"))
        return self._log_marginal_likelihood(theta, eval_gradient)
