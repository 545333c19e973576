"""The results store: one folder per finished point, replaced whole, and the records beside it.

    <results>/<experiment>/<name>/          a finished point's small files and RUN_INFO
                                            (seconds, machine, backend)
    <results>/<experiment>/sweep.json       one record per driver session: wall time, backend,
                                            machine, points finished, per-point overhead

A results folder is replaced atomically (built under a hidden ``.NAME.partial.*`` name, then
renamed), so it is either absent or complete.
"""

import contextlib
import datetime
import json
import os
import pathlib
import shutil
import tempfile
import time

from hetpg.files import current_umask, write_atomic, write_json
from hetpg.sweeps.points import SweepError, machine

SWEEP_LOG = "sweep.json"
RUN_INFO = "sweep-run.json"
_PARTIAL = ".partial."  # temporary results folders; *.partial.* is git-ignored


def results_folder(results, point):
    return pathlib.Path(results) / point.experiment / point.name


def write_results(folder, files):
    """Replaces `folder` by one holding `files` ({name: bytes}), atomically: readers see the old
    folder, no folder, or the new one complete, never a part."""
    folder = pathlib.Path(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    incoming = pathlib.Path(tempfile.mkdtemp(dir=folder.parent,
                                             prefix=f".{folder.name}{_PARTIAL}"))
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


def remove_partial(results, experiments):
    """Removes the partial folders a killed driver left under results/<experiment>/."""
    for experiment in experiments:
        for stale in (pathlib.Path(results) / experiment).glob(f".*{_PARTIAL}*"):
            shutil.rmtree(stale, ignore_errors=True)


def run_info(outcome, backend):
    """RUN_INFO's bytes for `outcome` (a :class:`hetpg.sweeps.points.Outcome`) run on
    `backend`."""
    info = dict(seconds=round(outcome.seconds, 3), machine=outcome.machine,
                backend=backend.description,
                finished=datetime.datetime.now(datetime.timezone.utc).isoformat(
                    timespec="seconds"))
    return (json.dumps(info, indent=2, sort_keys=True) + "\n").encode()


def read_run_info(folder):
    """RUN_INFO of a results folder as a dict ({} when absent)."""
    path = pathlib.Path(folder) / RUN_INFO
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except (ValueError, OSError) as error:
        raise SweepError(f"{path}: not a sweep run record ({error})") from error


class SessionLog:
    """results/<experiment>/sweep.json: this driver session's record, rewritten as points finish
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
