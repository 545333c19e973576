"""Why the AUV's horizontal rollouts fail in Fig. 3a: refit one (N, trial) and look inside.

    python docs/notes/fig3a-scripts/diagnose.py N TRIAL     (from the repository root)

Refits both models exactly as ``hetpg.experiments.model_test`` does and prints, for x:
the true per-step change against the target's spread (the USBL noise); each model's noise
variance against the truth 2 sigma(r)^2 (the variance of a difference of two USBL readings),
as the median ratio over the training points and as a standard deviation on the test
trajectory; the mean one-step predicted change from the test trajectory's observed states;
and the rollout MSE.
"""
import sys
import time
import warnings

import numpy as np

from envs import common
from hetpg import domains
from hetpg.experiments import _seed, random_policy_data, trajectory_errors
from hetpg.gp import GP, HeteroscedasticGP

n, t = int(sys.argv[1]), int(sys.argv[2])
spec = domains.get("auv")
alpha_a, alpha_x = common.usbl_noise_parameters(spec.make_env().physics)
train = random_policy_data(spec, n, t, 20, stream=0)
test = random_policy_data(spec, 1, t, 20, stream=1)
X, Y = train.inputs(), train.targets("delta")
true_change = train.true_next[:, 0] - train.true_states[:, 0]
test_change = test.true_next[:, 0] - test.true_states[:, 0]
print(f"N = {n}, trial {t}: true |change of x| per step {np.abs(true_change).mean():.3f} m, "
      f"target sd {Y[:, 0].std():.2f} m")
warnings.simplefilter("ignore")
def truth(log):
    """2 sigma(r)^2 of x's target at each of `log`'s transitions (true ranges)."""
    return 2 * common.usbl_noise_sd(np.hypot(*log.true_states[:, :2].T), alpha_a, alpha_x) ** 2


for name, model in (("gp", GP(seed=_seed(t, 4))),
                    ("het", HeteroscedasticGP(tol=1e-4, max_iter=1000, n_samples=100,
                                              seed=_seed(t, 4), estimator="paper"))):
    start = time.perf_counter()
    model.fit(X, Y)
    seconds = time.perf_counter() - start
    # the noise part of the predictive variance: predict(noise=True) - predict(noise=False)
    noise_train = model.predict(X)[1][:, 0] - model.predict(X, noise=False)[1][:, 0]
    noise_test = (model.predict(test.inputs())[1][:, 0]
                  - model.predict(test.inputs(), noise=False)[1][:, 0])
    mean, _ = model.predict(test.inputs())
    errors = trajectory_errors(model, test)["rollout"]
    print(f"  {name} ({seconds:.0f} s): noise variance / truth on the training points, median "
          f"{np.median(noise_train / truth(train)):.2g}; noise sd on the test trajectory "
          f"{np.sqrt(noise_test.mean()):.2f} m (truth {np.sqrt(truth(test).mean()):.2f}); "
          f"one-step predicted |change of x| {np.abs(mean[:, 0]).mean():.3f} m (true "
          f"{np.abs(test_change).mean():.3f}); rollout MSE x {errors[0]:.3g}, y {errors[1]:.3g}")
