"""Sweeps: grids of independent runs, run to completion on a local process pool or on Ray.

A sweep is a list of :class:`Point` s; each is one independent job (a training run of
``hetpg.runs``, or a model test) named deterministically from its grid point
(``usv-het-n10-t3``: domain, model, N, trial; trial t has seed t). :func:`run_point` runs one
point to completion (creating or resuming its work directory) and returns its small files as
bytes; every backend calls it and nothing else, and the driver alone writes results:

    <work>/<experiment>/<run>/           the run directory (checkpoints, transitions; git-ignored)
    <results>/<experiment>/<run>/        a finished point's small files (config.json,
                                         metrics.csv, policies.npz, policy.npz, or a model
                                         test's model-error.json) and sweep-run.json (seconds,
                                         machine, backend)
    <results>/<experiment>/sweep.json    one record per driver session: wall time, backend,
                                         machine, runs finished, per-run overhead

A point's task is a class with ``check(settings)``, ``cost(settings)`` (relative run time: the
longest run first), ``run(point, work_folder, on_update) -> {file: bytes}``, ``finished(point,
results_folder)`` and ``summary(results_folder)`` (a commit message's line): :class:`TrainTask`,
``hetpg.experiments.ModelErrorTask`` (Fig. 3a) and :class:`ProbeTask` (overhead measurements).

Backends (:class:`InProcess`, :class:`ProcessPool`, :class:`Ray`) differ only in where
``run_point`` executes. On Ray the work directory is the task's node's own (``~`` and
``$VARS`` in the path expand on that node), so on a cluster whose nodes share no filesystem the
files still come back: they travel in the task's return value.

Finished and resumed: a point is finished when its results folder says so (a training run:
config.json agrees with the point and metrics.csv has U + 1 rows); a restarted sweep skips
finished points and resumes the others from their work directories. A results folder is
replaced atomically (built under a hidden ``.NAME.partial.*`` name, then renamed), so it is
either absent or complete. With ``commit``, the driver commits each finished folder (and the
experiment's sweep.json) to git as it arrives: one small commit per run.
"""

import concurrent.futures
import concurrent.futures.process
import contextlib
import dataclasses
import datetime
import json
import multiprocessing
import os
import pathlib
import platform
import re
import shutil
import socket
import statistics
import subprocess
import tempfile
import threading
import time

from tqdm import tqdm

from hetpg import checks, runs, runtime
from hetpg.files import current_umask, write_atomic, write_json
from hetpg.pg import Config

SWEEP_LOG = "sweep.json"
RUN_INFO = "sweep-run.json"
_PARTIAL = ".partial."  # temporary results folders; *.partial.* is git-ignored


class SweepError(ValueError):
    """A sweep that cannot start or continue as asked; the message names the path or point."""


class BackendError(SweepError):
    """The backend itself failed mid-sweep (a pool whose worker died, a lost cluster)."""


def run_name(domain, model, trajectories, trial):
    """The run's name of a grid point: ``usv-het-n10-t3``."""
    return f"{domain}-{model}-n{trajectories}-t{trial}"


@dataclasses.dataclass
class Point:
    """One job of a sweep.

    experiment: results/<experiment>/ and work/<experiment>/; name: the run's folder there;
    task: the class that runs and judges it (:class:`TrainTask` or one with its interface);
    settings: JSON values for the task (a training run: ``hetpg.pg.Config`` fields).
    """

    experiment: str
    name: str
    task: type
    settings: dict

    @property
    def key(self):
        return f"{self.experiment}/{self.name}"


def grid(experiment, domains, models, trajectories, trials, task=None, **fixed):
    """Points of domain x model x N x trial (trial t: seed t), each with the `fixed` settings."""
    task = TrainTask if task is None else task
    return [Point(experiment, run_name(d, m, n, t), task,
                  dict(fixed, domain=d, model=m, trajectories=n, seed=t))
            for d in domains for m in models for n in trajectories for t in range(trials)]


# -- tasks ---------------------------------------------------------------------------------------


class TrainTask:
    """A training run (hetpg.runs) of ``Config(**settings)`` to its U updates."""

    FILES = (runs.CONFIG, runs.METRICS, runs.POLICIES, runs.POLICY)

    @staticmethod
    def config(settings):
        unknown = sorted(set(settings) - {f.name for f in dataclasses.fields(Config)})
        if unknown:
            raise checks.SettingError(unknown[0], "a hetpg.pg.Config setting",
                                      settings[unknown[0]])
        return Config(**settings).resolved()

    @classmethod
    def check(cls, settings):
        """Raises hetpg.checks.SettingError naming a bad setting."""
        cls.config(settings)

    @classmethod
    def cost(cls, settings):
        """Relative run time, for running the longest first (a fit grows faster than its data)."""
        c = cls.config(settings)
        return c.updates * (c.trajectories * c.horizon) ** 2 * (3.0 if c.model == "het" else 1.0)

    @classmethod
    def run(cls, point, folder, on_update=None):
        """Creates or resumes the run in `folder` and trains it to U updates; its small files.

        on_update(done, total): called after every update (the in-process backend's progress).
        """
        config = cls.config(point.settings)
        if runs.is_run(folder):
            runs.wait_for_writer(folder)
            run = runs.Run.resume(folder, dataclasses.asdict(config))
        else:
            run = runs.Run.create(folder, config)
        with run:
            while not run.done:
                run.step()
                if on_update is not None:
                    on_update(run.trainer.update, run.trainer.config.updates)
        return {name: (folder / name).read_bytes() for name in cls.FILES}

    @classmethod
    def finished(cls, point, folder):
        """True when `folder` (results) holds this run with at least U updates; SweepError when
        it holds a run of other settings."""
        if not runs.is_run(folder):
            return False
        config = cls.config(point.settings)
        try:
            written = runs.read_config(folder).resolved()
        except (runs.RunDirectoryError, ValueError) as error:
            raise SweepError(f"{folder}: {error}") from error
        differing = [f.name for f in dataclasses.fields(Config) if f.name != "updates"
                     and getattr(written, f.name) != getattr(config, f.name)]
        if differing:
            name = differing[0]
            raise SweepError(
                f"{folder / runs.CONFIG}: {name} is {getattr(written, name)!r} but the sweep "
                f"asks {getattr(config, name)!r}: the folder holds another sweep's run; remove "
                "it or choose another results directory")
        try:
            rows = len(runs.read_metrics(folder)["update"])
        except runs.RunDirectoryError:
            return False  # damaged: the run is redone (resumed) and the folder replaced
        return rows >= config.updates + 1 and all((folder / f).is_file() for f in cls.FILES)

    @staticmethod
    def summary(folder):
        """One line for a commit message: the final true return."""
        metrics = runs.read_metrics(folder)
        return (f"final true return {metrics['true_return'][-1]:.1f} after "
                f"{len(metrics['update']) - 1} updates")


class ProbeTask:
    """A stand-in run for measuring a backend's per-run overhead (scripts/bench.py): sleeps
    ``seconds`` and sends back ``size`` bytes (a 200-update run's small files are ~100 kB).
    Never finished, so every sweep runs it again."""

    FILE = "probe.bin"

    @staticmethod
    def check(settings):
        checks.non_negative_float("seconds", settings["seconds"])
        checks.non_negative_int("size", settings["size"])

    @staticmethod
    def cost(settings):
        return settings["seconds"]

    @classmethod
    def run(cls, point, folder, on_update=None):
        time.sleep(point.settings["seconds"])
        return {cls.FILE: os.urandom(point.settings["size"])}

    @staticmethod
    def finished(point, folder):
        return False

    @staticmethod
    def summary(folder):
        return "probe"


# -- one point, wherever it runs -----------------------------------------------------------------


@dataclasses.dataclass
class Outcome:
    """What a finished point sends back: its small files, the seconds it took where it ran and
    that machine."""

    key: str
    files: dict
    seconds: float
    machine: str


def work_path(work):
    """The work root as the machine running a task sees it (~ and $VARS expanded there)."""
    return pathlib.Path(os.path.expandvars(os.path.expanduser(str(work))))


def run_point(point, work, on_update=None):
    """Runs `point` to completion under the work root `work`; its :class:`Outcome`."""
    start = time.perf_counter()
    folder = work_path(work) / point.experiment / point.name
    files = point.task.run(point, folder, on_update)
    return Outcome(point.key, files, time.perf_counter() - start, machine())


def machine():
    """The machine in one line: CPU model, usable cores, OS."""
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return f"{model}, {default_workers()} cores, {platform.system()} {platform.machine()}"


def default_workers():
    """The cores this process may use."""
    with contextlib.suppress(AttributeError):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


# -- backends ------------------------------------------------------------------------------------


class InProcess:
    """Runs points one after another in the driver process (--workers 1)."""

    def __init__(self):
        self.capacity = 1
        self.description = "in-process"
        self.startup_seconds = 0.0

    def submit(self, point, work, on_update=None):
        future = concurrent.futures.Future()
        try:
            future.set_result(run_point(point, work, on_update))
        except Exception as error:  # reported by the driver with the point's name
            future.set_exception(error)
        return future

    def wait(self, handles, timeout):
        return [h for h in handles if h.done()]

    def result(self, handle):
        return handle.result()

    def close(self, cancel=False):
        pass


def _alive(pid):
    """Whether process `pid` runs (a zombie, killed but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    with contextlib.suppress(OSError, IndexError):
        stat = pathlib.Path(f"/proc/{pid}/stat").read_text()
        return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    return True


def _exit_with_driver(driver):
    # Not the parent: that is the forkserver, which lives as long as its workers do. A driver
    # killed by SIGKILL thus leaves no worker finishing (and locking) a run nobody collects.
    while _alive(driver):
        time.sleep(0.5)
    os._exit(1)


def _worker_start(driver):
    threading.Thread(target=_exit_with_driver, args=(driver,), daemon=True).start()


class ProcessPool:
    """A local pool of `workers` processes (forkserver).

    Nothing is preloaded into the forkserver: it starts as ``python -c``, whose sys.path begins
    with the working directory, and from a checkout with a non-editable install that would
    import the source folders (without the built plugin library) instead of the installed
    package. Each worker imports hetpg after it has taken the driver's sys.path.
    """

    def __init__(self, workers):
        start = time.perf_counter()
        context = multiprocessing.get_context("forkserver")
        self.executor = concurrent.futures.ProcessPoolExecutor(
            workers, mp_context=context, initializer=_worker_start, initargs=(os.getpid(),))
        self.capacity = workers
        self.description = f"local pool of {workers} workers"
        self.startup_seconds = time.perf_counter() - start

    def submit(self, point, work, on_update=None):
        try:
            return self.executor.submit(run_point, point, work)
        except concurrent.futures.process.BrokenProcessPool as error:
            raise BackendError(f"the local pool broke: a worker process died ({error}); the "
                               "same command resumes the unfinished runs") from None

    def wait(self, handles, timeout):
        done, _ = concurrent.futures.wait(handles, timeout=timeout,
                                          return_when=concurrent.futures.FIRST_COMPLETED)
        return list(done)

    def result(self, handle):
        return handle.result()

    def close(self, cancel=False):
        """Waits for the running runs; `cancel` (an interrupted or failed sweep) stops them
        now instead: the workers are terminated, and their runs resume from their checkpoints.
        Without that, an interrupt delivered to the driver alone (``kill -INT``, a scheduler's
        stop) would wait at exit for every running run to finish."""
        if not cancel:
            self.executor.shutdown(wait=True)
            return
        # ProcessPoolExecutor has no public way to stop running work before Python 3.14
        # (terminate_workers); its process table is the documented-by-source way.
        workers = list((getattr(self.executor, "_processes", None) or {}).values())
        self.executor.shutdown(wait=False, cancel_futures=True)
        for worker in workers:
            worker.terminate()
        for worker in workers:
            worker.join(timeout=30)


@contextlib.contextmanager
def _working_directory(path):
    """Runs the block with `path` as the working directory (contextlib.chdir of Python 3.11)."""
    before = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(before)


_RAY_ADDRESS = re.compile(r"^(ray://)?(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):(\d{1,5})$")


def ray_endpoint(address):
    """(host, port) of a Ray address "HOST:PORT" or "ray://HOST:PORT"; None for "auto" (the
    cluster this machine runs). ValueError for anything else."""
    if address == "auto":
        return None
    match = _RAY_ADDRESS.match(address)
    if not match or not 0 < int(match.group(3)) < 65536:
        raise ValueError(f"expected 'auto', HOST:PORT or ray://HOST:PORT (port 1-65535), got "
                         f"{address!r}")
    return match.group(2).strip("[]"), int(match.group(3))


def _reachable(address, timeout=5.0):
    """SweepError unless the address's port accepts a connection: ray.init itself waits minutes
    for an address where nothing listens."""
    endpoint = ray_endpoint(address)
    if endpoint is None:
        return
    try:
        socket.create_connection(endpoint, timeout=timeout).close()
    except OSError as error:
        raise SweepError(f"cannot reach the Ray cluster at {address}: "
                         f"{error.strerror or error}") from None


class Ray:
    """Ray tasks of one CPU each: a new local instance (address None, `workers` CPUs) or an
    existing cluster (address "auto", "HOST:PORT" or "ray://HOST:PORT"). An instance this
    process already joined (``ray.is_initialized()``) is used as it is and left running.

    workers: tasks in flight (default: the cluster's CPUs).
    """

    def __init__(self, address=None, workers=None):
        try:
            import ray
        except ImportError:
            raise SweepError("Ray is not installed: pip install 'hetpg[cluster]'") from None
        self.ray = ray
        start = time.perf_counter()
        self.owned = not ray.is_initialized()
        # The process defaults of hetpg.runtime, for workers not started by our entry point: for
        # the whole job when we start it (a task-level runtime_env costs ~7 ms more per task),
        # per task in an instance the caller joined. Not MUJOCO_GL: the driver's display says
        # nothing of a node's, and runs do not render.
        env = {k: v for k, v in runtime.configure({}).items() if k != "MUJOCO_GL"}
        if self.owned:
            options = dict(log_to_driver=False, logging_level="WARNING",
                           runtime_env={"env_vars": env})
            # Ray puts the driver's working directory on every worker's sys.path: from a
            # checkout with a non-editable install, that would shadow the installed package.
            with _working_directory(tempfile.gettempdir()):
                # "local": a new instance; ray.init() alone joins one already running on this
                # machine (the last started, or $RAY_ADDRESS's) and then rejects num_cpus.
                if address is None:
                    ray.init(address="local", num_cpus=workers or default_workers(),
                             include_dashboard=False, **options)
                else:
                    _reachable(address)
                    try:
                        ray.init(address=address, **options)
                    except (ConnectionError, RuntimeError, ValueError) as error:
                        raise SweepError(f"cannot connect to the Ray cluster at {address}: "
                                         f"{error}") from error
        cpus = int(ray.cluster_resources().get("CPU", 0))
        if cpus < 1:
            self.close()
            raise SweepError(f"the Ray cluster{' at ' + address if address else ''} has no CPUs")
        self.capacity = workers or cpus
        self.task = ray.remote(num_cpus=1)(run_point)
        if not self.owned:
            self.task = self.task.options(runtime_env={"env_vars": env})
        where = "a local Ray instance" if address is None else f"the Ray cluster at {address}"
        self.description = f"{where} ({cpus} CPUs, {self.capacity} tasks at once)"
        self.startup_seconds = time.perf_counter() - start

    def submit(self, point, work, on_update=None):
        return self.task.remote(point, str(work))

    def wait(self, handles, timeout):
        done, _ = self.ray.wait(list(handles), num_returns=1, timeout=timeout)
        return done

    def result(self, handle):
        try:
            return self.ray.get(handle)
        except self.ray.exceptions.RayTaskError as error:
            cause = getattr(error, "cause", None)
            raise (cause if isinstance(cause, Exception) else error) from None

    def close(self, cancel=False):
        if self.owned and self.ray.is_initialized():
            self.ray.shutdown()


def make_backend(workers=None, ray=None):
    """The backend of a command line: `ray` None (local pool of `workers`, default the cores;
    1: in-process), "local" (a local Ray instance) or a cluster address."""
    if ray is not None:
        return Ray(None if ray == "local" else ray, workers)
    workers = default_workers() if workers is None else workers
    return InProcess() if workers == 1 else ProcessPool(workers)


# -- results -------------------------------------------------------------------------------------


def results_folder(results, point):
    return pathlib.Path(results) / point.experiment / point.name


def write_results(folder, files):
    """Replaces `folder` by one holding `files` ({name: bytes}), atomically: readers see the old
    folder, no folder, or the new one complete, never a part."""
    folder = pathlib.Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    incoming = pathlib.Path(tempfile.mkdtemp(dir=folder.parent, prefix=f".{folder.name}{_PARTIAL}"))
    old = None
    try:
        os.chmod(incoming, 0o777 & ~current_umask())
        for name, data in files.items():
            write_atomic(incoming / name, lambda f, data=data: f.write(data))
        if folder.exists():
            old = pathlib.Path(tempfile.mkdtemp(dir=folder.parent,
                                                prefix=f".{folder.name}{_PARTIAL}old."))
            os.rename(folder, old / "run")
        os.rename(incoming, folder)
    except BaseException:
        shutil.rmtree(incoming, ignore_errors=True)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _remove_partial(results, experiments):
    for experiment in experiments:
        for stale in (pathlib.Path(results) / experiment).glob(f".*{_PARTIAL}*"):
            shutil.rmtree(stale, ignore_errors=True)


class _SessionLog:
    """results/<experiment>/sweep.json: this driver session's record, rewritten as runs finish
    (a killed session keeps what it had done)."""

    def __init__(self, results, experiment, backend, started):
        self.path = pathlib.Path(results) / experiment / SWEEP_LOG
        sessions = []
        if self.path.is_file():
            with contextlib.suppress(ValueError, OSError):
                sessions = json.loads(self.path.read_text()).get("sessions", [])
        self.sessions = sessions
        self.record = dict(started=started, backend=backend.description, machine=machine(),
                           startup_seconds=round(backend.startup_seconds, 3), wall_seconds=0.0,
                           finished=0, skipped=0, failed=0, run_seconds=0.0,
                           overhead_seconds=0.0)
        self.t0 = time.perf_counter()

    def update(self, **changes):
        for key, value in changes.items():
            self.record[key] = self.record[key] + value if key in (
                "finished", "failed", "run_seconds", "overhead_seconds") else value
        self.record["wall_seconds"] = round(time.perf_counter() - self.t0, 3)
        for key in ("run_seconds", "overhead_seconds"):
            self.record[key] = round(self.record[key], 3)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        write_json(self.path, {"sessions": self.sessions + [self.record]})


def read_sessions(results, experiment):
    """The session records of results/<experiment>/sweep.json ([] when there is none)."""
    path = pathlib.Path(results) / experiment / SWEEP_LOG
    if not path.is_file():
        return []
    try:
        return json.loads(path.read_text())["sessions"]
    except (ValueError, KeyError, TypeError, OSError) as error:
        raise SweepError(f"{path}: not a sweep log ({error})") from error


# -- git -----------------------------------------------------------------------------------------


def _git(results, *args):
    return subprocess.run(["git", "-C", str(results), *args], capture_output=True, text=True)


def check_committable(results):
    """SweepError unless `results` is inside a git work tree and not ignored there."""
    results = pathlib.Path(results)
    results.mkdir(parents=True, exist_ok=True)
    if _git(results, "rev-parse", "--is-inside-work-tree").returncode != 0:
        raise SweepError(f"--commit: {results} is not inside a git work tree")
    if _git(results, "check-ignore", "-q", str(results.resolve())).returncode == 0:
        raise SweepError(f"--commit: {results} is ignored by git (.gitignore)")


def commit(results, paths, message, attempts=5):
    """git add + git commit of `paths` only (other staged changes stay staged)."""
    paths = [str(pathlib.Path(p).resolve()) for p in paths if pathlib.Path(p).exists()]
    for attempt in range(attempts):
        added = _git(results, "add", "--", *paths)
        done = added.returncode == 0 and _git(
            results, "commit", "-q", "-m", message, "--", *paths)
        if done and done.returncode == 0:
            return
        error = (added if added.returncode else done).stderr.strip()
        if "index.lock" not in error or attempt == attempts - 1:  # another git process: retry
            raise SweepError(f"--commit: git failed for {paths[0]}: {error}")
        time.sleep(0.5 * (attempt + 1))


def _uncommitted(results):
    """Paths under `results` with changes git has not committed."""
    status = _git(results, "status", "--porcelain", "--untracked-files=all", "--", ".")
    top = _git(results, "rev-parse", "--show-toplevel").stdout.strip()
    return {(pathlib.Path(top) / line[3:].strip('"')).resolve()
            for line in status.stdout.splitlines() if len(line) > 3}


# -- the driver ----------------------------------------------------------------------------------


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
              progress=True):
    """Runs every unfinished point of `points`; a :class:`Report`.

    results, work: the results and work roots (a `work` with ~ or $VARS is expanded where each
    task runs; otherwise it is made absolute here). backend: :func:`make_backend`'s (default:
    in-process). commit_runs: commit each finished results folder to git. A session with
    nothing to run leaves sweep.json as it was.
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
    _remove_partial(results, experiments)
    todo, done = pending_points(points, results)
    if commit_runs:
        check_committable(results)
        changed = _uncommitted(results)
        for point in done:  # finished in a session that did not commit them
            folder = results_folder(results, point).resolve()
            if any(path == folder or folder in path.parents for path in changed):
                _commit_point(results, point)
    todo.sort(key=lambda p: -p.task.cost(p.settings))
    backend = InProcess() if backend is None else backend
    started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    logs = {e: _SessionLog(results, e, backend, started)  # the experiments with work to do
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
    try:
        while queue or running:
            while queue and len(running) < backend.capacity:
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
                    RUN_INFO: _run_info(outcome, backend)})
                overhead = max(time.perf_counter() - submitted - outcome.seconds, 0.0)
                report.finished.append(point.key)
                report.run_seconds.append(outcome.seconds)
                report.overhead_seconds.append(overhead)
                logs[point.experiment].update(finished=1, run_seconds=outcome.seconds,
                                              overhead_seconds=overhead)
                if commit_runs:
                    _commit_point(results, point)
                bar.update(1)
            if running:  # the in-process backend's runs report through on_update instead
                slowest, since = min(running.values(), key=lambda item: item[1])
                bar.set_postfix_str(f"slowest {slowest.name} "
                                    f"{time.perf_counter() - since:.0f}s", refresh=True)
    except BaseException:
        backend.close(cancel=True)
        raise
    finally:
        bar.close()
        report.wall_seconds = time.perf_counter() - t0
        for log in logs.values():
            log.update()
    backend.close()
    return report


def _bar_updater(bar, point, submitted):
    def on_update(done, total):
        bar.set_postfix_str(f"slowest {point.name} {time.perf_counter() - submitted:.0f}s "
                            f"(update {done}/{total})", refresh=True)
    return on_update


def _run_info(outcome, backend):
    info = dict(seconds=round(outcome.seconds, 3), machine=outcome.machine,
                backend=backend.description,
                finished=datetime.datetime.now(datetime.timezone.utc).isoformat(
                    timespec="seconds"))
    return (json.dumps(info, indent=2, sort_keys=True) + "\n").encode()


def _commit_point(results, point):
    folder = results_folder(results, point)
    summary = point.task.summary(folder)
    commit(results, [folder, pathlib.Path(results) / point.experiment / SWEEP_LOG],
           f"results: {point.key}: {summary}")


def read_run_info(folder):
    """sweep-run.json of a results folder as a dict ({} when absent)."""
    path = pathlib.Path(folder) / RUN_INFO
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except (ValueError, OSError) as error:
        raise SweepError(f"{path}: not a sweep run record ({error})") from error
