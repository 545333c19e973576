"""The sweep engine (hetpg.sweeps): the same numbers on every backend, resumption after a killed
driver, results that come back from nodes sharing no filesystem, atomic results folders, commits,
and an engine that knows nothing of training."""

import contextlib
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import pytest

from hetpg import runs, sweeps
from hetpg.commands import reproduce
from hetpg.experiments import registry
from hetpg.experiments.base import grid
from hetpg.experiments.tasks import TrainTask

# Subprocesses and Ray run outside the checkout, so that they import the installed package
# (with its built plugin library), not the source folders a cwd of the checkout puts first.
OUTSIDE = tempfile.gettempdir()

try:
    import ray
except ImportError:  # the cluster and test extras install it
    ray = None
needs_ray = pytest.mark.skipif(ray is None, reason="Ray is not installed: pip install '.[test]' "
                               "(or '.[cluster]')")

QUICK = ["fig2", "--domain", "point", "--quick", "--no-progress"]
DRIVER = "import sys\nfrom hetpg.commands.reproduce import main\nsys.exit(main(sys.argv[1:]))"


def reproduce_main(*args):
    return reproduce.main([*map(str, args)])


def quick_points():
    (experiment,) = registry.get("fig2").build("point", quick=True)
    return experiment.points


class SleepTask:
    """A task of no hetpg module (the engine's interface alone): sleeps `seconds`, sends back
    `size` bytes, and is never finished."""

    FILE = "sleep.bin"
    check = staticmethod(lambda settings: None)
    cost = staticmethod(lambda settings: settings["seconds"])
    finished = staticmethod(lambda point, folder: False)
    summary = staticmethod(lambda folder: "slept")

    @classmethod
    def run(cls, point, folder, on_update=None):
        time.sleep(point.settings["seconds"])
        return {cls.FILE: os.urandom(point.settings["size"])}


def numbers(folder):
    """What every backend must repeat: metrics without wall-clock columns, policy history."""
    metrics = runs.read_metrics(folder)
    return ({k: v for k, v in metrics.items() if not k.endswith("_time")},
            runs.read_policy_history(folder))


def assert_same_results(results, reference, points):
    for point in points:
        (a, ha), (b, hb) = (numbers(sweeps.results_folder(r, point))
                            for r in (results, reference))
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{point.key}: {key}")
        np.testing.assert_array_equal(ha, hb)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The quick fig2 point grid, in-process (--workers 1): the numbers every backend repeats."""
    root = tmp_path_factory.mktemp("reference")
    assert reproduce_main(*QUICK, "--workers", 1, "--results", root / "results",
                          "--work", root / "runs") == 0
    return root / "results"


def test_the_engine_imports_nothing_of_training():
    code = ("import sys, hetpg.sweeps\n"
            "print(' '.join(m for m in sys.modules if m.startswith(('hetpg', 'numpy'))))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120, cwd=OUTSIDE, check=True)
    loaded = set(result.stdout.split())
    assert "hetpg.sweeps.driver" in loaded and "hetpg.sweeps.backends" in loaded
    assert not loaded & {"hetpg.pg", "hetpg.runs", "hetpg.gp", "hetpg.experiments", "numpy"}


def test_quick_grid_in_process_writes_every_runs_small_files(reference):
    for point in quick_points():
        folder = sweeps.results_folder(reference, point)
        assert sorted(p.name for p in folder.iterdir()) == sorted(
            [*TrainTask.FILES, sweeps.RUN_INFO])  # no checkpoint, transitions, lock
        assert len(runs.read_metrics(folder)["update"]) == point.settings["updates"] + 1
    log = json.loads((reference / "fig2-point-quick" / sweeps.SWEEP_LOG).read_text())
    (session,) = log["sessions"]
    assert session["finished"] == 4 and session["backend"] == "in-process"
    assert (reference / "fig2-point-quick.csv").is_file()
    assert (reference / "fig2-point-quick.png").is_file()


def test_quick_grid_on_a_pool_of_two_gives_the_in_process_numbers(tmp_path, reference):
    assert reproduce_main(*QUICK, "--workers", 2, "--results", tmp_path / "results",
                          "--work", tmp_path / "runs") == 0
    assert_same_results(tmp_path / "results", reference, quick_points())
    (session,) = sweeps.read_sessions(tmp_path / "results", "fig2-point-quick")
    assert session["backend"] == "local pool of 2 workers" and session["finished"] == 4


def test_a_restarted_sweep_skips_finished_runs_even_without_its_work_directory(tmp_path,
                                                                               reference):
    results = tmp_path / "results"  # what a fresh clone holds: the committed results only
    shutil.copytree(reference, results)
    kept = {f: f.stat().st_mtime_ns for f in results.glob("fig2-point-quick/*/*")}
    assert reproduce_main(*QUICK, "--workers", 1, "--results", results, "--work",
                          tmp_path / "runs") == 0
    assert {f: f.stat().st_mtime_ns for f in results.glob("fig2-point-quick/*/*")} == kept
    assert not (tmp_path / "runs").exists()
    sessions = sweeps.read_sessions(results, "fig2-point-quick")
    assert [(s["finished"], s["skipped"]) for s in sessions] == [(4, 0)]  # nothing to record


def _descendants(pid):
    """Pids of the live processes below `pid` (from /proc)."""
    children = {}
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[0] not in ("Z", "X"):
            children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def _running(pids):
    return {p for p in pids if pathlib.Path(f"/proc/{p}").exists()
            and pathlib.Path(f"/proc/{p}/stat").read_text().rsplit(")", 1)[1].split()[0]
            not in ("Z", "X")}


def _checkpointed(run):
    """The update the checkpoint of `run` (a run directory) has reached, 0 without a readable
    one. A run writes update u's transition log before the checkpoint that covers it, and a
    worker exits the moment its driver dies, so a log without its checkpoint is rewritten
    (identically) by the resume: only a checkpointed update shows the resume did not redo it."""
    try:
        return runs.read_checkpoint(run)["update"]
    except (runs.RunDirectoryError, OSError, ValueError):
        return 0


def _kill_the_driver_midway(results, work):
    """Runs a sweep into `results` and `work` and SIGKILLs its driver (not its workers) once
    one run has finished and another is checkpointed part-way; waits for the orphaned workers
    to stop. Returns (args, points, finished, kept, started): the finished points, their
    result files' mtimes and, for each run whose checkpoint covers update 1 or later, its first
    log's mtime."""
    args = [*QUICK, "--updates", "4", "--workers", "2", "--results", str(results),
            "--work", str(work)]
    driver = subprocess.Popen([sys.executable, "-c", DRIVER, *args], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=OUTSIDE)
    points = quick_points()
    deadline = time.time() + 240
    try:
        while True:  # one run finished and another part-way: kill the driver (not its workers)
            finished = [p for p in points if (sweeps.results_folder(results, p)
                                              / runs.METRICS).is_file()]
            partial = [p for p in points if p not in finished and  # the log: a cheap first test
                       (work / p.key / runs.TRANSITIONS / "update-0001.npz").is_file()
                       and _checkpointed(work / p.key) >= 1]
            if finished and partial:
                workers = _descendants(driver.pid)  # the forkserver and the pool's workers
                driver.send_signal(signal.SIGKILL)
                break
            assert driver.poll() is None and time.time() < deadline, driver.communicate()
            time.sleep(0.02)
    finally:
        driver.kill()
        driver.wait()
    # The orphaned workers notice and stop part-way (they do not finish runs nobody collects).
    assert len(workers) >= 3
    deadline = time.time() + 10
    while _running(workers):
        assert time.time() < deadline, f"workers {_running(workers)} outlived their driver"
        time.sleep(0.1)
    finished = [p for p in points if (sweeps.results_folder(results, p) / runs.METRICS).is_file()]
    kept = {f: f.stat().st_mtime_ns for p in finished
            for f in sweeps.results_folder(results, p).iterdir()}
    started = {p.key: (work / p.key / runs.TRANSITIONS / "update-0001.npz").stat().st_mtime_ns
               for p in points if p not in finished and _checkpointed(work / p.key) >= 1}
    return args, points, finished, kept, started


def test_a_killed_driver_resumes_without_redoing_finished_runs(tmp_path):
    # the part-way run may finish in the moment before the kill lands (more often on a loaded
    # machine): then nothing is part-way, and the sweep is run again from the start
    for attempt in range(3):
        results, work = tmp_path / str(attempt) / "results", tmp_path / str(attempt) / "runs"
        args, points, finished, kept, started = _kill_the_driver_midway(results, work)
        if started:
            break
    assert started, "in 3 attempts no run was part-way when the driver died"
    result = subprocess.run([sys.executable, "-c", DRIVER, *args], capture_output=True,
                            text=True, timeout=300, cwd=OUTSIDE)
    assert result.returncode == 0, result.stderr
    assert f"({len(finished)} were already finished, 0 failed)" in result.stdout
    assert {f: f.stat().st_mtime_ns for f in kept} == kept  # finished runs untouched
    for key, stamp in started.items():  # part-way runs resumed, not started again
        assert (work / key / runs.TRANSITIONS / "update-0001.npz").stat().st_mtime_ns == stamp
    for point in points:
        assert len(runs.read_metrics(sweeps.results_folder(results, point))["update"]) == 5


def test_an_interrupt_to_the_driver_alone_stops_the_running_runs_now(tmp_path):
    """SIGINT to the driver only (kill -INT, a scheduler's stop; not a terminal's Ctrl-C,
    which reaches the workers too): it exits at once instead of waiting for the runs."""
    results, work = tmp_path / "results", tmp_path / "runs"
    updates = 200  # a 200-update quick run takes minutes
    args = [*QUICK, "--updates", str(updates), "--workers", "2", "--results", str(results),
            "--work", str(work)]
    # A shell's background job (`cmd &` without job control) starts with SIGINT ignored, and
    # Python then keeps it ignored: the driver gets the default disposition back, so that it
    # turns SIGINT into KeyboardInterrupt however pytest was started.
    driver = subprocess.Popen([sys.executable, "-c", DRIVER, *args], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=OUTSIDE,
                              preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 240
    try:
        while not any((work / p.key / runs.TRANSITIONS / "update-0001.npz").is_file()
                      for p in quick_points()):
            assert driver.poll() is None and time.time() < deadline, driver.communicate()
            time.sleep(0.02)
        workers = _descendants(driver.pid)
        driver.send_signal(signal.SIGINT)
        _, err = driver.communicate(timeout=60)  # waiting for the runs would take minutes
    finally:
        driver.kill()
        driver.wait()
    assert driver.returncode == 130 and "interrupted" in err, err
    # It stopped the runs part-way rather than waiting for them: none finished.
    for point in quick_points():
        assert not sweeps.results_folder(results, point).exists(), point.key
        metrics = work / point.key / runs.METRICS
        if metrics.is_file():
            assert len(runs.read_metrics(work / point.key)["update"]) < updates + 1, point.key
    deadline = time.time() + 10
    while _running(workers):
        assert time.time() < deadline, f"workers {_running(workers)} outlived the interrupt"
        time.sleep(0.1)


def test_results_folders_are_replaced_whole_and_leftovers_removed(tmp_path):
    folder = tmp_path / "exp" / "run"
    sweeps.write_results(folder, {"a.txt": b"old", "b.txt": b"old"})
    sweeps.write_results(folder, {"a.txt": b"new"})
    assert sorted(p.name for p in folder.iterdir()) == ["a.txt"]
    assert (folder / "a.txt").read_bytes() == b"new"
    assert sorted(p.name for p in (tmp_path / "exp").iterdir()) == ["run"]
    leftover = tmp_path / "exp" / ".run.partial.abc123"  # a driver killed mid-copy
    leftover.mkdir()
    sweeps.remove_partial(tmp_path, ["exp"])
    assert not leftover.exists()


def test_a_results_folder_of_other_settings_is_refused_by_name(tmp_path, reference):
    points = quick_points()
    other = [sweeps.Point(p.experiment, p.name, p.task, dict(p.settings, n_samples=11))
             for p in points]
    with pytest.raises(sweeps.SweepError, match=r"config.json: n_samples is 10 but the sweep "
                                                r"asks 11"):
        sweeps.run_sweep(other, reference, tmp_path / "runs", progress=False)
    assert not (tmp_path / "runs").exists()


GIT_IDENTITY = dict(GIT_AUTHOR_NAME="t", GIT_AUTHOR_EMAIL="t@example.com",
                    GIT_COMMITTER_NAME="t", GIT_COMMITTER_EMAIL="t@example.com")


def _git(repo, *args):
    return subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True,
                          env=dict(os.environ, **GIT_IDENTITY), check=True).stdout


def test_commit_makes_one_commit_per_finished_run(tmp_path, monkeypatch):
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    (repo / ".gitignore").write_text("runs/\n")
    (repo / "unrelated.txt").write_text("staged, not ours to commit\n")
    _git(repo, "add", "unrelated.txt")
    for key, value in GIT_IDENTITY.items():
        monkeypatch.setenv(key, value)
    points = grid("tiny", TrainTask, ["point"], ["het", "gp"], [2], 1, updates=1, n_samples=10,
                  max_iter=2)
    report = sweeps.run_sweep(points, repo / "results", repo / "runs", commit_runs=True,
                              progress=False)
    assert len(report.finished) == 2
    log = _git(repo, "log", "--format=%s").splitlines()
    assert len(log) == 2
    for back, message in enumerate(log):
        (point,) = [p for p in points if p.key in message]
        final = runs.read_metrics(sweeps.results_folder(repo / "results", point))["true_return"]
        assert message == f"results: {point.key}: final true return {final[-1]:.1f} after 1 updates"
        files = _git(repo, "show", "--name-only", "--format=", f"HEAD~{back}").split()
        assert sorted(files) == sorted(
            [f"results/{point.key}/{name}"
             for name in (*TrainTask.FILES, sweeps.RUN_INFO)]
            + [f"results/tiny/{sweeps.SWEEP_LOG}"])
    assert "unrelated.txt" in _git(repo, "diff", "--cached", "--name-only")  # still staged
    with pytest.raises(sweeps.SweepError, match="ignored by git"):
        sweeps.run_sweep(points, repo / "runs" / "results", repo / "work", commit_runs=True,
                         progress=False)


def test_the_overhead_is_submit_to_written_less_the_run(tmp_path):
    points = [sweeps.Point("probe", f"p{i}", SleepTask, dict(seconds=0.05, size=1000))
              for i in range(3)]
    report = sweeps.run_sweep(points, tmp_path / "results", tmp_path / "runs", progress=False)
    assert len(report.finished) == 3 and all(s >= 0.05 for s in report.run_seconds)
    assert all(0 <= o < 0.5 for o in report.overhead_seconds)
    assert (tmp_path / "results" / "probe" / "p0" / SleepTask.FILE).stat().st_size == 1000
    again = sweeps.run_sweep(points, tmp_path / "results", tmp_path / "runs", progress=False)
    assert len(again.finished) == 3  # never finished: it always runs


def test_a_pool_runs_a_task_of_no_hetpg_module(tmp_path):
    points = [sweeps.Point("sleep", f"s{i}", SleepTask, dict(seconds=0.01, size=10 + i))
              for i in range(3)]
    report = sweeps.run_sweep(points, tmp_path / "results", tmp_path / "runs",
                              sweeps.ProcessPool(2), progress=False)
    assert sorted(report.finished) == sorted(p.key for p in points) and not report.failed
    for i in range(3):
        assert (tmp_path / "results" / "sleep" / f"s{i}" / SleepTask.FILE).stat().st_size == 10 + i


# -- Ray ------------------------------------------------------------------------------------------


@needs_ray
def test_quick_grid_on_a_local_ray_instance(tmp_path, reference):
    result = subprocess.run(
        [sys.executable, "-c", DRIVER, *QUICK, "--ray", "--workers", "2", "--results",
         str(tmp_path / "results"), "--work", str(tmp_path / "runs")],
        capture_output=True, text=True, timeout=300, cwd=OUTSIDE)
    assert result.returncode == 0, result.stderr
    assert "on a local Ray instance (2 CPUs" in result.stdout
    assert_same_results(tmp_path / "results", reference, quick_points())


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A head without CPUs and two one-CPU nodes, each with its own work directory
    ($HETPG_NODE_WORK): the nodes share no run files. Their thread and plot-backend settings
    are not hetpg.runtime's: the backend must set those on its tasks."""
    from ray.cluster_utils import Cluster

    root = tmp_path_factory.mktemp("nodes")
    nodes = [root / "node-a", root / "node-b"]
    before = os.getcwd()
    os.chdir(OUTSIDE)  # Ray puts the driver's working directory on the workers' sys.path
    try:
        made = Cluster(initialize_head=True,
                       head_node_args=dict(num_cpus=0, include_dashboard=False))
        for node in nodes:
            made.add_node(num_cpus=1, env_vars={"HETPG_NODE_WORK": str(node),
                                                "OPENBLAS_NUM_THREADS": "3", "MPLBACKEND": "pdf"})
        ray.init(address=made.address, log_to_driver=False)
    finally:
        os.chdir(before)
    try:
        yield made, nodes
    finally:
        ray.shutdown()
        made.shutdown()


@needs_ray
def test_two_nodes_without_a_shared_work_directory_send_every_run_back(tmp_path, cluster,
                                                                       reference):
    made, nodes = cluster
    points = quick_points()
    backend = sweeps.Ray(made.address)
    assert backend.capacity == 2 and not backend.owned  # the fixture's connection, kept
    report = sweeps.run_sweep(points, tmp_path / "results", "$HETPG_NODE_WORK/runs", backend,
                              progress=False)
    assert len(report.finished) == 4 and not report.failed
    on_node = [{p.parent.name + "/" + p.name for p in (node / "runs").glob("*/*")}
               for node in nodes]
    assert all(on_node) and not on_node[0] & on_node[1]  # both nodes ran, apart
    assert on_node[0] | on_node[1] == {p.key for p in points}
    assert_same_results(tmp_path / "results", reference, points)  # every run's files came back
    assert not list(tmp_path.glob("*HETPG*"))
    assert ray.is_initialized()


ENV_TASK = '''
import os

class EnvTask:
    """Sends back the worker's thread and plot-backend settings."""
    check = staticmethod(lambda settings: None)
    cost = staticmethod(lambda settings: 1.0)
    finished = staticmethod(lambda point, folder: False)
    summary = staticmethod(lambda folder: "env")

    @staticmethod
    def run(point, folder, on_update=None):
        text = " ".join(os.environ.get(k, "-") for k in ("OPENBLAS_NUM_THREADS", "MPLBACKEND"))
        return {"env.txt": text.encode()}
'''
ENV_DRIVER = ENV_TASK + '''
import sys
from hetpg import sweeps
backend = sweeps.Ray(workers=1)
assert backend.owned
try:
    sweeps.run_sweep([sweeps.Point("env", "e0", EnvTask, {})], sys.argv[1], sys.argv[2],
                     backend, progress=False)
finally:
    backend.close()
'''


@needs_ray
def test_ray_workers_get_the_process_defaults_in_an_instance_of_their_own(tmp_path):
    # The driver's own settings differ: the workers must get hetpg.runtime's, not inherit them.
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "3", "MPLBACKEND": "pdf"}
    result = subprocess.run([sys.executable, "-c", ENV_DRIVER, str(tmp_path / "results"),
                             str(tmp_path / "runs")], capture_output=True, text=True,
                            timeout=300, cwd=OUTSIDE, env=env)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "results" / "env" / "e0" / "env.txt").read_text() == "1 Agg"


@needs_ray
def test_ray_workers_get_the_process_defaults_in_a_cluster_they_joined(tmp_path, cluster):
    made, _ = cluster
    scope = {}
    exec(ENV_TASK, scope)  # a class of no module: Ray ships it by value
    backend = sweeps.Ray(made.address)
    assert not backend.owned
    sweeps.run_sweep([sweeps.Point("env", "e0", scope["EnvTask"], {})], tmp_path / "results",
                     "$HETPG_NODE_WORK/runs", backend, progress=False)
    assert (tmp_path / "results" / "env" / "e0" / "env.txt").read_text() == "1 Agg"


# -- results folders that cannot lose data (issue 26) --------------------------------------------


def test_overlapping_results_and_work_folders_are_refused_before_anything_runs(tmp_path,
                                                                            capsys):
    for results, work in [("d", "d"), ("d/fig2-point-quick", "d"), ("d", "d/fig2-point-quick")]:
        with pytest.raises(SystemExit) as exit_:
            reproduce_main(*QUICK, "--workers", 1, "--results", tmp_path / results,
                           "--work", tmp_path / work)
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert f"--results {tmp_path / results} and --work {tmp_path / work} overlap" in err
        assert "Traceback" not in err and not (tmp_path / "d").exists()
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    points = [sweeps.Point("probe", "p0", SleepTask, dict(seconds=0.0, size=1))]
    with pytest.raises(sweeps.SweepError, match="overlap"):
        sweeps.run_sweep(points, tmp_path / "link", tmp_path / "real", progress=False)
    # apart at the experiments' level, as --quick's default (runs/results-quick beside runs/)
    report = sweeps.run_sweep(points, tmp_path / "w" / "results-quick", tmp_path / "w",
                              progress=False)
    assert report.finished == ["probe/p0"]


def test_an_unset_variable_in_work_is_refused_not_made_a_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("HETPG_NOPE", raising=False)
    with pytest.raises(SystemExit) as exit_:
        reproduce_main(*QUICK, "--workers", 1, "--results", tmp_path / "r", "--work",
                       "$HETPG_NOPE/x")
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "--work $HETPG_NOPE/x: $HETPG_NOPE is not set on" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
    # where a node expands the path (Ray), the task fails with the same words
    point = sweeps.Point("probe", "p0", SleepTask, dict(seconds=0.0, size=1))
    with pytest.raises(sweeps.SweepError, match=r"\$\{HETPG_NOPE\} is not set"):
        sweeps.run_point(point, "${HETPG_NOPE}/x")
    monkeypatch.setenv("HETPG_NOPE", str(tmp_path / "set"))
    assert sweeps.work_path("$HETPG_NOPE/x") == tmp_path / "set" / "x"


SLEEPER = """
import sys, time
from hetpg import sweeps

class Sleep:
    check = staticmethod(lambda settings: None)
    cost = staticmethod(lambda settings: 1.0)
    finished = staticmethod(lambda point, folder: False)
    summary = staticmethod(lambda folder: "slept")

    @staticmethod
    def run(point, folder, on_update=None):
        time.sleep(float(sys.argv[2]))
        return {"slept.txt": b"slept"}

points = [sweeps.Point("probe", f"p{i}", Sleep, {}) for i in range(2)]
sweeps.run_sweep(points, sys.argv[1], sys.argv[1] + "-work", progress=False)
"""


def test_one_driver_per_experiment_the_second_is_refused_at_once(tmp_path):
    results = tmp_path / "results"
    first = subprocess.Popen([sys.executable, "-c", SLEEPER, str(results), "3"], cwd=OUTSIDE,
                             stderr=subprocess.PIPE, text=True)
    try:
        lock = results / "probe" / sweeps.store.LOCK
        deadline = time.time() + 60
        while not (lock.is_file() and lock.read_text().strip() == str(first.pid)):
            assert first.poll() is None and time.time() < deadline, first.communicate()
            time.sleep(0.02)
        partial = results / "probe" / ".p9.partial.abc"  # as if the first were copying p9
        partial.mkdir()
        second = subprocess.run([sys.executable, "-c", SLEEPER, str(results), "0"],
                                cwd=OUTSIDE, capture_output=True, text=True, timeout=60)
        assert second.returncode == 1
        assert (f"{results / 'probe'} is being swept by another driver (pid {first.pid}); "
                "wait for it to finish or stop it") in second.stderr
        assert partial.is_dir()  # not the second driver's to remove
        points = [sweeps.Point("probe", "p0", SleepTask, dict(seconds=0.0, size=1))]
        with pytest.raises(sweeps.SweepError, match=f"pid {first.pid}"):
            sweeps.run_sweep(points, results, tmp_path / "w", progress=False)
        other = [sweeps.Point("other", "p0", SleepTask, dict(seconds=0.0, size=1))]
        assert sweeps.run_sweep(other, results, tmp_path / "w", progress=False).finished
        assert first.wait(timeout=60) == 0, first.stderr.read()
    finally:
        first.kill()
        first.wait()
    assert sorted(p.name for p in (results / "probe").iterdir()) == [
        ".p9.partial.abc", "p0", "p1", sweeps.SWEEP_LOG]  # the lock file goes with its driver
    (results / "probe" / sweeps.store.LOCK).symlink_to(tmp_path / "victim")
    with pytest.raises(sweeps.SweepError, match="is a symbolic link"):
        sweeps.run_sweep(points, results, tmp_path / "w", progress=False)
    assert not (tmp_path / "victim").exists()


@pytest.mark.parametrize("text, message", [
    ("[]", "expected an object, got []"),
    ('{"sessions": 5}', "sessions: expected a list of an object, got 5"),
    ('{"sessions": [1]}', "sessions[0]: expected an object, got 1"),
    ('{"sessions": [{"wall_seconds": "abc", "finished": 1}]}',
     "sessions[0].wall_seconds: expected a finite number >= 0, got 'abc'"),
    ("[" * 100000 + "]" * 100000, "not valid JSON (nested too deep)"),
])
def test_a_corrupt_sweep_log_is_refused_on_a_rerun_and_kept(tmp_path, text, message):
    log = tmp_path / "results" / "probe" / sweeps.SWEEP_LOG
    log.parent.mkdir(parents=True)
    log.write_text(text)
    points = [sweeps.Point("probe", "p0", SleepTask, dict(seconds=0.0, size=1))]
    with pytest.raises(sweeps.SweepError) as error:
        sweeps.run_sweep(points, tmp_path / "results", tmp_path / "w", progress=False)
    assert str(error.value).endswith(f"{log}: {message}") and "\n" not in str(error.value)
    assert "a rerun would drop its records" in str(error.value)
    assert log.read_text() == text and not (log.parent / "p0").exists()


@pytest.mark.parametrize("text, message", [
    ("[]", "expected an object, got []"), ('"x"', "expected an object, got 'x'"),
    ('{"machine": 5, "seconds": 1}', "machine: expected a string, got 5"),
    ('{"machine": "m"}', "seconds: missing (expected a finite number >= 0)"),
])
def test_a_damaged_run_record_is_one_line_naming_it(tmp_path, text, message):
    (tmp_path / sweeps.RUN_INFO).write_text(text)
    with pytest.raises(sweeps.SweepError) as error:
        sweeps.read_run_info(tmp_path)
    assert str(error.value) == f"not a sweep run record: {tmp_path / sweeps.RUN_INFO}: {message}"


def test_results_that_cannot_be_written_are_one_line(tmp_path, monkeypatch, capsys):
    plain = tmp_path / "plain"
    plain.write_text("a file\n")
    with pytest.raises(SystemExit) as exit_:
        reproduce_main(*QUICK, "--workers", 1, "--results", plain, "--work", tmp_path / "w")
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"cannot create {plain / 'fig2-point-quick'}: Not a directory" in err
    assert "Traceback" not in err and not (tmp_path / "w").exists()
    # a full disk during the copy: the run stays in its work folder, the sweep stops
    import errno

    from hetpg.sweeps import store

    def full(path, write):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(store, "write_atomic", full)
    points = [sweeps.Point("probe", "p0", SleepTask, dict(seconds=0.0, size=1))]
    with pytest.raises(sweeps.StoreError, match=r"cannot write .*probe/p0: No space left on "
                                                r"device; the run is kept in its work folder"):
        sweeps.run_sweep(points, tmp_path / "results", tmp_path / "w", progress=False)
    assert not (tmp_path / "results" / "probe" / "p0").exists()
    assert not list((tmp_path / "results" / "probe").glob(".*partial*"))


def _repo(tmp_path, monkeypatch, ignore="runs/\n"):
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    (repo / ".gitignore").write_text(ignore)
    for key, value in GIT_IDENTITY.items():
        monkeypatch.setenv(key, value)
    return repo


def test_commit_holds_the_files_a_gitignore_ignores(tmp_path, monkeypatch):
    repo = _repo(tmp_path, monkeypatch, ignore="runs/\n*.npz\n")
    points = grid("tiny", TrainTask, ["point"], ["gp"], [2], 1, updates=1, n_samples=10,
                  max_iter=2)
    sweeps.run_sweep(points, repo / "results", repo / "runs", commit_runs=True, progress=False)
    files = _git(repo, "ls-tree", "-r", "--name-only", "HEAD").split()
    assert sorted(files) == sorted(
        [f"results/{points[0].key}/{name}" for name in (*TrainTask.FILES, sweeps.RUN_INFO)]
        + [f"results/tiny/{sweeps.SWEEP_LOG}"])
    assert not _git(repo, "status", "--porcelain", "--ignored", "--",
                    f"results/{points[0].key}")  # all of it committed
    # a run finished without --commit is committed (ignored files too) by the next --commit
    (repo / "results2").mkdir()
    sweeps.run_sweep(points, repo / "results2", repo / "runs", progress=False)
    sweeps.run_sweep(points, repo / "results2", repo / "runs", commit_runs=True, progress=False)
    assert f"results2/{points[0].key}/{runs.POLICIES}" in _git(
        repo, "ls-tree", "-r", "--name-only", "HEAD").split()


def test_commit_checks_git_can_commit_before_anything_runs(tmp_path, monkeypatch):
    repo = _repo(tmp_path, monkeypatch)
    points = [sweeps.Point("probe", "p0", SleepTask, dict(seconds=0.0, size=1))]
    for key in ("GIT_AUTHOR_NAME", "GIT_AUTHOR_EMAIL", "GIT_COMMITTER_NAME",
                "GIT_COMMITTER_EMAIL", "EMAIL"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("GIT_CONFIG_NOSYSTEM", "1")
    subprocess.run(["git", "-C", str(repo), "config", "user.useConfigOnly", "true"], check=True)
    with pytest.raises(sweeps.SweepError, match="--commit: git has no identity to commit with"):
        sweeps.run_sweep(points, repo / "results", repo / "runs", commit_runs=True,
                         progress=False)
    assert not (repo / "results" / "probe").exists()
    subprocess.run(["git", "-C", str(repo), "config", "user.name", "t"], check=True)
    subprocess.run(["git", "-C", str(repo), "config", "user.email", "t@example.com"], check=True)
    _git(repo, "commit", "-q", "--allow-empty", "-m", "start")
    _git(repo, "checkout", "-q", "--detach")
    with pytest.warns(sweeps.SweepWarning, match="HEAD is detached"):
        sweeps.run_sweep(points, repo / "results", repo / "runs", commit_runs=True,
                         progress=False)
    assert "results: probe/p0: slept" in _git(repo, "log", "--format=%s")


def test_sigterm_to_the_driver_stops_the_runs_and_leaks_nothing(tmp_path):
    results, work = tmp_path / "results", tmp_path / "runs"
    args = [*QUICK, "--updates", "200", "--workers", "2", "--results", str(results),
            "--work", str(work)]
    driver = subprocess.Popen([sys.executable, "-c", DRIVER, *args], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=OUTSIDE)
    deadline = time.time() + 240
    try:
        while not any((work / p.key / runs.TRANSITIONS / "update-0001.npz").is_file()
                      for p in quick_points()):
            assert driver.poll() is None and time.time() < deadline, driver.communicate()
            time.sleep(0.02)
        workers = _descendants(driver.pid)
        driver.send_signal(signal.SIGTERM)
        _, err = driver.communicate(timeout=60)
    finally:
        driver.kill()
        driver.wait()
    assert driver.returncode == 143 and "terminated; finished runs are kept" in err, err
    assert "leaked" not in err and "Traceback" not in err, err
    deadline = time.time() + 10
    while _running(workers):
        assert time.time() < deadline, f"workers {_running(workers)} outlived the driver"
        time.sleep(0.1)
    assert not (results / "fig2-point-quick" / sweeps.store.LOCK).exists()


def test_sigusr1_to_the_group_lets_the_runs_in_flight_finish_and_starts_no_more(tmp_path):
    """A stop request (kill -USR1, a scheduler's warning before its time limit) ends the session
    without a run cut short; sent to the whole process group, it does not kill the workers."""
    results, work = tmp_path / "results", tmp_path / "runs"
    updates = 8  # time enough between the two runs' first metrics and the first one's end
    args = [*QUICK, "--updates", str(updates), "--workers", "2", "--results", str(results),
            "--work", str(work), "--commit"]
    _git(tmp_path, "init", "-q")  # --commit: git runs in the process group too
    driver = subprocess.Popen([sys.executable, "-c", DRIVER, *args], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=OUTSIDE,
                              start_new_session=True, env=dict(os.environ, **GIT_IDENTITY))
    points = quick_points()  # the two het runs first (the longest), then the two gp runs
    deadline = time.time() + 240
    try:
        while not all((work / p.key / runs.METRICS).is_file() for p in points[:2]):
            assert driver.poll() is None and time.time() < deadline, driver.communicate()
            time.sleep(0.02)
        os.killpg(driver.pid, signal.SIGUSR1)
        out, err = driver.communicate(timeout=240)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(driver.pid, signal.SIGKILL)
        driver.wait()
    assert driver.returncode == 0, err
    assert "SIGUSR1: the runs in flight finish, no more start" in err, err
    assert "2 of 4 runs finished in this session" in out, out
    assert "stopped on request: 2 runs not started (the same command runs them)" in out, out
    for point in points[:2]:  # finished whole, not cut short
        assert len(runs.read_metrics(sweeps.results_folder(results, point))["update"]) == (
            updates + 1)
    for point in points[2:]:
        assert not (work / point.key).exists() and not sweeps.results_folder(
            results, point).exists(), point.key
    (session,) = json.loads((results / "fig2-point-quick" / sweeps.SWEEP_LOG).read_text())[
        "sessions"]
    assert session["finished"] == 2 and session["not_started"] == 2
    assert "fig2-point-quick/point-het-n2-t1" in _git(tmp_path, "log", "--format=%s")
    again = subprocess.run([sys.executable, "-c", DRIVER, *args], capture_output=True,
                           text=True, timeout=300, cwd=OUTSIDE,
                           env=dict(os.environ, **GIT_IDENTITY))
    assert again.returncode == 0, again.stderr
    assert "2 of 4 runs finished in this session (2 were already finished" in again.stdout
    assert "stopped on request" not in again.stdout


def test_processes_started_with_the_stop_signal_blocked_survive_it():
    """The pool's helpers and git start this way; a process started without it dies of it."""
    with sweeps.points.stop_signal_blocked():
        kept = subprocess.Popen(["sleep", "30"])
    plain = subprocess.Popen(["sleep", "30"])
    try:
        for child in (kept, plain):
            child.send_signal(sweeps.STOP_SIGNAL)
        assert plain.wait(timeout=10) == -sweeps.STOP_SIGNAL
        with pytest.raises(subprocess.TimeoutExpired):
            kept.wait(timeout=0.5)
    finally:
        for child in (kept, plain):
            child.kill()
            child.wait()
    assert sweeps.STOP_SIGNAL not in signal.pthread_sigmask(signal.SIG_BLOCK, [])


def test_the_cli_signal_handlers_hold_in_their_block_only_and_only_in_the_main_thread():
    """SIGUSR1 sets the stop request inside the block and the earlier disposition is back after
    it; SIGTERM raises as an interrupt inside its block; off the main thread both are no-ops."""
    before = signal.getsignal(sweeps.STOP_SIGNAL), signal.getsignal(signal.SIGTERM)
    with reproduce._stop_on_usr1("prog") as stop, reproduce._terminate_as_interrupt():
        os.kill(os.getpid(), sweeps.STOP_SIGNAL)
        assert stop.wait(timeout=5)
        with pytest.raises(reproduce._Terminated):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler runs at the next bytecode; never reached
    assert (signal.getsignal(sweeps.STOP_SIGNAL), signal.getsignal(signal.SIGTERM)) == before
    seen = []

    def elsewhere():
        with reproduce._stop_on_usr1("prog") as stop, reproduce._terminate_as_interrupt():
            seen.append((stop.is_set(), signal.getsignal(sweeps.STOP_SIGNAL)))
    thread = threading.Thread(target=elsewhere)
    thread.start()
    thread.join()
    assert seen == [(False, before[0])]


class StopTask:
    """Sets the test's stop request from inside its first run (in-process), as a signal would."""

    stop = None
    check = staticmethod(lambda settings: None)
    cost = staticmethod(lambda settings: 1.0)
    finished = staticmethod(lambda point, folder: (folder / "ran.txt").is_file())
    summary = staticmethod(lambda folder: "ran")

    @classmethod
    def run(cls, point, folder, on_update=None):
        cls.stop.set()
        return {"ran.txt": b"ran"}


def test_a_stop_request_in_process_finishes_the_run_and_leaves_the_rest(tmp_path):
    StopTask.stop = threading.Event()
    points = [sweeps.Point("probe", f"p{i}", StopTask, {}) for i in range(3)]
    report = sweeps.run_sweep(points, tmp_path / "r", tmp_path / "w", progress=False,
                              stop=StopTask.stop)
    assert report.finished == ["probe/p0"] and report.not_started == 2
    assert report.lines()[-1] == ("stopped on request: 2 runs not started (the same command "
                                  "runs them)")
    rest = sweeps.run_sweep(points, tmp_path / "r", tmp_path / "w", progress=False)
    assert rest.finished == ["probe/p1", "probe/p2"] and rest.skipped == 1
    assert rest.not_started == 0 and "stopped" not in " ".join(rest.lines())


INTEL_CPUINFO = """processor\t: 0
vendor_id\t: GenuineIntel
cpu family\t: 6
model\t\t: 85
model name\t: Intel(R) Xeon(R) Platinum 8259CL CPU @ 2.50GHz
stepping\t: 7

processor\t: 1
vendor_id\t: GenuineIntel
cpu family\t: 6
model\t\t: 106
model name\t: another CPU
stepping\t: 6
"""


@pytest.mark.parametrize("cpuinfo, expected", [
    (INTEL_CPUINFO,
     "Intel(R) Xeon(R) Platinum 8259CL CPU @ 2.50GHz (family 6, model 85, stepping 7)"),
    ("\nmodel name\t: AMD EPYC\ncpu family\t: 25\nmodel\t\t: 1\n",
     "AMD EPYC (family 25, model 1)"),
    ("processor\t: 0\nBogoMIPS\t: 50.00\nCPU part\t: 0xd0c\n", "aarch64"),
    ("", "aarch64"),
])
def test_the_machine_string_tells_apart_cpus_that_share_a_name(cpuinfo, expected):
    """Two EPYC generations are both "AMD EPYC": the family, model and stepping of the first
    processor (not a later one) are what tell them apart; without a model name, the default."""
    assert sweeps.points.cpu_model(cpuinfo, default="aarch64") == expected
