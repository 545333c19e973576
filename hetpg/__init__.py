"""hetpg: model-based policy gradients with heteroscedastic Gaussian processes.

Modules: ``hetpg.gp`` (exact and most-likely heteroscedastic GPs). The learner
(policies, rollouts, Alg. 2/3) builds on it; ``hetpg.gp`` imports no MuJoCo.
"""

__version__ = "0.1.0"
