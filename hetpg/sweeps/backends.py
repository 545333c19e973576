"""Where a sweep's points run: :class:`InProcess`, :class:`ProcessPool` (forkserver) and
:class:`Ray`, each calling :func:`hetpg.sweeps.points.run_point` and nothing else;
:func:`make_backend` is a command line's choice among them.

A backend has ``capacity`` (points at once), ``description``, ``startup_seconds``,
``submit(point, work, on_update) -> handle``, ``wait(handles, timeout) -> finished handles``,
``result(handle) -> Outcome`` (the task's exception when it failed) and ``close(cancel)``.
On Ray the work directory is the task's node's own (``~`` and ``$VARS`` in the path expand on
that node), so on a cluster whose nodes share no filesystem the files still come back: they
travel in the task's return value.
"""

import concurrent.futures
import concurrent.futures.process
import contextlib
import multiprocessing
import multiprocessing.forkserver
import os
import pathlib
import re
import select
import socket
import tempfile
import threading
import time

from hetpg import runtime
from hetpg.sweeps.points import (BackendError, SweepError, default_workers, run_point,
                                 stop_signal_blocked)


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
    # A pidfd (Linux 5.3+) turns readable the moment the driver exits; a poll of 0.5 s let a
    # short run finish first on a loaded machine. Elsewhere (or if the driver is gone already)
    # the poll remains, at 0.1 s.
    try:
        descriptor = os.pidfd_open(driver)
    except (AttributeError, OSError):
        descriptor = None
    if descriptor is not None:  # poll, not select: a descriptor past FD_SETSIZE works too
        watch = select.poll()
        watch.register(descriptor, select.POLLIN)
        watch.poll()
    while _alive(driver):
        time.sleep(0.1)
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
        # The forkserver and the resource tracker start here with the stop signal blocked; they
        # and the workers forked from them keep the block (CPython resets no signal mask).
        with stop_signal_blocked():
            multiprocessing.forkserver.ensure_running()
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
        now instead: the workers are terminated, and the next sweep resumes their points from
        their work folders.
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

    A driver killed by SIGKILL cannot stop its own instance: its tasks (``ray::run_point``)
    exit within seconds as their raylet dies, but the node's ``ray::DashboardAgent`` and
    ``ray::RuntimeEnvAgent`` stay about a minute, reporting the raylet's death to the GCS
    that died with it before they exit (Ray's own exit path; no public setting shortens it).
    """

    def __init__(self, address=None, workers=None):
        try:
            import ray
        except ImportError:
            raise SweepError("Ray is not installed: pip install 'hetpg[cluster]'") from None
        self.ray = ray
        self.remote = address is not None  # a cluster's nodes expand --work themselves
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
