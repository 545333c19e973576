"""hetpg's suite of marine robots, loaded the way dm_control loads its suite.

    import envs
    env = envs.load("usv", "navigate", task_kwargs={"random": 0})

Importing ``envs`` registers the C plugins ``hetpg.usbl`` and ``hetpg.hydrodynamics`` with MuJoCo
(once) and, when Gymnasium is installed, the suite's Gymnasium ids (``envs.gym``).
``envs.ALL_TASKS`` lists every ``(domain, task)`` pair, ``envs.BENCHMARKING`` those tagged
"benchmarking", as in ``dm_control.suite``.

Rendering uses the OpenGL backend dm_control chooses when it is first imported: ``MUJOCO_GL``
if the entry point set it (``egl`` without a display), else the first of GLFW > EGL > OSMesa
that starts. ``envs`` sets no environment variable; it only makes a GLFW that cannot start
count as not starting (``_import_dm_control_rendering``).
"""

import importlib.util
import os
import sys


def _import_dm_control_rendering():
    """Imports ``dm_control._render`` (where dm_control picks its OpenGL backend) so that a GLFW
    which cannot start skips to EGL, as dm_control's own order intends, silently.

    Without a display, ``glfw.init()`` does not raise: pyGLFW's default ``ERROR_REPORTING =
    "warn"`` turns the failure into a GLFWError warning on stderr, so dm_control keeps a GLFW
    backend that cannot render, and a plain ``envs.load`` prints "X11: The DISPLAY environment
    variable is missing" though nothing renders. pyGLFW's "raise" for the length of that one
    import (restored after) makes ``glfw.init()`` raise, which dm_control takes as GLFW being
    unavailable. Only when ``MUJOCO_GL`` is unset (an explicit choice stays the user's, warning
    included) and dm_control has not chosen yet; no environment variable is set.
    """
    if "MUJOCO_GL" in os.environ or "dm_control._render" in sys.modules:
        return
    try:
        import glfw
    except ImportError:  # no GLFW library: dm_control skips GLFW on its own
        return
    previous = glfw.ERROR_REPORTING
    glfw.ERROR_REPORTING = "raise"
    try:
        import dm_control._render  # noqa: F401
    finally:
        glfw.ERROR_REPORTING = previous


_import_dm_control_rendering()

from envs import _plugins  # noqa: E402

_plugins.load()

from envs import auv, point, usv  # noqa: E402  (the plugins must be registered first)

_DOMAINS = {"point": point, "usv": usv, "auv": auv}


def _get_tasks(tag):
    """(domain, task) pairs, sorted; only those tagged `tag` unless `tag` is None."""
    return tuple(
        sorted(
            (domain, task)
            for domain, module in _DOMAINS.items()
            for task in (module.SUITE if tag is None else module.SUITE.tagged(tag))
        )
    )


ALL_TASKS = _get_tasks(tag=None)
BENCHMARKING = _get_tasks(tag="benchmarking")


def load(domain_name, task_name, task_kwargs=None, environment_kwargs=None):
    """Returns a ``dm_control.rl.control.Environment`` for `domain_name`/`task_name`.

    `task_kwargs` go to the task factory (``random``: a seed or RandomState, which fixes the start
    states and the USBL noise; ``start``: "fixed" or "uniform"; ``time_limit``).
    `environment_kwargs` go to ``control.Environment``.
    """
    if domain_name not in _DOMAINS:
        raise ValueError(
            f"domain_name: unknown domain {domain_name!r}; known domains: {sorted(_DOMAINS)}"
        )
    suite = _DOMAINS[domain_name].SUITE
    if task_name not in suite:
        raise ValueError(
            f"task_name: domain {domain_name!r} has no task {task_name!r}; "
            f"known tasks: {sorted(suite)}"
        )
    kwargs = dict(task_kwargs or {})
    if environment_kwargs is not None:
        kwargs["environment_kwargs"] = environment_kwargs
    return suite[task_name](**kwargs)


# Gymnasium 1.x discovers no plugins, so an installed Gymnasium learns the ids here.
if importlib.util.find_spec("gymnasium") is not None:
    from envs import gym  # noqa: E402,F401
