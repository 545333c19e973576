"""Reproduces the paper's experiments (Sec. 3.2-3.6) as sweeps of independent runs.

    hetpg-reproduce all --quick      every experiment, small, in minutes
    hetpg-reproduce FIGURE --help    a figure's grid, domains and options

Runs go to <work>/<experiment>/<run>/ (checkpoints, transitions); each finished run's small
files to <results>/<experiment>/<run>/, then <results>/<experiment>.csv and .png. <results> is
results/ at the paper's scale and runs/results-quick/ (git-ignored) with --quick, unless
--results names another folder (apart from --work's). The same command again skips finished
runs and resumes the others; one command at a time sweeps an experiment. The tables name each
run they leave out and why. --commit commits each finished run's results folder to git as it
finishes (its files even where .gitignore ignores them), then the tables, the figure and the
session log. --ray runs on a local Ray instance,
--ray ADDRESS on a cluster (~ and $VARS in --work expand on each node). Without a --domain,
every domain of the figure. SIGUSR1 to the driver (``kill -USR1 PID``, a scheduler's warning
before its time limit) lets the runs in flight finish and starts no more; SIGTERM and Ctrl-C
stop them at once.
"""

import argparse
import contextlib
import os
import pathlib
import signal
import sys
import threading
import warnings

from hetpg import baselines, checks, cli, sweeps
from hetpg.experiments import registry
from hetpg.experiments.base import points_of
from hetpg.pg import MODELS

LOCAL = "local"  # --ray without an address
ALL = "all"
RESULTS = pathlib.Path("results")  # the paper-scale experiments' (committed)
QUICK_RESULTS = pathlib.Path("runs", "results-quick")  # --quick's: beside the work, git-ignored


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
    kinds = registry.KINDS
    p = argparse.ArgumentParser(prog="hetpg-reproduce", description=__doc__.splitlines()[0],
                                epilog="\n".join(__doc__.splitlines()[1:]),
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    common = argparse.ArgumentParser(add_help=False)
    scale = common.add_argument_group("scale (default: the paper's; --quick: a small grid)")
    scale.add_argument("--quick", action="store_true",
                       help="a small grid of short runs with cheap model settings, in "
                            f"experiments named <experiment>-quick, written to {QUICK_RESULTS}/ "
                            "unless --results says otherwise")
    scale.add_argument("--trials", type=cli.positive_int, default=None,
                       help="trials per (model, N); trial t has seed t")
    training = ", ".join(kind.name for kind in kinds.values() if kind.trains)
    scale.add_argument("--updates", type=cli.positive_int, default=None,
                       help=f"U of the training runs ({training})")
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
    where.add_argument("--results", type=pathlib.Path, default=None,
                       help=f"finished runs' small files, tables and figures (default: "
                            f"{RESULTS}/; with --quick: {QUICK_RESULTS}/, which git ignores)")
    where.add_argument("--work", default="runs",
                       help="run directories (checkpoints, transitions; not for committing)")
    where.add_argument("--commit", action="store_true",
                       help="git add + commit each finished run's results folder, then the tables, "
                       "figure and session log")
    where.add_argument("--aggregate-only", action="store_true",
                       help="run nothing: tables and figures from what --results holds")
    where.add_argument("--no-progress", action="store_true", help="no progress bar")
    where.add_argument("--markdown", action="store_true",
                       help="print each experiment's tables as Markdown (for docs/results.md), "
                            "from its CSVs")
    sub = p.add_subparsers(dest="figure", required=True,
                           metavar="{" + ",".join([*kinds, ALL]) + "}")
    for kind in kinds.values():
        s = sub.add_parser(kind.name, parents=[common], help=kind.help,
                           description=f"{kind.help}. {kind.scale_text()}")
        if len(kind.domains) > 1:
            s.add_argument("--domain", choices=kind.domains, default=None,
                           help="one domain (default: all of them)")
        if "agents" in kind.options:
            s.add_argument("--agents", nargs="+", choices=baselines.AGENTS, default=None,
                           metavar="AGENT", help=f"the agents, of {', '.join(baselines.AGENTS)}"
                           " (default: both)")
        if "settings" in kind.options:
            s.add_argument("--settings", nargs="+", choices=baselines.SETTINGS, default=None,
                           metavar="SETTING", help="the agents' settings, of "
                           f"{', '.join(baselines.SETTINGS)} (default: all)")
        if "episodes" in kind.options:
            s.add_argument("--episodes", type=cli.positive_int, default=None,
                           help="training episodes of each run (default: the grid's; a "
                                "finished run continues to a larger budget)")
    paper = ", ".join(kind.name for kind in registry.paper_kinds())
    sub.add_parser(ALL, parents=[common], help=f"every experiment of the paper ({paper})",
                   description=f"every experiment of the paper: {paper} (with --quick: in "
                               "minutes)")
    return p


def build_experiments(args):
    kinds = registry.paper_kinds() if args.figure == ALL else [registry.get(args.figure)]
    built = []
    for kind in kinds:
        options = {name: getattr(args, name) for name in kind.options}
        built += kind.build(getattr(args, "domain", None), quick=args.quick, trials=args.trials,
                            updates=args.updates, trajectories=args.trajectories,
                            models=args.models, **options)
    return built


class _Terminated(BaseException):
    """SIGTERM (a scheduler's stop, kill): the sweep stops as on an interrupt."""


@contextlib.contextmanager
def _handling(signum, handler):
    """`handler` for signal `signum` in the block, the previous disposition after it; nothing
    outside the main thread (where Python runs no handlers and signal.signal raises)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signum, handler)
    try:
        yield
    finally:
        signal.signal(signum, previous)


def _terminate_as_interrupt():
    """SIGTERM raises _Terminated in the block, so that the sweep stops its runs and the pool
    closes its queues as on SIGINT (killed outright, the driver left the workers running and
    the resource tracker reporting "leaked semaphore objects")."""
    def stop(signum, frame):
        raise _Terminated()
    return _handling(signal.SIGTERM, stop)


@contextlib.contextmanager
def _stop_on_usr1(prog):
    """A threading.Event that SIGUSR1 sets in the block (a request to end the session once the
    runs in flight have finished); the signal's previous disposition after it."""
    stop = threading.Event()

    def request(signum, frame):
        if stop.is_set():
            return
        stop.set()
        # os.write: a print here may re-enter the write it interrupted; and no error of
        # stderr's may reach the sweep the handler interrupted
        with contextlib.suppress(Exception):
            os.write(sys.stderr.fileno(),
                     f"{prog}: SIGUSR1: the runs in flight finish, no more start\n".encode())
    with _handling(sweeps.STOP_SIGNAL, request):
        yield stop


def _warning_line(prog):
    def show(message, category, filename, lineno, file=None, line=None):
        print(f"{prog}: warning: {message}", file=sys.stderr if file is None else file)
    return show


def main(argv=None):
    p = parser()
    args = p.parse_args(argv)
    if args.results is None:
        args.results = QUICK_RESULTS if args.quick else RESULTS
    # from the backend's start to the tables' commit: a stop request never kills the driver
    with _stop_on_usr1(p.prog) as stop:
        return _reproduce(p, args, stop)


def _reproduce(p, args, stop):
    try:
        built = build_experiments(args)
    except checks.SettingError as error:
        p.error(f"argument --{error.name}: expected {error.expected}, got {error.value!r}")
    failed = False
    if not args.aggregate_only:
        points = points_of(built)
        try:
            backend = sweeps.make_backend(args.workers, args.ray)
        except sweeps.SweepError as error:
            p.error(f"argument --ray: {error}" if args.ray else str(error))
        try:
            with warnings.catch_warnings(), _terminate_as_interrupt():
                warnings.simplefilter("always", sweeps.SweepWarning)
                warnings.showwarning = _warning_line(p.prog)
                report = sweeps.run_sweep(points, args.results, args.work, backend,
                                          commit_runs=args.commit, progress=not args.no_progress,
                                          stop=stop)
        except (sweeps.BackendError, sweeps.StoreError) as error:  # mid-sweep: runs are kept
            p.exit(1, f"{p.prog}: error: {error}\n")
        except (sweeps.SweepError, checks.SettingError) as error:
            backend.close()
            p.error(str(error))
        except (KeyboardInterrupt, _Terminated) as stop:
            p.exit(143 if isinstance(stop, _Terminated) else 130,
                   f"{p.prog}: {'terminated' if isinstance(stop, _Terminated) else 'interrupted'}"
                   f"; finished runs are kept in {args.results} and the same command resumes "
                   "the others\n")
        for line in report.lines():
            print(line)
        failed = bool(report.failed)
    for experiment in built:
        kind = experiment.kind
        try:
            # the tables cover the experiment's every finished run, not only this grid's part
            covered = kind.covering(experiment)
            written = kind.summarise(covered, args.results)
            omitted = kind.left_out(covered, args.results)
            tables = kind.markdown(experiment, args.results) if args.markdown else ""
        except (sweeps.SweepError, ValueError, OSError) as error:
            p.exit(1, f"{p.prog}: error: {experiment.name}: {error}\n")
        for key, why in omitted:
            print(f"{experiment.name}: left out {key}: {why}")
        if written and args.commit:  # the tables and the session log's final record too
            log = pathlib.Path(args.results) / experiment.name / sweeps.SWEEP_LOG
            try:
                changed = sweeps.uncommitted(args.results)
                paths = [f for f in (*written, log) if pathlib.Path(f).resolve() in changed]
                if paths:
                    sweeps.commit(args.results, paths,
                                  f"results: {experiment.name} tables and figure")
            except sweeps.SweepError as error:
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
