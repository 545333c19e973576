"""The suite as Gymnasium environments, through shimmy's dm_control compatibility wrapper.

    import envs, gymnasium
    env = gymnasium.make("hetpg/USV-Navigate-v0")
    observation, info = env.reset(seed=0)

One id per ``envs.ALL_TASKS`` entry (:data:`ENV_IDS`): ``hetpg/Point-Navigate-v0``,
``hetpg/USV-Navigate-v0``, ``hetpg/AUV-Navigate-v0``. Each wraps ``envs.load(domain, task, ...)``
in ``shimmy.DmControlCompatibilityV0``: the observation is a ``spaces.Dict`` of the dm_control
observations, the action a ``spaces.Box`` of the task's action spec, and the episode ends
*truncated* at the task's time limit. A step after the episode ended, or before the first reset,
raises ``gymnasium.error.ResetNeeded`` (the error of Gymnasium's ``OrderEnforcing``): Gymnasium
leaves that step undefined and dm_control would silently start a new episode; wrap the
environment in ``gymnasium.wrappers.Autoreset`` for automatic resets. ``reset(seed=s)`` gives
the task a fresh ``RandomState(s)``, so it starts the episode that ``envs.load(...,
task_kwargs={"random": s})`` starts. ``gymnasium.make`` passes ``task_kwargs``, ``environment_kwargs``, ``render_mode`` and
``render_kwargs`` on to :func:`make`.

``import envs`` calls :func:`register` when Gymnasium is installed (Gymnasium 1.x has no
entry-point plugin discovery); ``gymnasium.make("envs.gym:hetpg/USV-Navigate-v0")`` works without
that import too. Needs the ``gym`` extra: ``pip install "hetpg[gym]"``.
"""

import functools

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
    """The suite's ``envs.load(domain, task, ...)`` as a Gymnasium environment.

    A ``shimmy.DmControlCompatibilityV0`` that refuses a step after the episode ended.
    `render_mode`: None or one of shimmy's modes, "human", "rgb_array", "depth_array" or
    "multi_camera"; `render_kwargs` go to ``physics.render`` (``height``, ``width``,
    ``camera_id``, e.g. ``"tracking"``).
    """
    env_class = _env_class()
    modes = env_class.metadata["render_modes"]
    # shimmy only asserts, which says nothing of the argument.
    if render_mode is not None and render_mode not in modes:
        raise ValueError(
            f"render_mode={render_mode!r} is not supported: use None or one of "
            f"{', '.join(map(repr, modes))}"
        )
    env = envs.load(domain, task, task_kwargs=task_kwargs, environment_kwargs=environment_kwargs)
    return env_class(env, render_mode=render_mode, render_kwargs=render_kwargs)


@functools.cache
def _env_class():
    """The environment class, defined on first use: shimmy's import opens a display library."""
    try:
        from shimmy import DmControlCompatibilityV0
    except ImportError as error:
        raise ImportError(
            f"Gymnasium environments of the hetpg suite need shimmy: {error}. Install the gym "
            'extra: pip install "hetpg[gym]"'
        ) from error

    class SuiteEnv(DmControlCompatibilityV0):
        """shimmy's wrapper, with the step order of Gymnasium's contract enforced."""

        # None before the first reset, else the flag that ended the episode (or "").
        _ended_by = None

        def reset(self, *, seed=None, options=None):
            observation, info = super().reset(seed=seed, options=options)
            self._ended_by = ""
            return observation, info

        def step(self, action):
            if self._ended_by is None:
                raise gymnasium.error.ResetNeeded(
                    "Cannot call env.step() before calling env.reset()"
                )
            if self._ended_by:
                raise gymnasium.error.ResetNeeded(
                    f"Cannot call env.step() after the episode ended ({self._ended_by}): call "
                    "env.reset() to start the next one, or wrap the environment in "
                    "gymnasium.wrappers.Autoreset"
                )
            observation, reward, terminated, truncated, info = super().step(action)
            if terminated or truncated:
                self._ended_by = "terminated" if terminated else "truncated at the time limit"
            return observation, reward, terminated, truncated, info

    return SuiteEnv


def register():
    """Registers every id of :data:`ENV_IDS` with Gymnasium; ids already registered are kept."""
    for (domain, task), env_id in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id, entry_point=f"{__name__}:make", kwargs={"domain": domain, "task": task}
            )


register()
