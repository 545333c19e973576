"""The learner's chain of heteroscedastic refits, replayed on a run's own transition logs.

Measures what docs/notes/refit-speed.md tabulates: for each run and each ``--search``, the
fits of updates 1..U exactly as ``hetpg.pg.Trainer`` makes them (the run's settings, its kept
data, a cold fit on update 1 and warm fits from the previous model after), with per fit the
seconds, the seconds in LAPACK units (dpotrf+dpotrs+dpotri of the same n, measured before each
fit in this process, as scripts/bench.py does, so that machines and loads compare), the EM
iterations per output and the evidence per point per output. Then the warm fits' means per
search, and the evidence of each search minus the first's, per output and fit.

    hetpg-train --domain usv --trajectories 10 --updates 5 --seed 0 --out runs/usv10
    python scripts/studies/refit_chain.py runs/usv10 --search carried full [--json out.json]

With the run's own search and max_iter, each fit's EM iterations must equal the run's
metrics.csv (the "run" column): the replay is then the learner's own chain. Evaluation counts
per output are scripts/bench.py's (``--only update``).
"""

from hetpg import runtime

runtime.configure()  # before numpy and mujoco are imported: one BLAS thread, EGL

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from hetpg import runs  # noqa: E402
from hetpg.pg import Trainer, update_seeds  # noqa: E402


def parser():
    p = argparse.ArgumentParser(prog="refit_chain.py", description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=pathlib.Path, metavar="RUN",
                   help="hetpg run directories of the het model (hetpg-train --out)")
    p.add_argument("--updates", type=int, default=5,
                   help="replay updates 1..UPDATES (default 5; at most the run's)")
    p.add_argument("--search", nargs="+", default=None, choices=("carried", "full"),
                   help="the searches to replay (default: the run's own)")
    p.add_argument("--max-iter", type=int, default=None,
                   help="EM iterations per fit (default: the run's own)")
    p.add_argument("--json", type=pathlib.Path, default=None,
                   help="also write every fit's record to this file")
    return p


def lapack_unit(n, repeats=9):
    """Median seconds of dpotrf + dpotrs + dpotri of an n x n kernel matrix: about one exact
    evidence-and-gradient evaluation (scripts/bench.py's unit)."""
    from scipy.linalg import lapack

    rng = np.random.default_rng(0)
    A = rng.standard_normal((n, 6))
    K = np.exp(-0.5 * ((A[:, None, :] - A[None, :, :]) ** 2).sum(-1)) + 1e-2 * np.eye(n)
    y = rng.standard_normal(n)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        L, _ = lapack.dpotrf(K, lower=1, clean=1)
        lapack.dpotrs(L, y, lower=1)
        lapack.dpotri(L, lower=1)
        times.append(time.perf_counter() - start)
    return float(np.median(times))




def replay(run, search, max_iter, updates):
    """One record (dict) per fit of `run`'s updates 1..`updates` under `search`."""
    config = runs.read_config(run)
    if config.model != "het":
        raise SystemExit(f"refit_chain.py: {run} is a {config.model!r} run; the study refits het")
    overrides = {"search": search} if search else {}
    if max_iter is not None:
        overrides["max_iter"] = max_iter
    trainer = Trainer(dataclasses.replace(config, **overrides))
    own = all(getattr(trainer.config, k) == getattr(config.resolved(), k) for k in overrides)
    logged = runs.read_metrics(run)["em_iterations"]
    records = []
    for update in range(min(updates, trainer.config.updates)):
        new = runs.read_transitions(run, update + 1)
        trainer.data = trainer.data.concatenate(new) if trainer.config.accumulate else new
        n = len(trainer.data)
        unit = lapack_unit(n)
        start = time.perf_counter()
        model = trainer.fit(trainer.data, update_seeds(trainer.config.seed, update).model)
        seconds = time.perf_counter() - start
        warm = trainer.model is not None
        trainer.model = model
        lml = np.atleast_1d(model.log_marginal_likelihood()) / n
        records.append(dict(
            run=str(run), search=trainer.config.search, update=update + 1, warm=warm, n=n,
            seconds=seconds, units=seconds / unit, em_iterations=int(model.n_iter_),
            iterations=model.n_iter_per_output_.tolist(), lml_per_point=lml.tolist(),
            run_em_iterations=int(logged[update + 1]) if own else None))
    return records


def main(argv=None):
    args = parser().parse_args(argv)
    records = []
    print(f"{'run':>14} {'search':>7} {'upd':>3} {'n':>5} {'s':>7} {'units':>6} "
          f"{'EM it per output':>18} {'run':>4}  evidence per point per output")
    for run in args.runs:
        for search in args.search or [None]:
            for r in replay(run, search, args.max_iter, args.updates):
                records.append(r)
                check = "" if r["run_em_iterations"] is None else (
                    "ok" if r["run_em_iterations"] == r["em_iterations"] else "DIFF")
                print(f"{run.name:>14} {r['search']:>7} {r['update']:>3} {r['n']:>5} "
                      f"{r['seconds']:7.2f} {r['units']:6.0f} {str(r['iterations']):>18} "
                      f"{check:>4}  " + " ".join(f"{v:9.4f}" for v in r["lml_per_point"]),
                      flush=True)
    print("\nwarm fits, mean: seconds, LAPACK units, EM iterations (sum over outputs), "
          "evidence per point (sum over outputs)")
    for run in args.runs:
        searches = list(dict.fromkeys(r["search"] for r in records if r["run"] == str(run)))
        chains = {s: [r for r in records if r["run"] == str(run) and r["search"] == s]
                  for s in searches}
        for search, chain in chains.items():
            warm = [r for r in chain if r["warm"]] or chain
            print(f"  {run.name} {search}: {np.mean([r['seconds'] for r in warm]):.2f} s, "
                  f"{np.mean([r['units'] for r in warm]):.0f} u, "
                  f"{np.mean([sum(r['iterations']) for r in warm]):.1f} it, "
                  f"{np.mean([sum(r['lml_per_point']) for r in warm]):.4f}")
        first = searches[0]
        for search in searches[1:]:
            differences = np.concatenate([
                np.subtract(b["lml_per_point"], a["lml_per_point"])
                for a, b in zip(chains[first], chains[search])])
            print(f"  {run.name} {search} - {first}, per output and fit: mean "
                  f"{differences.mean():+.4f}, min {differences.min():+.4f}, worse than 1e-3: "
                  f"{int((differences < -1e-3).sum())} of {differences.size}")
    if args.json:
        args.json.write_text(json.dumps(records, indent=1))


if __name__ == "__main__":
    main()
