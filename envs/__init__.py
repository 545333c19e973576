"""hetpg's suite of marine robots, loaded the way dm_control loads its suite.

    import envs
    env = envs.load("usv", "navigate", task_kwargs={"random": 0})

Importing ``envs`` registers the C plugins ``hetpg.usbl`` and ``hetpg.hydrodynamics`` with MuJoCo
(once). ``envs.ALL_TASKS`` lists every ``(domain, task)`` pair.
"""

import os

# dm_control chooses its OpenGL backend on import; with no display, EGL (Mesa's llvmpipe on a
# CPU-only machine) is the one that works. An explicit MUJOCO_GL always wins.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

from envs import _plugins  # noqa: E402

_plugins.load()

from envs import auv, point, usv  # noqa: E402  (the plugins must be registered first)

_DOMAINS = {"point": point, "usv": usv, "auv": auv}

ALL_TASKS = tuple(
    sorted((domain, task) for domain, module in _DOMAINS.items() for task in module.SUITE)
)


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
