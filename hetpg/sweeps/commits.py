"""git for a results store: one small commit per finished point (its folder and its
experiment's sweep.json), never another path's staged changes."""

import pathlib
import subprocess
import time

from hetpg.sweeps.points import SweepError
from hetpg.sweeps.store import SWEEP_LOG, results_folder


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


def uncommitted(results):
    """Paths under `results` with changes git has not committed."""
    status = _git(results, "status", "--porcelain", "--untracked-files=all", "--", ".")
    top = _git(results, "rev-parse", "--show-toplevel").stdout.strip()
    return {(pathlib.Path(top) / line[3:].strip('"')).resolve()
            for line in status.stdout.splitlines() if len(line) > 3}


def commit_point(results, point):
    """Commits finished `point`'s results folder: ``results: <key>: <its task's summary>``."""
    folder = results_folder(results, point)
    summary = point.task.summary(folder)
    commit(results, [folder, pathlib.Path(results) / point.experiment / SWEEP_LOG],
           f"results: {point.key}: {summary}")
