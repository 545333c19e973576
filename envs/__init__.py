"""hetpg's suite of marine robots, loaded the way dm_control loads its suite.

    import envs
    env = envs.load("usv", "navigate", task_kwargs={"random": 0})

Importing ``envs`` registers the C plugins ``hetpg.usbl`` and ``hetpg.hydrodynamics`` with MuJoCo
(once) and, when Gymnasium is installed, the suite's Gymnasium ids (``envs.gym``).
``envs.ALL_TASKS`` lists every ``(domain, task)`` pair, ``envs.BENCHMARKING`` those tagged
"benchmarking", as in ``dm_control.suite``. Rendering needs an OpenGL backend chosen by the entry
point before dm_control is first imported (``MUJOCO_GL``, e.g. ``egl`` without a display).
"""

import importlib.util

from envs import _plugins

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
