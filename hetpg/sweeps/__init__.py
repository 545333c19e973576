"""A generic sweep engine: independent jobs (:class:`Point` s) run to completion on a local
process pool or on Ray, their small files gathered in a results folder, resumed after a restart.

It knows nothing of what a job does: each point names a task class that runs it and judges its
results (the paper's training runs and model tests: ``hetpg.experiments.tasks``; the
benchmark's probes: ``scripts/bench.py``). The rooms:

    points.py     Point, the task interface, run_point (one point, wherever it runs), machine()
    backends.py   where run_point executes: InProcess, ProcessPool, Ray; make_backend
    store.py      results folders (replaced whole), sweep-run.json, the session log sweep.json,
                  the one-driver lock
    schema.py     the typed checks of the JSON files a sweep reads
    commits.py    git: one commit per finished results folder
    driver.py     run_sweep (skip the finished, run the rest longest first, write, commit); Report

On disk:

    <work>/<experiment>/<name>/          the task's work folder (a run directory; git-ignored)
    <results>/<experiment>/<name>/       a finished point's small files and sweep-run.json
    <results>/<experiment>/sweep.json    one record per driver session
    <results>/<experiment>/.sweep.lock   while a driver sweeps the experiment

The driver alone writes results: a backend returns the files as bytes, so on a cluster whose
nodes share no filesystem they still come back. With ``commit_runs`` the driver commits each
finished folder (and its experiment's sweep.json) to git as it arrives.
"""

from hetpg.sweeps.backends import InProcess, ProcessPool, Ray, make_backend, ray_endpoint
from hetpg.sweeps.commits import check_committable, commit, uncommitted
from hetpg.sweeps.driver import Report, check_apart, pending_points, run_sweep
from hetpg.sweeps.points import (STOP_SIGNAL, BackendError, Outcome, Point, SweepError,
                                 SweepWarning, default_workers, machine, run_point, work_path)
from hetpg.sweeps.store import (RUN_INFO, SWEEP_LOG, StoreError, SweepLock, read_run_info,
                                read_sessions, remove_partial, results_folder, write_results)

__all__ = ["BackendError", "InProcess", "Outcome", "Point", "ProcessPool", "RUN_INFO", "Ray",
           "Report", "STOP_SIGNAL", "SWEEP_LOG", "StoreError", "SweepError", "SweepLock",
           "SweepWarning", "check_apart", "check_committable", "commit", "default_workers",
           "machine", "make_backend", "pending_points", "ray_endpoint", "read_run_info",
           "read_sessions", "remove_partial", "results_folder", "run_point", "run_sweep",
           "uncommitted", "work_path", "write_results"]
