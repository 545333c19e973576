"""Process-wide settings, chosen once by an entry point (a command, a script, the tests).

Library modules change no global state on import; whoever starts the process calls
:func:`configure` before numpy, mujoco or matplotlib are first imported:

* ``OPENBLAS_NUM_THREADS=1``: on a 2-core machine two BLAS threads make a GP evidence
  evaluation 2.4x slower, and the tests ~15x slower while another process holds the other core
  (docs/notes/gp.md).
* ``MUJOCO_GL=egl`` when there is no display: mujoco chooses its OpenGL backend on import, and
  EGL (Mesa's llvmpipe on a CPU-only machine) is the one that works offscreen there.
* ``MPLBACKEND=Agg``: figures are written to files, never shown.

Each is a default: a value the user already set wins.
"""

import os


def configure(environ=None):
    """Sets the defaults above in `environ` (default ``os.environ``); returns it."""
    environ = os.environ if environ is None else environ
    environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    if "MUJOCO_GL" not in environ and not environ.get("DISPLAY"):
        environ["MUJOCO_GL"] = "egl"
    environ.setdefault("MPLBACKEND", "Agg")
    return environ
