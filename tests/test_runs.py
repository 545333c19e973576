"""Run directories others can trust: no pickles, one writer, atomic creation and extension,
repair on resume, honest errors. Real processes are started, locked out and killed."""

import json
import os
import pathlib
import pickle
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time

import numpy as np
import pytest

from hetpg import runs
from hetpg.pg import Config

# Subprocesses run outside the checkout, so that they import the installed package (with its
# built plugin library), not the source folders a cwd of the checkout would put first.
OUTSIDE = tempfile.gettempdir()

TINY = dict(domain="point", trajectories=2, updates=2, seed=3, n_samples=10, max_iter=2)
ARGS = ["--domain", "point", "--trajectories", "2", "--updates", "2", "--seed", "3",
        "--n-samples", "10", "--max-iter", "2"]


def train(*args, kill=None, timeout=300):
    """hetpg-train in a new process. kill=(function, call): SIGKILL the process itself at the
    call-th call (1-based) of hetpg.runs.<function>, before it runs."""
    prelude = ""
    if kill is not None:
        name, call = kill
        owner, _, attribute = name.rpartition(".")
        target = f"runs.{owner}" if owner else "runs"
        prelude = textwrap.dedent(f"""
            import os, signal
            from hetpg import runs
            real = getattr({target}, {attribute!r})
            calls = [0]
            def killer(*a, **k):
                calls[0] += 1
                if calls[0] == {call}:
                    os.kill(os.getpid(), signal.SIGKILL)
                return real(*a, **k)
            setattr({target}, {attribute!r}, killer)
            """)
    code = prelude + "import sys\nfrom hetpg.commands.train import main\nsys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], cwd=OUTSIDE,
                          capture_output=True,
                          text=True, timeout=timeout)


def numbers(path):
    """Everything a rerun must repeat: metrics without wall-clock columns, policy history."""
    metrics = runs.read_metrics(path)
    return ({k: v for k, v in metrics.items() if not k.endswith("_time")},
            runs.read_policy_history(path))


def assert_same(a, b):
    (ma, ha), (mb, hb) = numbers(a), numbers(b)
    assert ma.keys() == mb.keys()
    for key in ma:
        np.testing.assert_array_equal(ma[key], mb[key], err_msg=key)
    np.testing.assert_array_equal(ha, hb)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted 2-update run."""
    path = tmp_path_factory.mktemp("reference") / "run"
    result = train("--out", path, *ARGS)
    assert result.returncode == 0, result.stderr
    return path


# 1. No pickles ---------------------------------------------------------------------------------

class _Planted:
    def __reduce__(self):
        return (os.system, (f"touch {MARKER}",))


MARKER = None


def test_a_planted_pickle_never_runs(tmp_path, reference):
    global MARKER
    marker = tmp_path / "pwned"
    MARKER = marker
    run = tmp_path / "run"
    run.mkdir()
    (run / runs.CONFIG).write_text((reference / runs.CONFIG).read_text())
    (run / runs.PICKLED_CHECKPOINT).write_bytes(pickle.dumps(_Planted()))
    result = train("--out", run, "--resume")
    assert result.returncode == 2 and "is a pickle, which hetpg never reads" in result.stderr
    # ... nor an object array inside an .npz checkpoint
    np.savez(run / runs.CHECKPOINT, meta=np.array([_Planted()], dtype=object))
    result = train("--out", run, "--resume")
    assert result.returncode == 2 and "checkpoint.npz: not a run checkpoint" in result.stderr
    assert "Traceback" not in result.stderr
    assert not marker.exists()


def test_checkpoint_holds_no_object_arrays(reference):
    with np.load(reference / runs.CHECKPOINT, allow_pickle=False) as data:
        assert all(data[key].dtype != object for key in data.files)
        meta = json.loads(str(data["meta"]))
    assert meta["format"] == runs.CHECKPOINT_FORMAT and meta["update"] == 2


# 2. One writer ---------------------------------------------------------------------------------

def test_a_second_writer_is_refused_at_once_with_the_holders_pid(tmp_path):
    out, go = tmp_path / "run", tmp_path / "go"
    # The first writer holds at its first update until the second has tried, so the two
    # overlap however fast the machine is.
    code = textwrap.dedent(f"""
        import pathlib, sys, time
        from hetpg import runs
        real = runs.Run.step
        def step(self):
            while not pathlib.Path({str(go)!r}).exists():
                time.sleep(0.05)
            return real(self)
        runs.Run.step = step
        from hetpg.commands.train import main
        sys.exit(main(sys.argv[1:]))
        """)
    first = subprocess.Popen([sys.executable, "-c", code, "--out", str(out), *ARGS[:-4],
                              "--updates", "3", "--n-samples", "10", "--max-iter", "2"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             cwd=OUTSIDE)
    try:
        deadline = time.time() + 120
        while not (out / runs.CONFIG).exists():  # created: the writer is at its first update
            assert time.time() < deadline and first.poll() is None, first.stderr.read()
            time.sleep(0.05)
        started = time.time()
        second = train("--out", out, *ARGS[:6], "--seed", "4")  # another seed, same --out
        assert second.returncode == 2, second.stderr
        assert f"pid {first.pid}" in second.stderr and time.time() - started < 60
        go.touch()
        assert first.wait(timeout=300) == 0
    finally:
        if first.poll() is None:
            first.kill()
    config = json.loads((out / runs.CONFIG).read_text())
    assert config["seed"] == 3 and config["updates"] == 3
    # the lock died with the writer: the run can be resumed (extended) now
    assert train("--out", out, "--resume", "--updates", "4").returncode == 0


def test_resume_while_another_process_resumes_is_refused(tmp_path, reference):
    run = runs.Run.resume(reference)
    try:
        result = train("--out", reference, "--resume")
        assert result.returncode == 2 and f"pid {os.getpid()}" in result.stderr
    finally:
        run.close()


# 3. Extending and shrinking -------------------------------------------------------------------

def test_killed_extension_resumes(tmp_path, reference):
    out = tmp_path / "run"
    assert train("--out", out, *ARGS[:-6], "--updates", "1", "--seed", "3", "--n-samples", "10",
                 "--max-iter", "2").returncode == 0
    # killed after config.json says 2 updates, before the first checkpoint of the extension
    killed = train("--out", out, "--resume", "--updates", "2", kill=("write_checkpoint", 1))
    assert killed.returncode == -signal.SIGKILL
    assert json.loads((out / runs.CONFIG).read_text())["updates"] == 2
    result = train("--out", out, "--resume")
    assert result.returncode == 0, result.stderr
    assert_same(out, reference)


def test_shrinking_is_refused(reference):
    result = train("--out", reference, "--resume", "--updates", "1")
    assert result.returncode == 2 and "would shrink it" in result.stderr
    assert json.loads((reference / runs.CONFIG).read_text())["updates"] == 2


# 4. Creation ----------------------------------------------------------------------------------

@pytest.mark.parametrize("moment", [("write_config", 1), ("Run._save", 1),
                                    ("write_checkpoint", 1)])
def test_killed_creation_leaves_no_dead_end(tmp_path, reference, moment):
    out = tmp_path / "run"
    killed = train("--out", out, *ARGS, kill=moment)
    assert killed.returncode == -signal.SIGKILL
    assert not out.exists()  # nothing half-made under the run's name
    result = train("--out", out, *ARGS)  # the same command starts it again
    assert result.returncode == 0, result.stderr
    assert_same(out, reference)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # the killed attempt is gone


def test_a_bad_setting_writes_nothing(tmp_path):
    result = train("--out", tmp_path / "run", *ARGS, "--seed", "-1")
    assert result.returncode == 2 and "argument --seed" in result.stderr
    assert list(tmp_path.iterdir()) == []


# 5. Resume repairs derived files ----------------------------------------------------------------

def test_killed_before_the_last_checkpoint_resumes_to_the_same_numbers(tmp_path, reference):
    out = tmp_path / "run"
    killed = train("--out", out, *ARGS, kill=("write_checkpoint", 3))  # initial, 1, [2]
    assert killed.returncode == -signal.SIGKILL
    assert train("--out", out, "--resume").returncode == 0
    assert_same(out, reference)


def test_resume_rewrites_deleted_or_damaged_files(tmp_path, reference):
    out = tmp_path / "run"
    assert train("--out", out, *ARGS).returncode == 0
    before = runs.read_transitions(out, 1)
    (out / runs.METRICS).unlink()
    (out / runs.POLICIES).unlink()
    (out / runs.POLICY).write_bytes(b"not a policy")
    (out / runs.TRANSITIONS / "update-0001.npz").unlink()
    (out / runs.TRANSITIONS / "update-0002.npz").write_bytes(b"cut")
    (out / ".checkpoint.npz.abc123.tmp").write_bytes(b"x" * 1000)  # a killed writer's leftover
    result = train("--out", out, "--resume")
    assert result.returncode == 0, result.stderr
    assert_same(out, reference)
    np.testing.assert_array_equal(runs.read_policy(out).params,
                                  runs.read_policy(reference).params)
    after = runs.read_transitions(out, 1)
    for field in ("states", "actions", "next_states", "rewards"):
        np.testing.assert_array_equal(getattr(after, field), getattr(before, field))
    np.testing.assert_array_equal(runs.read_transitions(out, 2).states,
                                  runs.read_transitions(reference, 2).states)
    assert not list(out.glob(".*.tmp"))


# 6. Truncated metrics -------------------------------------------------------------------------

def test_truncated_metrics_are_named_not_plotted(tmp_path, reference):
    text = (reference / runs.METRICS).read_text()
    run = tmp_path / "run"
    run.mkdir()
    (run / runs.CONFIG).write_text((reference / runs.CONFIG).read_text())
    (run / runs.METRICS).write_text(text[:-2])  # the last value cut
    with pytest.raises(runs.RunDirectoryError, match="metrics.csv: the last row is cut short"):
        runs.read_metrics(run)
    lines = text.splitlines(keepends=True)
    (run / runs.METRICS).write_text(lines[0] + lines[1] + lines[3])  # a row lost mid-file
    with pytest.raises(runs.RunDirectoryError, match=r"updates are \[0.0, 2.0\]"):
        runs.read_metrics(run)
    (run / runs.METRICS).write_text(lines[0] + lines[1] + lines[2][: len(lines[2]) // 2] + "\n")
    with pytest.raises(runs.RunDirectoryError, match="row 2 has"):
        runs.read_metrics(run)
    plot = subprocess.run([sys.executable, "-m", "hetpg.commands.plot", "model-error",
                           str(run), "--out", str(tmp_path / "f.png")],
                          capture_output=True, cwd=OUTSIDE, text=True, timeout=120)
    assert plot.returncode == 2 and "metrics.csv" in plot.stderr
    assert not (tmp_path / "f.png").exists()


# 7. One line naming the file, never a traceback ----------------------------------------------

def _copy_run(source, target):
    shutil.copytree(source, target)
    (target / runs.LOCK).unlink(missing_ok=True)
    return target


def test_damaged_files_give_one_line_naming_them(tmp_path, reference):
    run = _copy_run(reference, tmp_path / "run")
    (run / runs.CHECKPOINT).write_bytes(os.urandom(500))
    result = train("--out", run, "--resume")
    assert result.returncode == 2 and "checkpoint.npz: not a run checkpoint" in result.stderr
    run = _copy_run(reference, tmp_path / "run2")
    config = json.loads((run / runs.CONFIG).read_text())
    (run / runs.CONFIG).write_text(json.dumps({**config, "beta": "abc"}))
    result = train("--out", run, "--resume")
    assert result.returncode == 2 and "config.json: beta: expected" in result.stderr
    run = _copy_run(reference, tmp_path / "run3")
    (run / runs.POLICIES).write_bytes((reference / runs.POLICIES).read_bytes()[:100])
    with pytest.raises(runs.RunDirectoryError, match="policies.npz: not a policy history"):
        runs.read_policy_history(run)
    (run / runs.POLICY).write_bytes(os.urandom(300))
    with pytest.raises(runs.RunDirectoryError, match="policy.npz: not a saved policy"):
        runs.read_policy(run)
    render = subprocess.run([sys.executable, "-m", "hetpg.commands.render", "--run", str(run),
                             "--out", str(tmp_path / "v.gif")], capture_output=True,
                            cwd=OUTSIDE, text=True,
                            timeout=120)
    assert render.returncode == 2 and "policy.npz: not a saved policy" in render.stderr
    for result in (render,):
        assert "Traceback" not in result.stderr


def test_bad_out_paths_give_one_line(tmp_path):
    file = tmp_path / "file"
    file.write_text("x")
    result = train("--out", file, *ARGS)
    assert result.returncode == 2 and "exists and is not a directory" in result.stderr
    result = train("--out", file / "run", *ARGS)  # a path through a file
    assert result.returncode == 1 and result.stderr.startswith("hetpg-train: error: --out")
    assert str(file) in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.stderr


# 8. Nothing written, renamed or deleted through a link ----------------------------------------

def _files(folder):
    """{relative path: bytes} of every file under `folder`, links not followed."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def _train_here(capsys, *args):
    """hetpg-train in this process: (exit code, stderr)."""
    from hetpg.commands.train import main
    try:
        code = main([str(a) for a in args])
    except SystemExit as exit:
        code = exit.code
    return code, capsys.readouterr().err


def _one_line_naming(stderr, link):
    lines = stderr.strip().splitlines()
    assert "Traceback" not in stderr and lines[-1].startswith("hetpg-train: error: "), stderr
    assert f"{link} is a link inside" in lines[-1], stderr


@pytest.fixture
def victim(tmp_path):
    """A folder outside the run whose files must survive: a thesis and a folder of logs with a
    temporary file of the kind resume deletes in a run."""
    folder = tmp_path / "victim"
    (folder / "logs").mkdir(parents=True)
    (folder / "thesis.txt").write_text("four years of work\n")
    (folder / "logs" / ".notes.txt.abcd1234.tmp").write_text("not a hetpg temporary\n")
    return folder


RUN_ENTRIES = [runs.CONFIG, runs.METRICS, runs.POLICY, runs.POLICIES, runs.CHECKPOINT,
               f"{runs.TRANSITIONS}/update-0001.npz", runs.LOCK, runs.TRANSITIONS]


@pytest.mark.parametrize("entry", RUN_ENTRIES)
def test_resume_refuses_a_linked_file_or_folder_of_the_run(tmp_path, reference, victim,
                                                           capsys, entry):
    run = _copy_run(reference, tmp_path / "run")
    link = run / entry
    if entry == runs.LOCK:
        target = victim / "thesis.txt"
        link.unlink(missing_ok=True)
    elif entry == runs.TRANSITIONS:
        target = victim / "logs"  # a folder a followed link would work in: the run's logs
        for log in link.iterdir():
            shutil.move(log, target / log.name)
        link.rmdir()
    else:
        target = victim / "logs" / link.name  # a file a followed link would read
        shutil.move(link, target)
    link.symlink_to(target)
    before = _files(victim)
    code, stderr = _train_here(capsys, "--out", run, "--resume", "--updates", "3")
    assert _files(victim) == before  # nothing written into, or deleted from, the victim
    assert code == 2, stderr
    _one_line_naming(stderr, run / entry)


def test_resume_refuses_a_lock_hard_linked_to_another_file(tmp_path, reference, victim,
                                                           capsys):
    run = _copy_run(reference, tmp_path / "run")
    os.link(victim / "thesis.txt", run / runs.LOCK)  # written in place, it would change both
    code, stderr = _train_here(capsys, "--out", run, "--resume")
    assert (victim / "thesis.txt").read_text() == "four years of work\n"
    assert code == 2
    _one_line_naming(stderr, run / runs.LOCK)


def test_a_linked_temporary_is_removed_not_followed(tmp_path, reference, victim, capsys):
    run = _copy_run(reference, tmp_path / "run")
    (run / ".checkpoint.npz.abcd1234.tmp").symlink_to(victim / "thesis.txt")
    (run / runs.TRANSITIONS / ".update-0001.npz.abcd1234.tmp").symlink_to(victim / "logs")
    before = _files(victim)
    code, stderr = _train_here(capsys, "--out", run, "--resume")
    assert code == 0, stderr
    assert _files(victim) == before
    assert not list(run.glob(".*.tmp")) and not list((run / runs.TRANSITIONS).glob(".*.tmp"))


def test_create_refuses_a_linked_creation_lock(tmp_path, victim, capsys):
    parent = tmp_path / "runs"
    parent.mkdir()
    (parent / ".run.lock").symlink_to(victim / "thesis.txt")
    code, stderr = _train_here(capsys, "--out", parent / "run", *ARGS)
    assert (victim / "thesis.txt").read_text() == "four years of work\n"
    assert code == 2
    _one_line_naming(stderr, parent / ".run.lock")
    assert not (parent / "run").exists()


def test_create_leaves_a_linked_creation_folder_and_its_target_alone(tmp_path, victim,
                                                                      capsys):
    parent = tmp_path / "runs"
    parent.mkdir()
    (parent / ".run.abcd1234.creating").symlink_to(victim / "logs")  # looks like a killed one
    before = _files(victim)
    code, stderr = _train_here(capsys, "--out", parent / "run", *ARGS)
    assert code == 0, stderr
    assert _files(victim) == before


def test_a_run_directory_given_as_a_link_is_the_users_choice(tmp_path, reference, capsys):
    run = _copy_run(reference, tmp_path / "real")
    (tmp_path / "alias").symlink_to(run)
    code, stderr = _train_here(capsys, "--out", tmp_path / "alias", "--resume", "--updates", "3")
    assert code == 0, stderr
    assert len(runs.read_metrics(run)["update"]) == 4


def test_writes_never_follow_a_linked_folder_even_after_the_check(tmp_path, reference, victim):
    """The writers themselves walk to their file without following a link (a folder swapped
    for a link after resume's check is refused, not followed)."""
    run = runs.Run.resume(_copy_run(reference, tmp_path / "run"), {"updates": 3})
    try:
        shutil.rmtree(run.path / runs.TRANSITIONS)
        (run.path / runs.TRANSITIONS).symlink_to(victim / "logs")
        before = _files(victim)
        with pytest.raises(ValueError, match="transitions is a link inside"):
            run.step()
        assert _files(victim) == before
    finally:
        run.close()


def test_a_new_run_given_as_a_link_to_an_empty_directory_is_made_there(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "empty")
    code, stderr = _train_here(capsys, "--out", tmp_path / "alias", *ARGS)
    assert code == 0, stderr
    assert (tmp_path / "alias").is_symlink() and runs.is_run(tmp_path / "empty")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["alias", "empty"]


@pytest.mark.parametrize("entry", [runs.METRICS, runs.CHECKPOINT, runs.LOCK, runs.TRANSITIONS,
                                   f"{runs.TRANSITIONS}/update-0002.npz"])
def test_resume_refuses_a_folder_in_a_files_place_before_writing(tmp_path, reference, capsys,
                                                                entry):
    run = _copy_run(reference, tmp_path / "run")
    if entry == runs.TRANSITIONS:
        shutil.rmtree(run / entry)
        (run / entry).write_text("a file")
    else:
        (run / entry).unlink(missing_ok=True)
        (run / entry).mkdir()
    before = _files(run)
    code, stderr = _train_here(capsys, "--out", run, "--resume", "--updates", "3")
    assert code == 2 and f"{run / entry}: a " in stderr.strip().splitlines()[-1], stderr
    assert _files(run) == before


@pytest.mark.parametrize("seed", [1, 5])
def test_a_trust_rule_run_resumes_to_the_numbers_of_an_uninterrupted_one(tmp_path, seed):
    # The trust radius, the cold-refit flag and the verification return are rebuilt from the
    # checkpoint's rows (hetpg.pg.Trainer.restore), not kept in memory only. A max step of 1
    # makes seed 1 take a verified step at update 1 and find garbage models from update 2 on
    # (a smaller radius, cold refits), and seed 5 have its steps of updates 1 and 4 refuted by
    # the verification episode (whose return, computed once, must survive the resume at 2).
    trust = [*ARGS[:4], "--seed", str(seed), "--n-samples", "10", "--max-iter", "2",
             "--step-rule", "trust", "--line-search", "3", "--max-step", "1", "--verify",
             "--momentum", "0"]
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    assert train("--out", whole, *trust, "--updates", "4").returncode == 0
    assert train("--out", parts, *trust, "--updates", "1").returncode == 0
    for updates in (2, 4):
        assert train("--out", parts, "--resume", "--updates", updates).returncode == 0
    assert_same(whole, parts)
    metrics = runs.read_metrics(whole)
    if seed == 1:
        assert metrics["step_verified"][1] == 1 and metrics["step_garbage"][2] == 1
        assert metrics["trust_radius"][2] < metrics["trust_radius"][1]
    else:
        assert metrics["step_verified"][1] == 0 and metrics["step_accepted"][4] == 1
        assert metrics["verify_episodes"][4] == 1  # the current policy's return was known


def test_the_averaged_direction_resumes_from_the_checkpoint(tmp_path):
    # --momentum: the search direction averages this update's unit gradient with the ones
    # before, so it is state the checkpoint must keep; a resumed run repeats the whole one,
    # and one resumed with that state removed does not (the test can fail both ways).
    args = [*ARGS[:4], "--seed", "0", "--n-samples", "10", "--max-iter", "2",
            "--max-step", "0.05", "--momentum", "0.8"]
    whole, parts, lost = tmp_path / "whole", tmp_path / "parts", tmp_path / "lost"
    assert train("--out", whole, *args, "--updates", "4").returncode == 0
    assert train("--out", parts, *args, "--updates", "2").returncode == 0
    with np.load(parts / runs.CHECKPOINT) as checkpoint:
        assert checkpoint["direction"].shape == (8,)
        arrays = {k: checkpoint[k] for k in checkpoint.files if k != "direction"}
    shutil.copytree(parts, lost)
    np.savez(lost / runs.CHECKPOINT, **arrays)
    for run in (parts, lost):
        assert train("--out", run, "--resume", "--updates", 4).returncode == 0
    assert_same(whole, parts)
    accepted = runs.read_metrics(whole)["step_accepted"]
    assert accepted[3:].sum() >= 1  # a step after the resume, along the averaged direction
    assert not np.array_equal(numbers(whole)[1], numbers(lost)[1])
