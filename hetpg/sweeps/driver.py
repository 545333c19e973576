"""The driver: :func:`run_sweep` skips a sweep's finished points, runs the others (the longest
first) on a backend, and writes (and commits) each one's results as it arrives; its
:class:`Report`.

A point is finished when its task says its results folder holds it; a restarted sweep skips
those and the task resumes the others from their work directories. A sweep asked to stop
(`stop`) starts no more points and ends when those running have finished, so that a session
can end without a run cut short.
"""

import contextlib
import dataclasses
import datetime
import os
import pathlib
import statistics
import time
import warnings

from tqdm import tqdm

from hetpg.sweeps.backends import InProcess
from hetpg.sweeps.commits import check_committable, commit_point, uncommitted
from hetpg.sweeps.points import SweepError, SweepWarning, work_path
from hetpg.sweeps.store import (RUN_INFO, SessionLog, StoreError, SweepLock, read_sessions,
                                remove_partial, results_folder, run_info, write_results)


@dataclasses.dataclass
class Report:
    """What a sweep did in this session."""

    total: int
    skipped: int
    finished: list  # keys
    failed: dict  # key -> error message
    wall_seconds: float
    startup_seconds: float
    run_seconds: list  # per finished point, where it ran
    overhead_seconds: list  # per finished point: submit-to-written minus run time
    backend: str
    not_started: int = 0  # points left for the next session by a stop request

    def lines(self):
        """The sweep's summary for a terminal."""
        text = [f"{len(self.finished)} of {self.total} runs finished in this session "
                f"({self.skipped} were already finished, {len(self.failed)} failed) in "
                f"{self.wall_seconds:.1f} s on {self.backend}"]
        if self.finished:
            run, over = sum(self.run_seconds), sum(self.overhead_seconds)
            text.append(
                f"per-run overhead (submitted to written, less the run): median "
                f"{1000 * statistics.median(self.overhead_seconds):.0f} ms, mean "
                f"{1000 * over / len(self.finished):.0f} ms (a worker's first run includes "
                f"its start), {100 * over / max(run, 1e-9):.2f} % of the runs' {run:.1f} s; "
                f"backend start-up {self.startup_seconds:.2f} s")
        if self.not_started:
            runs = "run" if self.not_started == 1 else "runs"
            text.append(f"stopped on request: {self.not_started} {runs} not started (the same "
                        "command runs them)")
        text += [f"FAILED {key}: {error}" for key, error in self.failed.items()]
        return text


def pending_points(points, results):
    """(unfinished points, finished points), checking every finished one against its results."""
    todo, done = [], []
    for point in points:
        (done if point.task.finished(point, results_folder(results, point)) else todo).append(
            point)
    return todo, done


def run_sweep(points, results="results", work="runs", backend=None, commit_runs=False,
              progress=True, stop=None):
    """Runs every unfinished point of `points`; a :class:`Report`.

    results, work: the results and work roots (a `work` with ~ or $VARS is expanded where each
    task runs; otherwise it is made absolute here). backend: :func:`make_backend`'s (default:
    in-process). commit_runs: commit each finished results folder to git. A session with
    nothing to run leaves sweep.json as it was. stop: a :class:`threading.Event` (anything
    with ``is_set()``); once it is set no point starts, the running ones finish and are
    written, and the sweep returns with ``Report.not_started`` counting the rest.

    Refused (SweepError) before anything runs: an experiment's results folder that is (or lies
    in, or holds) an experiment's work folder (a finished run's copy would replace the run);
    a $VAR in `work` unset here (unless the backend is a remote cluster, whose nodes expand
    it); another driver on one of the experiments (:class:`hetpg.sweeps.store.SweepLock`);
    a sweep.json that is not a sweep log; with `commit_runs`, a results folder git cannot
    commit (a detached HEAD is a :class:`SweepWarning`).
    """
    keys = [p.key for p in points]
    if len(set(keys)) != len(keys):
        twice = sorted({k for k in keys if keys.count(k) > 1})
        raise SweepError(f"points: duplicate names {twice}")
    for point in points:
        point.task.check(point.settings)
    results = pathlib.Path(results)
    work = str(work)
    if not work.startswith("~") and "$" not in work:
        work = os.path.abspath(work)
    experiments = list(dict.fromkeys(p.experiment for p in points))
    if not getattr(backend, "remote", False):
        check_apart(results, work_path(work), experiments)
    if commit_runs:
        for message in check_committable(results):
            warnings.warn(message, SweepWarning, stacklevel=2)
    backend = InProcess() if backend is None else backend
    with SweepLock(results, experiments):
        for experiment in experiments:
            read_sessions(results, experiment)
        return _run(points, results, work, backend, commit_runs, progress, experiments, stop)


def check_apart(results, work, experiments):
    """SweepError naming both when an experiment's results folder is, lies in or holds an
    experiment's work folder (symbolic links resolved)."""
    for e in experiments:
        kept = pathlib.Path(os.path.realpath(pathlib.Path(results) / e))
        for f in experiments:
            ran = pathlib.Path(os.path.realpath(pathlib.Path(work) / f))
            if kept == ran or kept in ran.parents or ran in kept.parents:
                raise SweepError(f"--results {results} and --work {work} overlap ({kept} and "
                                 f"{ran}): a finished run's results would replace its run "
                                 "directory; choose folders apart")


def _run(points, results, work, backend, commit_runs, progress, experiments, stop):
    remove_partial(results, experiments)
    todo, done = pending_points(points, results)
    if commit_runs:
        changed = uncommitted(results)
        for point in done:  # finished in a session that did not commit them
            folder = results_folder(results, point).resolve()
            if any(path == folder or folder in path.parents for path in changed):
                commit_point(results, point)
    todo.sort(key=lambda p: -p.task.cost(p.settings))
    started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    logs = {e: SessionLog(results, e, backend, started)  # the experiments with work to do
            for e in dict.fromkeys(p.experiment for p in todo)}
    for point in done:
        if point.experiment in logs:
            logs[point.experiment].record["skipped"] += 1
    report = Report(len(points), len(done), [], {}, 0.0, backend.startup_seconds, [], [],
                    backend.description)
    t0 = time.perf_counter()
    bar = tqdm(total=len(points), initial=len(done), unit="run", disable=not progress,
               desc="sweep", dynamic_ncols=True)
    running = {}  # handle -> (point, submitted at)
    queue = list(todo)
    stopping = (lambda: False) if stop is None else stop.is_set
    try:
        while (queue and not stopping()) or running:
            while queue and len(running) < backend.capacity and not stopping():
                point = queue.pop(0)
                submitted = time.perf_counter()
                on_update = _bar_updater(bar, point, submitted) if progress else None
                running[backend.submit(point, work, on_update)] = (point, submitted)
            finished = backend.wait(list(running), timeout=1.0)
            for handle in finished:
                point, submitted = running.pop(handle)
                try:
                    outcome = backend.result(handle)
                except Exception as error:  # a bad run must not stop the others
                    report.failed[point.key] = f"{type(error).__name__}: {error}"
                    logs[point.experiment].update(failed=1)
                    bar.write(f"FAILED {point.key}: {type(error).__name__}: {error}")
                    continue
                folder = results_folder(results, point)
                write_results(folder, {
                    **outcome.files,
                    RUN_INFO: run_info(outcome, backend)})
                overhead = max(time.perf_counter() - submitted - outcome.seconds, 0.0)
                report.finished.append(point.key)
                report.run_seconds.append(outcome.seconds)
                report.overhead_seconds.append(overhead)
                logs[point.experiment].update(finished=1, run_seconds=outcome.seconds,
                                              overhead_seconds=overhead)
                if commit_runs:
                    commit_point(results, point)
                bar.update(1)
            if running:  # the in-process backend's runs report through on_update instead
                slowest, since = min(running.values(), key=lambda item: item[1])
                bar.set_postfix_str(f"slowest {slowest.name} "
                                    f"{time.perf_counter() - since:.0f}s", refresh=True)
    except BaseException:
        backend.close(cancel=True)
        with contextlib.suppress(StoreError):  # the error in flight says more
            _close_logs(bar, report, t0, logs)
        raise
    report.not_started = len(queue)
    for point in queue:  # left by a stop request
        logs[point.experiment].record["not_started"] += 1
    _close_logs(bar, report, t0, logs)
    backend.close()
    return report


def _close_logs(bar, report, t0, logs):
    bar.close()
    report.wall_seconds = time.perf_counter() - t0
    for log in logs.values():
        log.update()


def _bar_updater(bar, point, submitted):
    def on_update(done, total):
        bar.set_postfix_str(f"slowest {point.name} {time.perf_counter() - submitted:.0f}s "
                            f"(update {done}/{total})", refresh=True)
    return on_update
