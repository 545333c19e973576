"""Loads the hetpg MuJoCo plugin library (``hetpg.usbl``, ``hetpg.hydrodynamics``) once.

The library is built by ``pip install`` (setup.py) against the pinned mujoco wheel. Before handing
it to ``mujoco.mj_loadPluginLibrary`` we read the version it was compiled against and compare it
with the running mujoco: ``mjpPlugin`` is version specific, so a mismatch is an error here rather
than a crash later.
"""

import ctypes
import pathlib
import threading

import mujoco

PLUGIN_NAMES = ("hetpg.usbl", "hetpg.hydrodynamics")

_lock = threading.Lock()
_loaded_path = None


class PluginLibraryError(RuntimeError):
    """The plugin library is missing or was built for another MuJoCo."""


def library_path() -> pathlib.Path:
    """Path of the built plugin library next to this package."""
    here = pathlib.Path(__file__).resolve().parent
    candidates = sorted(here.glob("_hetpg_plugins*.so"))
    if not candidates:
        raise PluginLibraryError(
            f"the hetpg plugin library is not built (no _hetpg_plugins*.so in {here}); "
            "install the project with `pip install .` (or `pip install -e .`), which compiles "
            "models/plugins/*.c against the pinned mujoco wheel"
        )
    return candidates[0]


def _version_string(header: int) -> str:
    # mjVERSION_HEADER encodes major*1000000 + minor*1000 + patch (4000001 -> 4.0.1).
    return f"{header // 1000000}.{header // 1000 % 1000}.{header % 1000}"


def load() -> pathlib.Path:
    """Registers the plugins with MuJoCo; later calls are no-ops. Returns the library path."""
    global _loaded_path
    with _lock:
        if _loaded_path is not None:
            return _loaded_path
        path = library_path()
        running = mujoco.mj_version()
        try:
            # RTLD_LOCAL: the library's NEEDED libmujoco.so.<version> resolves to the copy the
            # mujoco bindings loaded, only if the versions agree.
            handle = ctypes.CDLL(str(path))
        except OSError as error:
            raise PluginLibraryError(
                f"cannot load {path.name} with mujoco {mujoco.__version__}: {error}. The library "
                "was built against another mujoco version; reinstall hetpg (`pip install .`) "
                "with the mujoco version pinned in pyproject.toml"
            ) from error
        built = handle.hetpg_mujoco_version_header()
        if built != running:
            raise PluginLibraryError(
                f"{path.name} was built against MuJoCo {_version_string(built)} but mujoco "
                f"{_version_string(running)} is running; reinstall hetpg (`pip install .`)"
            )
        mujoco.mj_loadPluginLibrary(str(path))
        _loaded_path = path
        return path
