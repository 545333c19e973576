"""Loads the hetpg MuJoCo plugin library (``hetpg.usbl``, ``hetpg.hydrodynamics``) once.

The library is built by ``pip install`` (setup.py) against the pinned mujoco wheel. Before handing
it to ``mujoco.mj_loadPluginLibrary`` we read the version it was compiled against and compare it
with the running mujoco: ``mjpPlugin`` is version specific, so a mismatch is an error here rather
than a crash later. The library also tells each plugin's declared config attributes (the order in
which MuJoCo stores their values in ``model.plugin_attr``) and their defaults: :func:`attributes`.
"""

import ctypes
import pathlib
import threading

import mujoco

# The registered names; models/plugins/hetpg_plugins.h holds the same two strings (checked on load).
USBL_PLUGIN = "hetpg.usbl"
HYDRODYNAMICS_PLUGIN = "hetpg.hydrodynamics"
PLUGIN_NAMES = (USBL_PLUGIN, HYDRODYNAMICS_PLUGIN)

_lock = threading.Lock()
_loaded_path = None
_library = None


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
    global _loaded_path, _library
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
        for function in (handle.hetpg_plugin_attribute, handle.hetpg_plugin_default):
            function.argtypes = (ctypes.c_char_p, ctypes.c_int)
            function.restype = ctypes.c_char_p
        handle.hetpg_plugin_slot.argtypes = (ctypes.c_char_p,)
        handle.hetpg_plugin_slot.restype = ctypes.c_int
        missing = [
            name for name in PLUGIN_NAMES if handle.hetpg_plugin_attribute(name.encode(), 0) is None
        ]
        if missing:
            raise PluginLibraryError(f"{path.name} does not define the plugins {missing}")
        mujoco.mj_loadPluginLibrary(str(path))
        _library = handle
        _loaded_path = path
        return path


def _check_name(plugin: str) -> bytes:
    load()
    if plugin not in PLUGIN_NAMES:
        raise ValueError(f"plugin: expected one of {PLUGIN_NAMES}, got {plugin!r}")
    return plugin.encode()


def slot(plugin: str) -> int:
    """MuJoCo's registry slot of `plugin`: the value ``model.plugin[instance]`` holds for it."""
    return int(_library.hetpg_plugin_slot(_check_name(plugin)))


def attributes(plugin: str) -> tuple[tuple[str, str], ...]:
    """``(name, default)`` of each config attribute of `plugin`, in declared order.

    The declared order is the order of the NUL-terminated values MuJoCo stores for an instance
    from ``model.plugin_attr[model.plugin_attradr[instance]]`` on; an empty value stands for the
    default.
    """
    name = _check_name(plugin)
    result = []
    while (attribute := _library.hetpg_plugin_attribute(name, len(result))) is not None:
        default = _library.hetpg_plugin_default(name, len(result))
        result.append((attribute.decode(), default.decode()))
    return tuple(result)
