"""Reproduces the paper's experiments (Sec. 3.2-3.6) as sweeps of independent runs.

    hetpg-reproduce fig2  [--domain point|usv]       N = 5, 10, 20; het and gp; 10 trials; U = 200
    hetpg-reproduce fig3a [--domain point|usv|auv]   model error vs N = 1..20 random trajectories
    hetpg-reproduce fig3b                            auv, T = 100, N = 5, het and gp, 10 trials
    hetpg-reproduce fig4  [--domain point|usv]       paths of a fig2 run's policies (het, N = 10)
    hetpg-reproduce all --quick                      everything, small, in minutes

Runs go to <work>/<experiment>/<run>/ (checkpoints, transitions); each finished run's small
files to <results>/<experiment>/<run>/, then <results>/<experiment>.csv and .png. The same
command again skips finished runs and resumes the others. --commit commits each finished run's
results folder to git as it finishes. --ray runs on a local Ray instance, --ray ADDRESS on a
cluster (~ and $VARS in --work expand on each node). Without a --domain, every domain of the
figure.
"""

import argparse
import pathlib
import sys

from hetpg import checks, cli, experiments, sweeps
from hetpg.pg import MODELS

LOCAL = "local"  # --ray without an address


def ray_address(text):
    """--ray ADDRESS: "auto", HOST:PORT or ray://HOST:PORT ("local", the value of a bare --ray:
    a new local instance)."""
    if text == LOCAL:
        return text
    try:
        sweeps.ray_endpoint(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def parser():
    p = argparse.ArgumentParser(prog="hetpg-reproduce", description=__doc__.splitlines()[0],
                                epilog="\n".join(__doc__.splitlines()[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    common = argparse.ArgumentParser(add_help=False)
    scale = common.add_argument_group("scale (default: the paper's; --quick: a small grid)")
    scale.add_argument("--quick", action="store_true",
                       help="a small grid of short runs with cheap model settings, in "
                            "experiments named <experiment>-quick")
    scale.add_argument("--trials", type=cli.positive_int, default=None,
                       help="trials per (model, N); trial t has seed t")
    scale.add_argument("--updates", type=cli.positive_int, default=None,
                       help="U of the training runs (fig2, fig3b, fig4)")
    scale.add_argument("--trajectories", type=cli.positive_int, nargs="+", default=None,
                       metavar="N", help="the values of N")
    scale.add_argument("--models", nargs="+", choices=MODELS, default=None, metavar="MODEL",
                       help=f"the models, of {', '.join(MODELS)} (default: both)")
    where = common.add_argument_group("where")
    where.add_argument("--workers", type=cli.positive_int, default=None,
                       help="local pool processes (default: the machine's cores; 1 runs in "
                            "this process); with --ray: tasks at once (default: the "
                            "cluster's CPUs) and a local instance's CPUs")
    where.add_argument("--ray", nargs="?", const=LOCAL, default=None, type=ray_address,
                       metavar="ADDRESS",
                       help="run on Ray: a new local instance, or the cluster at ADDRESS")
    where.add_argument("--results", type=pathlib.Path, default=pathlib.Path("results"),
                       help="finished runs' small files, tables and figures")
    where.add_argument("--work", default="runs",
                       help="run directories (checkpoints, transitions; not for committing)")
    where.add_argument("--commit", action="store_true",
                       help="git add + commit each finished run's results folder")
    where.add_argument("--aggregate-only", action="store_true",
                       help="run nothing: tables and figures from what --results holds")
    where.add_argument("--no-progress", action="store_true", help="no progress bar")
    where.add_argument("--markdown", action="store_true",
                       help="print each experiment's tables as Markdown (for docs/results.md), "
                            "from its CSVs")
    sub = p.add_subparsers(dest="figure", required=True, metavar="{fig2,fig3a,fig3b,fig4,all}")
    for figure, text in (("fig2", "learning curves of point and usv"),
                         ("fig3a", "model error against N (Sec. 3.2)"),
                         ("fig3b", "auv learning curves, T = 100"),
                         ("fig4", "paths as the policy improves")):
        s = sub.add_parser(figure, parents=[common], help=text,
                           description=f"{text}. {_scale_text(figure)}")
        domains = experiments.FIGURE_DOMAINS[figure]
        if len(domains) > 1:
            s.add_argument("--domain", choices=domains, default=None,
                           help="one domain (default: all of them)")
    sub.add_parser("all", parents=[common], help="every experiment",
                   description="every experiment (with --quick: in minutes)")
    return p


def _scale_text(figure):
    """The grid sizes of `figure` in words, from hetpg.experiments (PAPER, QUICK)."""
    if figure == "fig4":
        n = experiments.FIG4_TRAJECTORIES
        return (f"One het run of the fig2 grid (trial 0, N = {n}, or the grid's largest N "
                "when it has none; --trajectories N picks it), run here when fig2 has not "
                "run it.")
    words = []
    for scale in (experiments.PAPER[figure], experiments.QUICK[figure]):
        ns = scale.trajectories
        n = f"{ns[0]}..{ns[-1]}" if len(ns) > 3 else ", ".join(map(str, ns))
        words.append(f"N = {n}; {scale.trials} trials"
                     + (f"; U = {scale.updates}" if scale.updates else ""))
    return f"The paper's grid: {words[0]} (--quick: {words[1]})."


def build_experiments(args):
    figures = experiments.FIGURES if args.figure == "all" else (args.figure,)
    built = []
    for figure in figures:
        built += experiments.build(figure, getattr(args, "domain", None), quick=args.quick,
                                   trials=args.trials, updates=args.updates,
                                   trajectories=args.trajectories, models=args.models)
    return built


def main(argv=None):
    p = parser()
    args = p.parse_args(argv)
    try:
        built = build_experiments(args)
    except checks.SettingError as error:
        p.error(f"argument --{error.name}: expected {error.expected}, got {error.value!r}")
    failed = False
    if not args.aggregate_only:
        points = experiments.points_of(built)
        try:
            backend = sweeps.make_backend(args.workers, args.ray)
        except sweeps.SweepError as error:
            p.error(f"argument --ray: {error}" if args.ray else str(error))
        try:
            report = sweeps.run_sweep(points, args.results, args.work, backend,
                                      commit_runs=args.commit, progress=not args.no_progress)
        except sweeps.BackendError as error:
            p.exit(1, f"{p.prog}: error: {error}\n")
        except (sweeps.SweepError, checks.SettingError) as error:
            backend.close()
            p.error(str(error))
        except KeyboardInterrupt:
            p.exit(130, f"{p.prog}: interrupted; finished runs are kept in {args.results} and "
                        "the same command resumes the others\n")
        for line in report.lines():
            print(line)
        failed = bool(report.failed)
    for experiment in built:
        try:
            # the tables cover the experiment's every finished run, not only this grid's part
            written = experiments.summarise(experiments.covering(experiment, args.quick),
                                            args.results)
            tables = experiments.markdown(experiment, args.results) if args.markdown else ""
        except (sweeps.SweepError, ValueError, OSError) as error:
            p.exit(1, f"{p.prog}: error: {experiment.name}: {error}\n")
        if written:
            print(f"{experiment.name}: wrote " + ", ".join(str(w) for w in written))
        else:
            print(f"{experiment.name}: no finished runs yet in {args.results}")
        if written and tables:
            print(f"\n{tables}\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
