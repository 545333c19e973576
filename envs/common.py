"""Pieces shared by the hetpg suite's domains: model files, the USBL sensor, the navigate task.

Each domain module (``point.py``, ``usv.py``, ``auv.py``) reads top-down like dm_control's suite:
constants, ``get_model_and_assets()``, the tagged ``navigate`` factory, the ``Physics`` subclass,
the ``Task`` subclass. What they share lives here: the asset dictionary of ``models/common``, one
``make_environment`` helper instead of three copies of the factory body, the USBL helpers (the
per-episode reseeding of its noise stream and the noise parameters a model's sensor is configured
with) and the :class:`Navigate` task of the paper (Sec. 3.1).
"""

import collections
import math
import numbers
import pathlib

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from envs import _plugins

# models/ is installed as envs/models (pyproject.toml); in a source checkout it sits beside envs/.
_INSTALLED_MODELS = pathlib.Path(__file__).resolve().parent / "models"
_SOURCE_MODELS = pathlib.Path(__file__).resolve().parent.parent / "models"
MODELS_DIR = _INSTALLED_MODELS if (_INSTALLED_MODELS / "point.xml").exists() else _SOURCE_MODELS

# Sec. 3.1: R(x) = xbar^T Q xbar, Q = -0.1 I on the position error.
REWARD_WEIGHT = -0.1

USBL_SENSOR = "usbl"
GOAL_SITE = "goal"
# Largest seed of the plugin's counter-based stream: seeds are exact integers in a double.
USBL_SEED_LIMIT = 2**53


def navigate_reward(position, goal):
    """Sec. 3.1 reward R = xbar^T Q xbar, Q = -0.1 I, xbar = position - goal.

    position: (..., k), goal: (k,)  ->  (...,). Vectorised: the learner applies this same function
    to model-predicted states.
    """
    error = np.asarray(position, dtype=np.float64) - np.asarray(goal, dtype=np.float64)
    return REWARD_WEIGHT * np.sum(error * error, axis=-1)


def read_model(filename):
    """Returns the text of ``models/<filename>``."""
    return (MODELS_DIR / filename).read_text()


def _read_assets():
    return {
        f"./common/{path.name}": path.read_bytes()
        for path in sorted((MODELS_DIR / "common").iterdir())
        if path.is_file()
    }


ASSETS = _read_assets()


def check_time_limit(time_limit):
    """`time_limit` [s] as a float; ValueError unless it is a number > 0 (inf: endless episodes)."""
    # dm_control compares the step count with time_limit / control_timestep: NaN never ends an
    # episode and a limit <= 0 ends it after one step.
    if (
        isinstance(time_limit, (bool, np.bool_))
        or not isinstance(time_limit, numbers.Real)
        or math.isnan(time_limit)
        or not time_limit > 0
    ):
        raise ValueError(
            f"time_limit: expected a number of seconds > 0 (float('inf') for endless episodes), "
            f"got {time_limit!r}"
        )
    return float(time_limit)


def check_random(random):
    """`random` unchanged if dm_control's ``base.Task`` takes it; ValueError naming it otherwise.

    Accepted: None (fresh entropy), an integer seed in [0, 2**32) or a ``numpy.random.RandomState``
    (the suite's tasks draw through its ``randint``/``uniform``).
    """
    if random is None or isinstance(random, np.random.RandomState):
        return random
    if isinstance(random, numbers.Integral) and not isinstance(random, (bool, np.bool_)):
        if 0 <= random < 2**32:
            return random
    raise ValueError(
        "random: expected None, an integer seed in [0, 2**32) or a numpy.random.RandomState, "
        f"got {random!r}"
    )


def make_environment(physics, task, time_limit, control_timestep, environment_kwargs):
    """One ``control.Environment`` for a domain's factory; `environment_kwargs` override.

    ValueError for a `time_limit` (here or in `environment_kwargs`) that is not a number > 0.
    """
    _plugins.load()
    kwargs = dict(time_limit=time_limit, control_timestep=control_timestep)
    kwargs.update(environment_kwargs or {})
    kwargs["time_limit"] = check_time_limit(kwargs["time_limit"])
    return control.Environment(physics, task, **kwargs)


def usbl_state_address(physics):
    """Index of the USBL instance's [seed, counter] pair in ``physics.data.plugin_state``."""
    model = physics.model
    sensor_id = physics.model.name2id(USBL_SENSOR, "sensor")
    instance = model.sensor_plugin[sensor_id]
    return int(model.plugin_stateadr[instance])


def reseed_usbl(physics, seed):
    """Restarts the USBL noise stream at `seed` (an integer in [0, 2**53)).

    The one supported way to reseed: the plugin keeps [seed, counter] in ``plugin_state`` and
    draws its noise from a hash of both, so writing a new seed and a zero counter after
    ``mj_resetData`` starts a fresh, reproducible stream.
    """
    seed = int(seed)
    if not 0 <= seed < USBL_SEED_LIMIT:
        raise ValueError(f"seed: expected an integer in [0, 2**53), got {seed}")
    address = usbl_state_address(physics)
    physics.data.plugin_state[address] = seed
    physics.data.plugin_state[address + 1] = 0


def _mj_model(model):
    """The ``mujoco.MjModel`` of an MjModel, a dm_control model wrapper or a dm_control Physics."""
    if isinstance(model, mujoco.MjModel):
        return model
    inner = getattr(model, "model", model)  # a Physics holds its model wrapper in .model
    ptr = getattr(inner, "ptr", None)
    if isinstance(ptr, mujoco.MjModel):
        return ptr
    raise TypeError(
        f"model: expected a mujoco.MjModel or a dm_control Physics, got {type(model).__name__}"
    )


def _model_name(model):
    return bytes(model.names).split(b"\0", 1)[0].decode()


def plugin_config(model, instance):
    """{attribute: value text} of plugin instance `instance`, defaults filled in, declared order.

    `model`: a ``mujoco.MjModel`` or a dm_control ``Physics``. MuJoCo stores an instance's config
    as one NUL-terminated value per declared attribute (empty when the XML omits it) from
    ``plugin_attr[plugin_attradr[instance]]`` on; the declared names and defaults come from the
    plugin library itself (:func:`envs._plugins.attributes`).
    """
    model = _mj_model(model)
    if not 0 <= instance < model.nplugin:
        raise ValueError(
            f"instance: model {_model_name(model)!r} has {model.nplugin} plugin instances, "
            f"got {instance}"
        )
    slot = int(model.plugin[instance])
    names = [name for name in _plugins.PLUGIN_NAMES if _plugins.slot(name) == slot]
    if not names:
        raise ValueError(
            f"instance: plugin instance {instance} of model {_model_name(model)!r} is none of "
            f"{_plugins.PLUGIN_NAMES}"
        )
    declared = _plugins.attributes(names[0])
    start = int(model.plugin_attradr[instance])
    values = bytes(model.plugin_attr[start:]).split(b"\0")[: len(declared)]
    return {
        name: value.decode().strip() or default
        for (name, default), value in zip(declared, values)
    }


def usbl_instance(model):
    """(sensor id, plugin instance) of the model's one hetpg.usbl sensor; ValueError otherwise."""
    model = _mj_model(model)
    slot = _plugins.slot(_plugins.USBL_PLUGIN)
    found = [
        (sensor, int(model.sensor_plugin[sensor]))
        for sensor in range(model.nsensor)
        if model.sensor_type[sensor] == mujoco.mjtSensor.mjSENS_PLUGIN
        and model.plugin[model.sensor_plugin[sensor]] == slot
    ]
    if len(found) != 1:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, s) for s, _ in found]
        raise ValueError(
            f"model {_model_name(model)!r}: expected one {_plugins.USBL_PLUGIN} sensor, "
            f"found {len(found)} {names}"
        )
    return found[0]


def usbl_noise_parameters(model):
    """(alpha_a [m], alpha_x [1/m^2]) of the model's hetpg.usbl sensor, as configured (Sec. 3.1).

    `model`: a ``mujoco.MjModel`` or a dm_control ``Physics``. An attribute the XML omits takes the
    plugin's default. ValueError when the model has no (or several) hetpg.usbl sensors or a value
    is not a number.
    """
    model = _mj_model(model)
    sensor, instance = usbl_instance(model)
    config = plugin_config(model, instance)
    parameters = []
    for name in ("alpha_a", "alpha_x"):
        try:
            parameters.append(float(config[name]))
        except ValueError:
            sensor_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SENSOR, sensor)
            raise ValueError(
                f"model {_model_name(model)!r}, sensor {sensor_name!r}: {_plugins.USBL_PLUGIN} "
                f"attribute {name!r} is not a number: {config[name]!r}"
            ) from None
    return tuple(parameters)


def usbl_noise_sd(r, alpha_a, alpha_x):
    """USBL noise standard deviation sigma(r) = alpha_a exp(alpha_x r^2) [m] (Sec. 3.1).

    r: (...,) horizontal distance transponder-beacon [m]; alpha_a, alpha_x: scalars (or arrays
    broadcasting with r)  ->  (...,).
    """
    r = np.asarray(r, dtype=np.float64)
    return alpha_a * np.exp(alpha_x * r * r)


def check_action(action, spec):
    """Raises ValueError for non-finite or mis-shaped actions; clips the rest to `spec`.

    Out-of-range actions are clipped to the spec's bounds (MuJoCo would clamp ``ctrl`` to the
    actuators' ctrlrange anyway); NaN or infinity is a caller's bug and is refused.
    """
    action = np.asarray(action, dtype=np.float64)
    if action.shape != spec.shape:
        raise ValueError(f"action: expected shape {spec.shape}, got {action.shape}")
    if not np.all(np.isfinite(action)):
        raise ValueError(f"action: expected finite values, got {action}")
    return np.clip(action, spec.minimum, spec.maximum)


class Physics(dm_mujoco.Physics):
    """Getters shared by every marine robot; domains add their own state getters."""

    def usbl(self):
        """The USBL measurement: noisy transponder position relative to the beacon (3,)."""
        return self.named.data.sensordata[USBL_SENSOR].copy()

    def transponder_position(self):
        """True transponder position relative to the beacon, in the world frame (3,)."""
        return (self.named.data.site_xpos["transponder"] - self.named.data.site_xpos["beacon"]).copy()

    def goal_position(self):
        """Position of the goal site in the world frame (3,)."""
        return self.named.data.site_xpos[GOAL_SITE].copy()


class Navigate(base.Task):
    """Drive the robot to the goal (paper Sec. 3.3-3.5), rewarded by -0.1 ||p - p_goal||^2.

    Subclasses set ``START`` (the paper's fixed start state), ``STATE_BOX`` (low and high corners
    of the box that ``start="uniform"`` draws from, in the domain's true-state coordinates) and
    ``GOAL`` (the rewarded goal position; the task writes it into the model's goal site, whose
    XML position is a placeholder), and implement ``set_state`` and ``get_observation``; their
    Physics implements ``position`` (the rewarded coordinates of the true state).
    """

    START = None
    STATE_BOX = None
    GOAL = None

    def __init__(self, start="fixed", random=None):
        """`start`: "fixed" (the paper's start) or "uniform" (Alg. 2's data collection)."""
        if start not in ("fixed", "uniform"):
            raise ValueError(f"start: expected 'fixed' or 'uniform', got {start!r}")
        self._start = start
        self._action_spec = None
        super().__init__(random=check_random(random))

    def initialize_episode(self, physics):
        self.place_goal(physics)
        if self._start == "fixed":
            state = np.array(self.START, dtype=np.float64)
        else:
            low, high = (np.asarray(b, dtype=np.float64) for b in self.STATE_BOX)
            state = self.random.uniform(low, high)
        self.set_state(physics, state)
        reseed_usbl(physics, self.random.randint(0, USBL_SEED_LIMIT, dtype=np.int64))
        # The spec is fixed per model; building it every step cost a quarter of env.step.
        self._action_spec = self.action_spec(physics)
        super().initialize_episode(physics)

    def place_goal(self, physics):
        """Writes GOAL into the goal site's position (the coordinates GOAL has; the rest stay)."""
        goal = np.asarray(self.GOAL, dtype=np.float64)
        site = physics.model.name2id(GOAL_SITE, "site")
        physics.model.site_pos[site, : goal.size] = goal
        # The compiler marks a site at its body's origin as "same frame as the body", and MuJoCo
        # then ignores site_pos: the XML placeholder is at the origin.
        physics.model.site_sameframe[site] = mujoco.mjtSameFrame.mjSAMEFRAME_NONE

    def set_state(self, physics, state):
        raise NotImplementedError

    def checked_action(self, action, physics):
        """`action` validated and clipped against the (cached) action spec."""
        if self._action_spec is None:
            self._action_spec = self.action_spec(physics)
        return check_action(action, self._action_spec)

    def before_step(self, action, physics):
        physics.set_control(self.checked_action(action, physics))

    def get_reward(self, physics):
        return float(navigate_reward(physics.position(), self.GOAL))

    @staticmethod
    def observation(**arrays):
        """An OrderedDict of float64 copies, so no step's observation aliases another's."""
        return collections.OrderedDict(
            (name, np.array(value, dtype=np.float64, copy=True).reshape(-1))
            for name, value in arrays.items()
        )


def bounded(low, high, name):
    """A float64 BoundedArray spec from per-dimension bounds."""
    low = np.asarray(low, dtype=np.float64)
    return specs.BoundedArray(low.shape, np.float64, low, np.asarray(high, np.float64), name=name)
