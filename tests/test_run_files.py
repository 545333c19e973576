"""The schema of every run file (hetpg.run_files): a tampered or damaged file is refused with
one line naming it, before anything of the run is written and before a member declaring more
data than the config allows is read."""

import io
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import zipfile

import numpy as np
import pytest

from hetpg import files, runs
from hetpg.commands import train as train_command
from hetpg.data import Transitions
from hetpg.pg import Config

OUTSIDE = tempfile.gettempdir()  # subprocesses import the installed package (test_runs.py)
TINY = dict(domain="point", trajectories=2, updates=2, seed=3, n_samples=10, max_iter=2)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A finished 2-update run, its lock released."""
    path = tmp_path_factory.mktemp("reference") / "run"
    with runs.Run.create(path, Config(**TINY)) as run:
        while not run.done:
            run.step()
    return path


def copy_run(reference, target):
    shutil.copytree(reference, target)
    return target


def snapshot(path):
    """{relative path: bytes} of every file under `path` (the lock's pid left out)."""
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*"))
            if p.is_file() and p.name != runs.LOCK}


def rewrite(file, **changes):
    """Rewrites the .npz `file` with np.savez, members replaced (None: removed)."""
    with np.load(file) as data:
        arrays = {k: data[k] for k in data.files}
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    np.savez(file, **arrays)


def with_meta(file, change):
    with np.load(file) as data:
        meta = json.loads(str(data["meta"]))
    change(meta)
    rewrite(file, meta=np.array(json.dumps(meta)))


def declaring(file, member, shape, dtype="<f8"):
    """Replaces `member` of the .npz `file` by a header declaring `shape` of `dtype` over a few
    bytes of data (what a tampered archive can claim)."""
    with zipfile.ZipFile(file) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": dtype, "fortran_order": False, "shape": shape})
    members[member + ".npy"] = header.getvalue() + b"\0" * 64  # the header holds the magic
    with zipfile.ZipFile(file, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)


def resume_cli(run, capsys, *extra):
    """hetpg-train --resume in this process: (exit code, stderr)."""
    try:
        code = train_command.main(["--out", str(run), "--resume", *extra])
    except SystemExit as exit:
        code = exit.code
    return code, capsys.readouterr().err


def assert_one_line(stderr, *words):
    assert "Traceback" not in stderr
    lines = [line for line in stderr.strip().splitlines() if line.startswith("hetpg-")]
    assert len(lines) == 1, stderr
    for word in words:
        assert word in lines[0], stderr


TAMPERED = {
    "params as strings": lambda f: rewrite(f, params=np.load(f)["params"].astype(str)),
    "params as int64": lambda f: rewrite(f, params=np.load(f)["params"].astype(np.int64)),
    "params a matrix": lambda f: rewrite(f, params=np.load(f)["params"][None]),
    "params missing": lambda f: rewrite(f, params=None),
    "params not history's last row": lambda f: rewrite(f, params=np.load(f)["params"] + 1e-3),
    "meta.rows cut to 2": lambda f: with_meta(f, lambda m: m.update(rows=m["rows"][:2])),
    "meta.rows renumbered": lambda f: with_meta(
        f, lambda m: m["rows"][1].update(update=4)),
    "meta.update 99": lambda f: with_meta(f, lambda m: m.update(update=99)),
    "meta.update -1": lambda f: with_meta(f, lambda m: m.update(update=-1)),
    "meta.update a string": lambda f: with_meta(f, lambda m: m.update(update="2")),
    "meta.config not an object": lambda f: with_meta(f, lambda m: m.update(config=[1])),
    "meta a list": lambda f: rewrite(f, meta=np.array("[]")),
    "meta nested 100000 deep": lambda f: rewrite(f, meta=np.array("[" * 100000 + "]" * 100000)),
    "history cut to 2 rows": lambda f: rewrite(f, history=np.load(f)["history"][:2]),
    "history of the wrong width": lambda f: rewrite(f, history=np.load(f)["history"][:, :-1]),
    "history as float32": lambda f: rewrite(f, history=np.load(f)["history"].astype(np.float32)),
    "data rows without accumulate": lambda f: rewrite(
        f, **{"data:states": np.zeros((3, 4))}),
    "f_hyperparameters 1e308": lambda f: rewrite(
        f, **{"model:f_hyperparameters": np.full_like(np.load(f)["model:f_hyperparameters"],
                                                      1e308)}),
    "f_hyperparameters 50 (finite, outside the box)": lambda f: rewrite(
        f, **{"model:f_hyperparameters": np.full_like(np.load(f)["model:f_hyperparameters"],
                                                      50.0)}),
    "model X of another width": lambda f: rewrite(
        f, **{"model:X": np.load(f)["model:X"][:, :-1]}),
    "model array missing": lambda f: rewrite(f, **{"model:z": None}),
    "an unexpected member": lambda f: rewrite(f, extra=np.zeros(3)),
    "an object member": lambda f: rewrite(f, extra=np.array([None], dtype=object)),
    "a member declaring 1e11 float64": lambda f: declaring(f, "data:states",
                                                           (10**11 // 4, 4)),
    "history declaring 1e11 float64": lambda f: declaring(f, "history", (10**11 // 8, 8)),
}


@pytest.mark.parametrize("tamper", TAMPERED, ids=list(TAMPERED))
def test_a_tampered_checkpoint_is_refused_before_anything_is_written(
        tmp_path, reference, capsys, tamper):
    run = copy_run(reference, tmp_path / "run")
    TAMPERED[tamper](run / runs.CHECKPOINT)
    before = snapshot(run)
    code, stderr = resume_cli(run, capsys, "--updates", "4")
    assert code == 2, stderr
    assert_one_line(stderr, str(run / runs.CHECKPOINT))
    assert snapshot(run) == before  # nothing written, nothing repaired from a bad checkpoint


def test_an_untampered_copy_resumes(tmp_path, reference, capsys):
    """The control: the same copy, untouched, resumes and extends."""
    run = copy_run(reference, tmp_path / "run")
    code, stderr = resume_cli(run, capsys, "--updates", "3")
    assert code == 0, stderr
    assert len(runs.read_metrics(run)["update"]) == 4


def test_a_member_declaring_1e11_float64_is_refused_unread(tmp_path, reference):
    """745 GiB declared: refused from the header (the file holds 64 bytes of data)."""
    file = tmp_path / "log.npz"
    shutil.copy(runs.transition_file(reference, 1), file)
    declaring(file, "states", (10**11 // 4, 4))
    with pytest.raises(files.FileFormatError, match="'states'"):
        Transitions.load(file)
    with files.NpzArchive(runs.transition_file(reference, 1)) as archive:
        with pytest.raises(files.FileFormatError, match="expected float64 of shape"):
            archive.check("states", "f", (range(0, 10), 4))


@pytest.mark.parametrize("member, value", [
    ("states", np.zeros((40, 3))), ("episode", np.zeros(40)), ("rewards", np.zeros(39)),
    ("actions", np.zeros((40, 2), dtype=np.float32)), ("true_next", None)])
def test_a_damaged_transition_log_is_named(tmp_path, reference, member, value):
    run = copy_run(reference, tmp_path / "run")
    rewrite(runs.transition_file(run, 1), **{member: value})
    with pytest.raises(runs.RunDirectoryError, match="update-0001.npz: not a transition log"):
        runs.read_transitions(run, 1)


def test_transition_logs_longer_than_the_config_allows_are_refused(tmp_path, reference):
    run = copy_run(reference, tmp_path / "run")
    with np.load(runs.transition_file(run, 1)) as data:
        doubled = {k: np.concatenate([data[k], data[k]]) for k in data.files}
    np.savez(runs.transition_file(run, 1), **doubled)  # 80 rows; 2 x (20 + 1) allowed
    with pytest.raises(runs.RunDirectoryError, match="update-0001.npz"):
        runs.read_transitions(run, 1)


def test_resume_repairs_a_transition_log_that_breaks_its_schema(tmp_path, reference, capsys):
    run = copy_run(reference, tmp_path / "run")
    declaring(runs.transition_file(run, 2), "states", (10**11 // 4, 4))
    code, stderr = resume_cli(run, capsys)
    assert code == 0, stderr
    np.testing.assert_array_equal(runs.read_transitions(run, 2).states,
                                  runs.read_transitions(reference, 2).states)


# The policy files, through their readers and through render and plot ---------------------

POLICY_TAMPERED = {
    "params of another length": lambda f: rewrite(f, params=np.zeros(7)),
    "params as strings": lambda f: rewrite(f, params=np.load(f)["params"].astype(str)),
    "params declaring 1e11 float64": lambda f: declaring(f, "params", (10**11,)),
    "spec a list": lambda f: rewrite(f, spec=np.array("[]")),
    "spec nested 100000 deep": lambda f: rewrite(f, spec=np.array("[" * 100000 + "]" * 100000)),
    "spec's params not params": lambda f: rewrite(f, params=np.load(f)["params"] + 1.0),
    "spec missing": lambda f: rewrite(f, spec=None),
}


@pytest.mark.parametrize("tamper", POLICY_TAMPERED, ids=list(POLICY_TAMPERED))
def test_a_tampered_policy_is_named(tmp_path, reference, tamper):
    run = copy_run(reference, tmp_path / "run")
    POLICY_TAMPERED[tamper](run / runs.POLICY)
    with pytest.raises(runs.RunDirectoryError, match="policy.npz"):
        runs.read_policy(run)


HISTORY_TAMPERED = {
    "cut to 2 rows": lambda f: rewrite(f, params=np.load(f)["params"][:2]),
    "of the wrong width": lambda f: rewrite(f, params=np.load(f)["params"][:, :-1]),
    "as int64": lambda f: rewrite(f, params=np.load(f)["params"].astype(np.int64)),
    "declaring 1e11 float64": lambda f: declaring(f, "params", (10**11 // 8, 8)),
    "more rows than updates": lambda f: rewrite(f, params=np.zeros((9, 8))),
}


@pytest.mark.parametrize("tamper", HISTORY_TAMPERED, ids=list(HISTORY_TAMPERED))
def test_a_tampered_policy_history_is_named(tmp_path, reference, tamper):
    run = copy_run(reference, tmp_path / "run")
    HISTORY_TAMPERED[tamper](run / runs.POLICIES)
    with pytest.raises(runs.RunDirectoryError, match="policies.npz"):
        runs.read_policy_history(run)


ADDRESS_SPACE = 8 * 2**30  # a 745 GiB allocation fails under it, as on a machine without it


def _limited():
    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE, ADDRESS_SPACE))


def _command(module, *args):
    """hetpg.commands.<module> in a process whose address space is bounded: an array a header
    declares is refused before it is allocated, or the allocation fails."""
    return subprocess.run([sys.executable, "-m", module, *map(str, args)],
                          capture_output=True, text=True, cwd=OUTSIDE, timeout=300,
                          preexec_fn=_limited)


def test_resume_render_and_plot_refuse_1e11_declared_in_one_line(tmp_path, reference):
    run = copy_run(reference, tmp_path / "run0")
    declaring(run / runs.CHECKPOINT, "data:states", (10**11 // 4, 4))
    resume = _command("hetpg.commands.train", "--out", run, "--resume")
    assert resume.returncode == 2, resume.stderr
    assert_one_line(resume.stderr, "checkpoint.npz", "data:states")
    run = copy_run(reference, tmp_path / "run")
    declaring(run / runs.POLICY, "params", (10**11,))
    render = _command("hetpg.commands.render", "--run", run, "--out", tmp_path / "v.gif")
    assert render.returncode == 2, render.stderr
    assert_one_line(render.stderr, "policy.npz")
    run = copy_run(reference, tmp_path / "run2")
    declaring(run / runs.POLICIES, "params", (10**11 // 8, 8))
    plot = _command("hetpg.commands.plot", "trajectories", run, "--out", tmp_path / "f.png")
    assert plot.returncode == 2, plot.stderr
    assert_one_line(plot.stderr, "policies.npz")
    assert not (tmp_path / "f.png").exists()


def test_plot_refuses_a_history_one_row_short(tmp_path, reference):
    """What a checkpoint whose history was cut wrote before: a policies.npz one row short."""
    run = copy_run(reference, tmp_path / "run")
    rewrite(run / runs.POLICIES, params=np.load(run / runs.POLICIES)["params"][:2])
    plot = _command("hetpg.commands.plot", "trajectories", run, "--out", tmp_path / "f.png")
    assert plot.returncode == 2, plot.stderr
    assert_one_line(plot.stderr, "policies.npz", "2 policies for the 3 rows")


CONFIG_DAMAGED = {
    "nested 100000 deep": "[" * 100000 + "]" * 100000,
    "a list": "[]",
    "an unknown setting": json.dumps({"domain": "point", "colour": 1}),
    "a bad value": json.dumps({"domain": "point", "trajectories": "two", "updates": 2}),
    "an unknown domain": json.dumps({"domain": "mars", "trajectories": 2, "updates": 2}),
}


@pytest.mark.parametrize("damage", CONFIG_DAMAGED, ids=list(CONFIG_DAMAGED))
def test_a_damaged_config_is_one_line_in_resume_and_render(tmp_path, reference, capsys, damage):
    run = copy_run(reference, tmp_path / "run")
    (run / runs.CONFIG).write_text(CONFIG_DAMAGED[damage])
    code, stderr = resume_cli(run, capsys)
    assert code == 2
    assert_one_line(stderr, "config.json")
    with pytest.raises(runs.RunDirectoryError, match="config.json"):
        runs.read_policy(run)  # render's reader


def test_a_model_state_inside_every_bound_that_cannot_predict_is_refused(tmp_path, reference,
                                                                          capsys):
    """z_mean 1e300 (finite, no box bounds it) overflows the predicted noise: one line at
    resume, not a traceback from the update's rollouts."""
    run = copy_run(reference, tmp_path / "run")
    rewrite(run / runs.CHECKPOINT, **{"model:z_mean": np.full(4, 1e300)})
    before = snapshot(run)
    code, stderr = resume_cli(run, capsys, "--updates", "3")
    assert code == 2, stderr
    assert_one_line(stderr, "checkpoint.npz", "does not predict")
    assert snapshot(run) == before


@pytest.mark.parametrize("member, value", [
    ("episode", np.full(40, 7, dtype=np.int64)), ("rewards", np.full(40, np.nan))])
def test_a_transition_log_with_impossible_values_is_refused(tmp_path, reference, member, value):
    run = copy_run(reference, tmp_path / "run")
    rewrite(runs.transition_file(run, 1), **{member: value})
    with pytest.raises(runs.RunDirectoryError, match="update-0001.npz: not a transition log"):
        runs.read_transitions(run, 1)


@pytest.mark.parametrize("model", ["het", "gp"])
@pytest.mark.parametrize("accumulate", [False, True])
def test_every_kind_of_checkpoint_passes_its_schema(tmp_path, model, accumulate):
    """The schema is not stricter than the writer: both models, with and without kept data,
    at update 0 and after updates."""
    config = Config(**{**TINY, "model": model, "accumulate": accumulate})
    with runs.Run.create(tmp_path / "run", config) as run:
        assert runs.read_checkpoint(run.path)["model"] is None
        run.step()
        run.step()
        state = runs.read_checkpoint(run.path)
    assert state["update"] == 2 and len(state["data"]) == (80 if accumulate else 0)
    np.testing.assert_array_equal(state["params"], run.trainer.policy.params)
    runs.Run.resume(tmp_path / "run", {"updates": 3}).close()
