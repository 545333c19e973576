"""Learns a policy for a suite task with the heteroscedastic or the standard GP model (Alg. 2).

    python scripts/train.py --domain usv --model het --trajectories 10 --updates 200 --seed 0 \
        --out runs/usv-het-n10-s0
    python scripts/train.py --out runs/usv-het-n10-s0 --resume      # continue a killed run

Unset settings take the domain's defaults (hetpg/domains.py); every value used is written to
<out>/config.json. The run directory layout is described in hetpg/runs.py.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see tests/conftest.py: 2 threads thrash here

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import pathlib
import sys

from tqdm import tqdm  # noqa: E402

from hetpg import domains  # noqa: E402
from hetpg.cli import (flag, non_negative_float, non_negative_int, positive_float,  # noqa: E402
                       positive_int)
from hetpg.pg import MODELS, SCHEDULES, STEP_RULES, Config  # noqa: E402
from hetpg.rollout import MODES  # noqa: E402
from hetpg.runs import Run, RunDirectoryError  # noqa: E402


def parser():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    # Every setting defaults to None so that we know which ones were given (for --resume).
    p.add_argument("--out", type=pathlib.Path, required=True, help="run directory")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--domain", choices=sorted(domains.DOMAINS), default=None, help="(usv)")
    p.add_argument("--model", choices=MODELS, default=None, help="het or gp (het)")
    p.add_argument("--trajectories", type=positive_int, default=None, help="N per update")
    p.add_argument("--updates", type=positive_int, default=None, help="U")
    p.add_argument("--seed", type=int, default=None, help="(0)")
    p.add_argument("--beta", type=positive_float, default=None, help="learning rate")
    p.add_argument("--max-step", type=positive_float, default=None,
                   help="largest L2 parameter change per update")
    p.add_argument("--step-rule", choices=STEP_RULES, default=None,
                   help="capped: beta grad capped at --max-step; normalized: steps of length "
                        "--max-step (the domain's: normalized on usv, capped elsewhere)")
    p.add_argument("--line-search", type=non_negative_int, default=None,
                   help="also try steps / 2^j, j < k, through the model; keep the best (usv 4, else 0)")
    p.add_argument("--schedule", choices=SCHEDULES, default=None,
                   help="of beta and --max-step (robbins-monro on usv, fixed elsewhere)")
    p.add_argument("--schedule-decay", type=positive_float, default=None,
                   help="Robbins-Monro: rate / (1 + update / decay) (usv 20, else 50)")
    p.add_argument("--dtheta", type=positive_float, default=None, help="perturbation of Alg. 3")
    p.add_argument("--gamma", type=float, default=None, help="discount (1)")
    p.add_argument("--horizon", type=positive_int, default=None, help="T (the task's)")
    p.add_argument("--rollout", choices=MODES, default=None, help="mean or sample (the domain's: sample on point, mean on usv/auv)")
    p.add_argument("--particles", type=positive_int, default=None, help="sample-mode draws per start (10)")
    p.add_argument("--target", choices=("delta", "absolute"), default=None, help="(delta)")
    p.add_argument("--explore", type=non_negative_float, default=None,
                   help="sd of data-collection action noise, fraction of the action half-range "
                        "(point 0.2, else 0)")
    p.add_argument("--accumulate", type=flag, default=None, help="keep D_f across updates")
    p.add_argument("--n-samples", type=positive_int, default=None, help="M of Alg. 1 (100)")
    p.add_argument("--tol", type=positive_float, default=None, help="EM tolerance (1e-4)")
    p.add_argument("--max-iter", type=positive_int, default=None, help="EM cap per update (10)")
    p.add_argument("--h-optimize", choices=("first", "every"), default=None,
                   help="re-maximise the h-process evidence in the first or every E step")
    p.add_argument("--heldout-episodes", type=positive_int, default=None)
    return p


def main(argv=None):
    p = parser()
    args = p.parse_args(argv)
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(Config)
             if getattr(args, f.name, None) is not None}
    try:
        if args.resume:
            run = Run.resume(args.out, given)
        else:
            run = Run.create(args.out, Config(**given))
    except (RunDirectoryError, ValueError) as error:
        p.error(str(error))
    cfg = run.trainer.config
    bar = tqdm(total=cfg.updates, initial=run.trainer.update, unit="update",
               desc=f"{cfg.domain}/{cfg.model} N={cfg.trajectories}")
    bar.set_postfix(true_return=f"{run.rows[-1]['true_return']:.0f}")
    while not run.done:
        row = run.step()
        bar.update(1)
        bar.set_postfix(true_return=f"{row['true_return']:.0f}", fit=f"{row['fit_time']:.2f}s",
                        em=row["em_iterations"])
    bar.close()
    first, last = run.rows[0]["true_return"], run.rows[-1]["true_return"]
    print(f"{run.path}: true return {first:.1f} (initial) -> {last:.1f} after "
          f"{run.trainer.update} updates")
    return 0


if __name__ == "__main__":
    sys.exit(main())
