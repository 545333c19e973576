"""Why a model's horizontal rollouts fail in Fig. 3a: refit one (N, trial) and look inside.

Measures, for one model test of Sec. 3.2 refitted as the sweep fits it (both models, the same
random-policy data and test trajectory as ``hetpg.experiments.model_test``), for x (the first
horizontal variable): the true per-step change against the target's spread (the USBL noise);
each model's noise variance against the truth 2 sigma(r)^2 (the variance of a difference of two
USBL readings), as the median ratio over the training points and as a standard deviation on the
test trajectory; the mean one-step predicted change from the test trajectory's observed states;
and the rollout MSE, beside the committed result's when ``--results`` holds it. It feeds the
Fig. 3a AUV bullets of docs/results.md (the four failing fits).

    python scripts/studies/fig3a_diagnose.py 10 8                 # the AUV, N = 10, trial 8
    python scripts/studies/fig3a_diagnose.py 5 0 --domain usv --results path/to/results

A heteroscedastic fit at N = 20 takes minutes.
"""

from hetpg import runtime

runtime.configure()  # before numpy and mujoco are imported: one BLAS thread, EGL

import argparse  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from envs import common  # noqa: E402
from hetpg import domains  # noqa: E402
from hetpg.experiments.model_test import (horizontal, random_policy_data,  # noqa: E402
                                          trajectory_errors)
from hetpg.gp import GP, PAPER, HeteroscedasticGP  # noqa: E402


def parser():
    p = argparse.ArgumentParser(prog="fig3a_diagnose.py", description=__doc__.splitlines()[0])
    p.add_argument("trajectories", type=int, metavar="N", help="training trajectories")
    p.add_argument("trial", type=int, metavar="TRIAL", help="the trial (its seed)")
    p.add_argument("--domain", default="auv", choices=domains.NAMES,
                   help="the Fig. 3a domain (default: auv)")
    p.add_argument("--horizon", type=int, default=20, help="steps per trajectory (Sec. 3.2: 20)")
    p.add_argument("--results", type=pathlib.Path, default=pathlib.Path("results"),
                   help="results folder whose fig3a-<domain>/ holds the committed tests")
    return p


def model_seed(trial):
    """The models' seed in trial `trial`, as hetpg.experiments.model_test draws it (stream 4);
    the committed rollout MSE printed beside the refit's checks that they agree."""
    return int(np.random.SeedSequence([trial, 4]).generate_state(1)[0])


def committed_rollout(results, domain, model, trajectories, trial):
    """The committed test's rollout MSE per state variable (a dict), or None."""
    file = (results / f"fig3a-{domain}" / f"{domain}-{model}-n{trajectories}-t{trial}"
            / "model-error.json")
    return json.loads(file.read_text())["rollout"] if file.is_file() else None


def main(argv=None):
    args = parser().parse_args(argv)
    n, t = args.trajectories, args.trial
    spec = domains.get(args.domain)
    x = spec.state_names.index(horizontal(spec)[0])
    position = list(spec.position_index[:2])
    alpha_a, alpha_x = common.usbl_noise_parameters(spec.make_env().physics)
    train = random_policy_data(spec, n, t, args.horizon, stream=0)
    test = random_policy_data(spec, 1, t, args.horizon, stream=1)
    X, Y = train.inputs(), train.targets("delta")
    true_change = train.true_next[:, x] - train.true_states[:, x]
    test_change = test.true_next[:, x] - test.true_states[:, x]
    print(f"{args.domain}, N = {n}, trial {t}: true |change of x| per step "
          f"{np.abs(true_change).mean():.3f} m, target sd {Y[:, x].std():.2f} m")

    def truth(log):
        """2 sigma(r)^2 of x's target at each of `log`'s transitions (true ranges)."""
        r = np.hypot(*log.true_states[:, position].T)
        return 2 * common.usbl_noise_sd(r, alpha_a, alpha_x) ** 2

    warnings.simplefilter("ignore")
    models = (("gp", GP(seed=model_seed(t))),
              ("het", HeteroscedasticGP(tol=1e-4, max_iter=1000, n_samples=100,
                                        seed=model_seed(t), estimator=PAPER)))
    for name, model in models:
        start = time.perf_counter()
        model.fit(X, Y)
        seconds = time.perf_counter() - start
        # the noise part of the predictive variance: predict(noise=True) - predict(noise=False)
        noise_train = model.predict(X)[1][:, x] - model.predict(X, noise=False)[1][:, x]
        noise_test = (model.predict(test.inputs())[1][:, x]
                      - model.predict(test.inputs(), noise=False)[1][:, x])
        mean, _ = model.predict(test.inputs())
        errors = trajectory_errors(model, test)["rollout"]
        committed = committed_rollout(args.results, args.domain, name, n, t)
        names = [spec.state_names[i] for i in position]
        print(f"  {name} ({seconds:.0f} s): noise variance / truth on the training points, "
              f"median {np.median(noise_train / truth(train)):.2g}; noise sd on the test "
              f"trajectory {np.sqrt(noise_test.mean()):.2f} m (truth "
              f"{np.sqrt(truth(test).mean()):.2f}); one-step predicted |change of x| "
              f"{np.abs(mean[:, x]).mean():.3f} m (true {np.abs(test_change).mean():.3f}); "
              f"rollout MSE " + ", ".join(f"{v} {errors[i]:.3g}" for v, i in zip(names, position))
              + ("" if committed is None else " (committed: " + ", ".join(
                  f"{v} {committed[v]:.3g}" for v in names) + ")"))


if __name__ == "__main__":
    main()
