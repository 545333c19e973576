"""The console commands run the same code as scripts/*.py (a wheel install has no scripts/)."""

import pathlib
import shutil
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
BIN = pathlib.Path(sys.executable).parent


@pytest.mark.parametrize("name", ["train", "render", "plot", "reproduce", "baseline"])
def test_console_command_is_the_script(name):
    command = shutil.which(f"hetpg-{name}", path=str(BIN)) or shutil.which(f"hetpg-{name}")
    if command is None:
        pytest.skip(f"hetpg-{name} is not installed (pip install . puts it beside python)")
    installed = subprocess.run([command, "--help"], capture_output=True, text=True, timeout=120)
    script = subprocess.run([sys.executable, str(ROOT / "scripts" / f"{name}.py"), "--help"],
                            capture_output=True, text=True, timeout=120)
    assert installed.returncode == 0 and script.returncode == 0, installed.stderr + script.stderr
    assert installed.stdout.startswith(f"usage: hetpg-{name}")
    assert installed.stdout == script.stdout
