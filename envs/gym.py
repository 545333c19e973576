"""The suite as Gymnasium environments, through shimmy's dm_control compatibility wrapper.

    import envs, gymnasium
    env = gymnasium.make("hetpg/USV-Navigate-v0")
    observation, info = env.reset(seed=0)

One id per ``envs.ALL_TASKS`` entry (:data:`ENV_IDS`): ``hetpg/Point-Navigate-v0``,
``hetpg/USV-Navigate-v0``, ``hetpg/AUV-Navigate-v0``. Each wraps ``envs.load(domain, task, ...)``
in ``shimmy.DmControlCompatibilityV0``: the observation is a ``spaces.Dict`` of the dm_control
observations, the action a ``spaces.Box`` of the task's action spec, and the episode ends
*truncated* at the task's time limit. ``reset(seed=s)`` gives the task a fresh
``RandomState(s)``, so it starts the episode that ``envs.load(..., task_kwargs={"random": s})``
starts. ``gymnasium.make`` passes ``task_kwargs``, ``environment_kwargs``, ``render_mode`` and
``render_kwargs`` on to :func:`make`.

``import envs`` calls :func:`register` when Gymnasium is installed (Gymnasium 1.x has no
entry-point plugin discovery); ``gymnasium.make("envs.gym:hetpg/USV-Navigate-v0")`` works without
that import too. Needs the ``gym`` extra: ``pip install "hetpg[gym]"``.
"""

import gymnasium

import envs

NAMESPACE = "hetpg"
_DISPLAY_NAMES = {"point": "Point", "usv": "USV", "auv": "AUV"}

# {(domain, task): Gymnasium id}, one per registered suite task.
ENV_IDS = {
    (domain, task): f"{NAMESPACE}/{_DISPLAY_NAMES[domain]}-{task.capitalize()}-v0"
    for domain, task in envs.ALL_TASKS
}


def make(domain, task, task_kwargs=None, environment_kwargs=None, render_mode=None,
         render_kwargs=None):
    """``shimmy.DmControlCompatibilityV0`` around ``envs.load(domain, task, ...)``.

    `render_mode`: None, "rgb_array", "depth_array" or "multi_camera"; `render_kwargs` go to
    ``physics.render`` (``height``, ``width``, ``camera_id``, e.g. ``"tracking"``).
    """
    try:
        from shimmy import DmControlCompatibilityV0
    except ImportError as error:
        raise ImportError(
            f"Gymnasium environments of the hetpg suite need shimmy: {error}. Install the gym "
            'extra: pip install "hetpg[gym]"'
        ) from error
    env = envs.load(domain, task, task_kwargs=task_kwargs, environment_kwargs=environment_kwargs)
    return DmControlCompatibilityV0(env, render_mode=render_mode, render_kwargs=render_kwargs)


def register():
    """Registers every id of :data:`ENV_IDS` with Gymnasium; ids already registered are kept."""
    for (domain, task), env_id in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id, entry_point=f"{__name__}:make", kwargs={"domain": domain, "task": task}
            )


register()
