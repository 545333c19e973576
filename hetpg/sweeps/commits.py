"""git for a results store: one small commit per finished point (its folder and its
experiment's sweep.json), never another path's staged changes.

The point's files are added with ``git add -f``: a repository whose .gitignore ignores, say,
``*.npz`` would otherwise get a commit that claims the run and lacks its policy history. Each
commit is then checked to hold every file of the folder.
"""

import pathlib
import subprocess
import time

from hetpg.sweeps.points import SweepError, stop_signal_blocked
from hetpg.sweeps.store import SWEEP_LOG, results_folder


def _git(results, *args):
    with stop_signal_blocked():  # a stop request to the group must not kill git mid-commit
        return subprocess.run(["git", "-C", str(results), *args], capture_output=True,
                              text=True)


def check_committable(results):
    """SweepError unless `results` is inside a git work tree, not ignored there, and git has an
    identity to commit with; the warnings a committing sweep should show (a detached HEAD)."""
    results = pathlib.Path(results)
    try:
        results.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise SweepError(f"--commit: cannot create {results}: {error.strerror or error}") from None
    if _git(results, "rev-parse", "--is-inside-work-tree").returncode != 0:
        raise SweepError(f"--commit: {results} is not inside a git work tree")
    if _git(results, "check-ignore", "-q", str(results.resolve())).returncode == 0:
        raise SweepError(f"--commit: {results} is ignored by git (.gitignore)")
    for who in ("GIT_AUTHOR_IDENT", "GIT_COMMITTER_IDENT"):
        if _git(results, "var", who).returncode != 0:
            raise SweepError("--commit: git has no identity to commit with (set git config "
                             "user.name and user.email)")
    if _git(results, "symbolic-ref", "-q", "HEAD").returncode != 0:
        return [f"--commit: HEAD is detached in {results}: the commits will be on no branch"]
    return []


def commit(results, paths, message, attempts=5):
    """git add -f + git commit of `paths` only (other staged changes stay staged); SweepError
    unless the commit holds every file under them."""
    paths = [pathlib.Path(p).resolve() for p in paths if pathlib.Path(p).exists()]
    names = [str(p) for p in paths]
    for attempt in range(attempts):
        added = _git(results, "add", "-f", "--", *names)
        done = added.returncode == 0 and _git(
            results, "commit", "-q", "-m", message, "--", *names)
        if done and done.returncode == 0:
            _check_committed(results, paths)
            return
        error = (added if added.returncode else done).stderr.strip()
        if "index.lock" not in error or attempt == attempts - 1:  # another git process: retry
            raise SweepError(f"--commit: git failed for {names[0]}: {error}")
        time.sleep(0.5 * (attempt + 1))


def _check_committed(results, paths):
    top = pathlib.Path(_git(results, "rev-parse", "--show-toplevel").stdout.strip()).resolve()
    files = [f for p in paths for f in ([p] if p.is_file() else sorted(p.rglob("*")))
             if f.is_file()]
    tree = _git(results, "ls-tree", "-r", "--full-name", "--name-only", "HEAD", "--",
                *map(str, paths))
    held = set(tree.stdout.splitlines())
    missing = [f for f in files if f.relative_to(top).as_posix() not in held]
    if tree.returncode != 0 or missing:
        raise SweepError(f"--commit: the commit lacks {missing[0] if missing else paths[0]} "
                         f"({tree.stderr.strip() or 'git did not add it'})")


def uncommitted(results):
    """Paths under `results` with changes git has not committed (ignored files included: a
    finished run's ignored files belong in its commit)."""
    status = _git(results, "status", "--porcelain", "--untracked-files=all", "--ignored", "--",
                  ".")
    top = _git(results, "rev-parse", "--show-toplevel").stdout.strip()
    return {(pathlib.Path(top) / line[3:].strip('"')).resolve()
            for line in status.stdout.splitlines() if len(line) > 3}


def commit_point(results, point):
    """Commits finished `point`'s results folder: ``results: <key>: <its task's summary>``."""
    folder = results_folder(results, point)
    summary = point.task.summary(folder)
    commit(results, [folder, pathlib.Path(results) / point.experiment / SWEEP_LOG],
           f"results: {point.key}: {summary}")
