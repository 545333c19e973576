"""scripts/studies/: every measuring script imports (public names only) without running, and
answers --help; the measurements themselves are the notes' (docs/notes/README.md)."""

import importlib.util
import pathlib
import subprocess
import sys

import pytest

STUDIES = sorted((pathlib.Path(__file__).resolve().parent.parent / "scripts" / "studies")
                 .glob("*.py"))


def test_there_are_studies():
    assert {s.stem for s in STUDIES} >= {"fig3a_diagnose", "fig3a_summary", "refit_chain"}


@pytest.mark.parametrize("study", STUDIES, ids=lambda s: s.stem)
def test_study_imports_without_running(study, capsys):
    spec = importlib.util.spec_from_file_location(f"study_{study.stem}", study)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert capsys.readouterr().out == ""  # nothing measured on import
    assert callable(module.main) and callable(module.parser)
    doc = module.__doc__
    assert "docs/" in doc and f"scripts/studies/{study.name}" in doc  # what it feeds, how to run


@pytest.mark.parametrize("study", STUDIES, ids=lambda s: s.stem)
def test_study_answers_help(study):
    result = subprocess.run([sys.executable, str(study), "--help"], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"usage: {study.name}")
