"""Trains a model-free baseline (stable-baselines3's SAC or PPO) on a suite task, scored as the
model-based learner is scored (hetpg.baselines).

    hetpg-baseline --domain point --agent sac --episodes 2000 --seed 0 --out runs/point-sac-s0
    hetpg-baseline ... --episodes 20000 --out runs/point-sac-s0    # continue to a larger budget

The same command on an existing run directory continues it from its checkpoint. Needs the
baselines extra: pip install "hetpg[baselines]".
"""

import argparse
import pathlib
import sys

from tqdm import tqdm

from hetpg import baselines, checks, cli, domains


def parser():
    p = argparse.ArgumentParser(prog="hetpg-baseline", description=__doc__.splitlines()[0],
                                epilog="\n".join(__doc__.splitlines()[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    defaults = baselines.Settings()
    p.add_argument("--out", type=pathlib.Path, required=True, help="run directory")
    p.add_argument("--domain", choices=domains.NAMES, default=defaults.domain,
                   help=f"the suite's task (default: {defaults.domain})")
    p.add_argument("--agent", choices=baselines.AGENTS, default=defaults.agent,
                   help=f"the agent (default: {defaults.agent})")
    p.add_argument("--setting", choices=baselines.SETTINGS, default=defaults.setting,
                   help="the agent's documented defaults, rl-baselines3-zoo's tuned setting "
                        "for the most similar task, or the defaults under stable-baselines3's "
                        f"VecNormalize (default: {defaults.setting})")
    p.add_argument("--seed", type=cli.TYPES[checks.non_negative_int], default=defaults.seed,
                   help=f"seed of the agent and its environment (default: {defaults.seed})")
    p.add_argument("--episodes", type=cli.positive_int, default=defaults.episodes,
                   help=f"training episodes (default: {defaults.episodes}, the learner's "
                        "N = 10 x U = 200)")
    p.add_argument("--eval-every", type=cli.positive_int, default=defaults.eval_every,
                   help="training episodes between evaluations (default: "
                        f"{defaults.eval_every}, the learner's N per update)")
    return p


def main(argv=None):
    p = parser()
    args = p.parse_args(argv)
    try:
        settings = baselines.Settings(domain=args.domain, agent=args.agent,
                                      setting=args.setting, seed=args.seed,
                                      episodes=args.episodes, eval_every=args.eval_every)
    except checks.SettingError as error:
        option = "--" + error.name.replace("_", "-")
        p.error(f"argument {option}: expected {error.expected}, got {error.value!r}")
    bar = tqdm(total=settings.evaluations, unit="evaluation",
               desc=f"{settings.domain}/{settings.agent}-{settings.setting}")

    def progress(k, total):
        bar.n = k
        bar.refresh()

    try:
        rows = baselines.train(args.out, settings, on_evaluation=progress)
    except ImportError as error:
        p.exit(1, f"{p.prog}: error: {error}\n")
    except baselines.BaselineError as error:
        p.error(str(error))
    except OSError as error:
        p.exit(1, f"{p.prog}: error: {error.filename or args.out}: {error.strerror or error}; "
                  "the last checkpoint is kept: fix the cause and run the same command\n")
    finally:
        bar.close()
    first, last = rows[0], rows[-1]
    print(f"{args.out}: true return {first['true_return']:.1f} (untrained) -> "
          f"{last['true_return']:.1f} after {last['episodes']} training episodes; closest "
          f"approach {last['closest_distance']:.1f} m, final distance "
          f"{last['final_distance']:.1f} m ({last['train_seconds']:.0f} s of training)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
