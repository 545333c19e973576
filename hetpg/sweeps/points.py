"""A sweep's job: :class:`Point`, its task's interface, and :func:`run_point`, which every
backend calls wherever the point runs."""

import contextlib
import dataclasses
import os
import pathlib
import platform
import re
import signal
import time


class SweepError(ValueError):
    """A sweep that cannot start or continue as asked; the message names the path or point."""


class SweepWarning(UserWarning):
    """Something a sweep does as asked but the caller should know (a commit on no branch)."""


class BackendError(SweepError):
    """The backend itself failed mid-sweep (a pool whose worker died, a lost cluster)."""


@dataclasses.dataclass
class Point:
    """One job of a sweep.

    experiment: results/<experiment>/ and work/<experiment>/; name: the job's folder there;
    task: the class that runs and judges it; settings: JSON values for the task.

    A task is a class (importable, or picklable by value for Ray) with
    ``check(settings)`` (raises ``hetpg.checks.SettingError`` naming a bad setting),
    ``cost(settings)`` (relative run time: the longest run first),
    ``run(point, work_folder, on_update) -> {file: bytes}`` (on_update(done, total), when
    given, reports progress in the driver's process), ``finished(point, results_folder)``
    (SweepError when the folder holds a job of other settings) and
    ``summary(results_folder)`` (a commit message's line).
    """

    experiment: str
    name: str
    task: type
    settings: dict

    @property
    def key(self):
        return f"{self.experiment}/{self.name}"


@dataclasses.dataclass
class Outcome:
    """What a finished point sends back: its small files, the seconds it took where it ran and
    that machine."""

    key: str
    files: dict
    seconds: float
    machine: str


_VARIABLE = re.compile(r"\$(\w+|\{[^}]*\})")


def work_path(work):
    """The work root as the machine running a task sees it (~ and $VARS expanded there);
    SweepError naming a variable that is not set there (os.path.expandvars would leave it, and
    the run would go to a folder literally named ``$NOPE``)."""
    work = str(work)
    unset = [m.group(0) for m in _VARIABLE.finditer(work)
             if m.group(1).strip("{}") not in os.environ]
    if unset:
        where = platform.node() or "this machine"
        raise SweepError(f"--work {work}: {unset[0]} is not set on {where}")
    return pathlib.Path(os.path.expandvars(os.path.expanduser(work)))


def run_point(point, work, on_update=None):
    """Runs `point` to completion under the work root `work`; its :class:`Outcome`."""
    start = time.perf_counter()
    folder = work_path(work) / point.experiment / point.name
    files = point.task.run(point, folder, on_update)
    return Outcome(point.key, files, time.perf_counter() - start, machine())


# The signal that asks a driver to end its session once its runs in flight are done
# (hetpg-reproduce); the processes a driver starts must survive it when it is sent to the group.
STOP_SIGNAL = signal.SIGUSR1


@contextlib.contextmanager
def stop_signal_blocked():
    """Blocks STOP_SIGNAL in this thread for the block. Processes started in it inherit the block
    (the pool's helpers, git), so a stop request sent to the whole process group does not kill
    them (its default action); one that arrives meanwhile reaches this process afterwards."""
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {STOP_SIGNAL})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def machine():
    """The machine in one line: CPU model with its family, model and stepping, usable cores, OS.

    The numbers tell apart CPUs that share a model name ("AMD EPYC" covers several
    generations), which can change an optimiser's path."""
    cpuinfo = ""
    with contextlib.suppress(OSError):
        cpuinfo = pathlib.Path("/proc/cpuinfo").read_text()
    name = cpu_model(cpuinfo, default=platform.processor() or platform.machine())
    return f"{name}, {default_workers()} cores, {platform.system()} {platform.machine()}"


def cpu_model(cpuinfo, default="unknown CPU"):
    """The first processor of /proc/cpuinfo text `cpuinfo` as "NAME (family F, model M,
    stepping S)", leaving out the fields it lacks; NAME is `default` without a model name."""
    fields = {}
    for line in cpuinfo.splitlines():
        if not line.strip():
            if fields:
                break
            continue
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    name = fields.get("model name") or default
    ids = [f"{label} {fields[key]}" for key, label in
           (("cpu family", "family"), ("model", "model"), ("stepping", "stepping"))
           if fields.get(key)]
    return f"{name} ({', '.join(ids)})" if ids else name


def default_workers():
    """The cores this process may use."""
    with contextlib.suppress(AttributeError):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1
