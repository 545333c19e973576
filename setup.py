"""Builds the hetpg MuJoCo plugin library against the installed mujoco wheel.

The library is an ordinary shared object (not a Python extension module) that MuJoCo loads with
``mujoco.mj_loadPluginLibrary``. It links with ``-l:libmujoco.so.<version>`` and no rpath, so it
records the exact soname as NEEDED and resolves against the copy that ``import mujoco`` already
loaded (measured: docs/notes/envs.md); nothing in it depends on the path of the isolated build
environment.
"""

import importlib.metadata
import importlib.util
import pathlib

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


def _mujoco_dir() -> pathlib.Path:
    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("building hetpg needs the mujoco wheel (pinned in pyproject.toml)")
    return pathlib.Path(next(iter(spec.submodule_search_locations)))


class BuildPluginLibrary(build_ext):
    def build_extensions(self):
        mujoco_dir = _mujoco_dir()
        version = importlib.metadata.version("mujoco")
        library = mujoco_dir / f"libmujoco.so.{version}"
        if not library.exists():
            raise RuntimeError(f"mujoco {version} wheel has no {library.name} in {mujoco_dir}")
        for ext in self.extensions:
            ext.include_dirs.append(str(mujoco_dir / "include"))
            ext.extra_link_args += [f"-L{mujoco_dir}", f"-l:{library.name}", "-lm"]
        super().build_extensions()

    def get_export_symbols(self, ext):
        return []  # a MuJoCo plugin library, not a module: no PyInit_ symbol


plugins = pathlib.Path("models/plugins")
setup(
    ext_modules=[
        Extension(
            "envs._hetpg_plugins",
            sources=[str(p) for p in sorted(plugins.glob("*.c"))],
            extra_compile_args=["-std=c11", "-O2", "-Wall", "-Wextra", "-Werror"],
        )
    ],
    cmdclass={"build_ext": BuildPluginLibrary},
)
