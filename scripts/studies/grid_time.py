"""Where a training grid's compute goes, from its runs' own timings (docs/notes/refit-speed.md).

Reads ``metrics.csv`` of every run folder under the given folders (a training sweep's results,
``results/fig2-usv``, or its work folder, ``runs/fig2-usv``, where unfinished runs are), groups
the runs by cell (the run name without its trial, ``usv-het-n20``) and prints, per cell, the
seconds a run spends collecting (true episodes, verification included), fitting the model and
differentiating through it (model rollouts), summed over its updates. A run that has not
reached ``--updates`` is scaled up to it from the updates it has (marked ``partial``). The
totals give the grid's compute with and without the fit, and the wall time the parts other
than the fit alone would take on ``--workers`` perfectly packed workers.

    python scripts/studies/grid_time.py results/fig2-point results/fig2-usv runs/fig2-usv
    python scripts/studies/grid_time.py results/fig2-usv --trials 10 --workers 2

A folder's runs that appear twice (finished in results, unfinished in the work folder) count
once, the finished copy first. Timings are the machine's that ran them, other jobs included.
"""

from hetpg import runtime

runtime.configure()  # before numpy is imported: one BLAS thread

import argparse  # noqa: E402
import collections  # noqa: E402
import pathlib  # noqa: E402
import re  # noqa: E402

import numpy as np  # noqa: E402

from hetpg import run_files  # noqa: E402

PARTS = ("collect_time", "fit_time", "gradient_time")
TRIAL = re.compile(r"^(?P<cell>.+)-t(?P<trial>\d+)$")


def parser():
    p = argparse.ArgumentParser(prog="grid_time.py", description=__doc__.split("\n\n")[0])
    p.add_argument("folders", nargs="+", type=pathlib.Path,
                   help="folders holding run folders (each with metrics.csv)")
    p.add_argument("--updates", type=int, default=200, help="U of a finished run (default 200)")
    p.add_argument("--trials", type=int, default=10,
                   help="trials per cell of the whole grid, for the totals (default 10)")
    p.add_argument("--workers", type=int, default=2, help="workers of the wall-time bound")
    return p


def run_seconds(folder, updates):
    """(collect, fit, gradient) seconds of the run in `folder` over `updates` updates, and
    whether they were scaled up from fewer."""
    metrics = run_files.read_metrics(folder)
    done = len(metrics["update"]) - 1  # row 0 is the initial policy's evaluation
    if done < 1:
        return None
    sums = np.array([np.nansum(metrics[c][1:updates + 1]) if c in metrics else np.nan
                     for c in PARTS])
    used = min(done, updates)
    return sums * updates / used, used < updates


def cells(folders, updates):
    """cell -> list of ((collect, fit, gradient), partial), one entry per distinct run."""
    seen, out = set(), collections.defaultdict(list)
    for folder in folders:
        if not folder.is_dir():
            raise SystemExit(f"grid_time.py: error: {folder} is not a folder")
        for run in sorted(p for p in folder.iterdir() if (p / run_files.METRICS).is_file()):
            match = TRIAL.match(run.name)
            if match is None or run.name in seen:
                continue
            timing = run_seconds(run, updates)
            if timing is not None:
                seen.add(run.name)
                out[match["cell"]].append(timing)
    return out


def main(argv=None):
    args = parser().parse_args(argv)
    table = cells(args.folders, args.updates)
    print("| cell | runs (partial) | collect s / run | fit s / run | gradient s / run | fit share |")
    print("| --- | --- | --- | --- | --- | --- |")
    other = fit = 0.0
    for cell, timings in sorted(table.items()):
        parts = np.mean([t for t, _ in timings], axis=0)
        partial = sum(p for _, p in timings)
        print(f"| {cell} | {len(timings)} ({partial}) | {parts[0]:.0f} | {parts[1]:.0f} | "
              f"{parts[2]:.0f} | {parts[1] / parts.sum():.0%} |")
        other += args.trials * (parts[0] + parts[2])
        fit += args.trials * parts[1]
    print(f"\n{len(table)} cells of {args.trials} trials: {fit + other:.0f} core-seconds, of "
          f"which the fit {fit:.0f} ({fit / (fit + other):.0%}); without the fit "
          f"{other:.0f} core-seconds, {other / args.workers / 3600:.2f} h of wall time on "
          f"{args.workers} perfectly packed workers")


if __name__ == "__main__":
    main()
