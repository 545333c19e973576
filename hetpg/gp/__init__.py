"""Exact Gaussian processes and the most-likely heteroscedastic GP (Kersting et al.).

A scikit-learn-like interface; every output column is an independent GP::

    gp = GP().fit(X, Y)                     # X: (n, d), Y: (n,) or (n, m)
    mean, var = gp.predict(Xs)              # (k,) or (k, m); var includes the noise
    hgp = HeteroscedasticGP(seed=0).fit(X, Y, init=previous_model)
    mean, var = hgp.predict(Xs)             # Eq. 1
    hgp.noise_variance(Xs)                  # g(x*), as the estimator predicts it
    same = from_state(hgp.state())          # numpy arrays + JSON scalars, no pickle

What lives where:

* ``models``: ``GP`` and the standardisation both models share;
* ``heteroscedastic``: ``HeteroscedasticGP`` and its EM (Alg. 1);
* ``estimators``: the E step's estimators ``"paper"`` and ``"leverage"`` (z, the h-process
  noise, the predicted noise, their defaults);
* ``state``: the saved state's layout, encoder, validator and ``from_state``;
* ``evidence``: Eq. 6 and its gradient; ``search``: its maximisation;
* ``linalg``: kernels, Cholesky with escalating jitter, inverses, the conditioned ``Posterior``;
* ``box``: the hyperparameter box and default starts; ``_validation``: the argument checks and
  the supported input range.

Measurements: docs/notes/gp.md and docs/notes/refit-speed.md. Only numpy and scipy are used; no
global state is changed (BLAS threads included).
"""

from hetpg.gp._validation import H_OPTIMIZE, SEARCHES
from hetpg.gp.estimators import ESTIMATORS, LEVERAGE, PAPER, leverage_moments
from hetpg.gp.heteroscedastic import ConvergenceWarning, HeteroscedasticGP
from hetpg.gp.models import GP, DuplicateRowsWarning, FitMemoryError
from hetpg.gp.state import STATE_FORMAT, STATE_VERSION, from_state

__all__ = ["ESTIMATORS", "GP", "H_OPTIMIZE", "DuplicateRowsWarning", "FitMemoryError", "LEVERAGE", "PAPER", "SEARCHES", "STATE_FORMAT",
           "STATE_VERSION", "ConvergenceWarning", "HeteroscedasticGP", "from_state",
           "leverage_moments"]
