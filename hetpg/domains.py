"""What the learner knows of each suite domain: model state, reward, policy, defaults, environment.

The one place that maps a suite domain (``envs.<name>``) to the learner. The learner models the
*observed* state, as the robot would: the USBL position (noisy, the heteroscedastic part) plus the
noise-free proprioceptive channels. ``observe`` builds that vector from a dm_env observation;
``true_state`` builds the same coordinates from the true physics state (for evaluation only).
Goal, start, horizon and control timestep are the task's (``envs.<name>.Navigate``); rewards on
model states use ``envs.common.navigate_reward``, the very function the environment rewards with.

Model states:
  point  (x, x_dot, y, y_dot)                      the paper's state
  usv    (x, y, theta, theta_dot)                  the paper's state
  auv    (x, y, z, yaw, u, v, w, r)                the paper's 12-dimensional state less roll,
                                                   pitch, p and q, which the vehicle holds at 0
                                                   (unactuated and unexcited, models/auv.xml)

Per-domain defaults are one typed :class:`Defaults` each; how they were chosen, with the
measurements, is in docs/notes/learner.md.
"""

import dataclasses

import numpy as np

import envs
from envs import auv, common, point, usv
from hetpg.policy import ComposedPolicy, LinearPolicy, TilePolicy


@dataclasses.dataclass(frozen=True)
class Defaults:
    """A domain's default settings. Every field but ``sample_particles`` is a
    ``hetpg.pg.Config`` field of the same name (checked when hetpg.pg is imported); a field
    left at its value here is the same on every domain."""

    trajectories: int  # N
    updates: int  # U
    beta: float
    max_step: float
    dtheta: float
    gamma: float = 1.0
    step_rule: str = "trust"
    line_search: int = 4
    momentum: float = 0.5
    verify: bool = False
    schedule: str = "fixed"
    schedule_decay: float = 50.0
    explore: float = 0.0
    max_iter: int = 10
    rollout: str = "mean"
    # particles when rollout is "sample" and particles is not given (mean rollouts use 1)
    sample_particles: int = 10


@dataclasses.dataclass(frozen=True)
class Domain:
    name: str
    task: type  # the suite's Navigate task class: START, GOAL, the domain's facts
    module: object  # the suite's domain module (HORIZON, CONTROL_TIMESTEP)
    state_names: tuple
    position_index: tuple  # indices of the rewarded position in the model state
    observe: callable  # dm_env observation -> model state (n,)
    true_state: callable  # physics.state() -> model state (n,)
    policy_factory: callable  # (goal_state, params) -> the domain's policy
    initial_params: np.ndarray  # the default initial policy's parameters
    defaults: Defaults

    @property
    def n_state(self):
        return len(self.state_names)

    @property
    def goal(self):
        """The rewarded goal position (the task's GOAL)."""
        return np.array(self.task.GOAL, dtype=np.float64)

    @property
    def goal_state(self):
        """The goal in model-state coordinates: the goal position, zeros elsewhere (n,)."""
        state = np.zeros(self.n_state)
        state[list(self.position_index)] = self.goal
        return state

    @property
    def start_state(self):
        """The task's fixed start in model-state coordinates (n,)."""
        return self.true_state(np.array(self.task.START, dtype=np.float64))

    @property
    def horizon(self):
        """T, the task's control steps per episode."""
        return self.module.HORIZON

    @property
    def control_timestep(self):
        """Delta [s]."""
        return self.module.CONTROL_TIMESTEP

    def make_policy(self, params=None):
        """The domain's policy with `params` (None: the default initial parameters)."""
        return self.policy_factory(self.goal_state,
                                   self.initial_params if params is None else params)

    def make_env(self, start="fixed", seed=None, horizon=None):
        """The suite's navigate environment: `start` "fixed" or "uniform", `seed` its
        ``random`` (start states and USBL noise), episodes of `horizon` steps (None: T)."""
        horizon = self.horizon if horizon is None else horizon
        # dm_control ends an episode once steps >= time_limit / control_timestep, and
        # horizon * dt / dt can round above horizon (auv: 3 * 0.2 / 0.2 = 3.0000000000000004,
        # one step too many): half a step short is exactly `horizon` steps for every horizon.
        task_kwargs = {"random": seed, "start": start,
                       "time_limit": (horizon - 0.5) * self.control_timestep}
        return envs.load(self.name, "navigate", task_kwargs=task_kwargs)

    def reward(self, states):
        """Reward of model states (..., n) -> (...,), the environment's own function."""
        return common.navigate_reward(states[..., list(self.position_index)], self.goal)


# Initial parameters: weak, hand-set feedback that moves the robot (Alg. 2 needs actions that vary
# with the state in its first data set; an all-zero policy gives the model nothing to learn the
# action's effect from) but is far from good (docs/notes/learner.md has their returns).
POINT_INITIAL = np.array([[-0.02, -0.1, 0.0, 0.0],
                          [0.0, 0.0, -0.02, -0.1]]).ravel()  # u = K (s - s_goal)
USV_INITIAL = np.tile([0.0, 0.0, -0.1, -0.5], 4)  # per tile: w on (e_x, e_y, theta, theta_dot)
AUV_INITIAL = np.concatenate([
    np.array([[-0.002, -0.002, 0.0, -0.5, 0.0],      # u_f on (e_x, e_y, e_z, u, w)
              [0.0, 0.0, -0.01, 0.0, -0.5]]).ravel(),  # u_v
    np.tile([0.0, 0.0, -0.1, -0.5], 4),              # u_d per tile on (e_x, e_y, yaw, r)
])


def _point_policy(goal_state, params):
    return LinearPolicy(goal_state, inputs=[0, 1, 2, 3], low=[-10, -10], high=[10, 10],
                        params=params)


def _usv_policy(goal_state, params):
    limit = usv.MAX_YAW_RATE
    return TilePolicy(goal_state, position=[0, 1], inputs=[0, 1, 2, 3], low=[-limit],
                      high=[limit], params=params)


def _auv_policy(goal_state, params):
    linear = LinearPolicy(goal_state, inputs=[0, 1, 2, 4, 6], low=[-0.5, -1.0], high=[0.5, 1.0])
    heading = TilePolicy(goal_state, position=[0, 1], inputs=[0, 1, 3, 7], low=[-0.5],
                         high=[0.5])
    return ComposedPolicy([linear, heading], params=params)


def _point_observe(observation):
    (x, y), (vx, vy) = observation["usbl"][:2], observation["velocity"]
    return np.array([x, vx, y, vy])


def _usv_observe(observation):
    return np.concatenate(
        [observation["usbl"][:2], observation["heading"], observation["yaw_rate"]]
    )


def _auv_observe(observation):
    return np.concatenate([
        observation["usbl"], observation["orientation"][2:3], observation["body_velocity"],
        observation["body_rates"][2:3],
    ])


def _identity_state(state):
    return np.asarray(state, dtype=np.float64).copy()


_AUV_TRUE = [0, 1, 2, 5, 6, 7, 8, 11]


def _auv_true_state(state):
    return np.asarray(state, dtype=np.float64)[_AUV_TRUE]


DOMAINS = {
    "point": Domain(
        name="point",
        task=point.Navigate,
        module=point,
        state_names=("x", "x_dot", "y", "y_dot"),
        position_index=(0, 2),
        observe=_point_observe,
        true_state=_identity_state,
        policy_factory=_point_policy,
        initial_params=POINT_INITIAL,
        defaults=Defaults(trajectories=10, updates=200, beta=1e-6, max_step=0.01, dtheta=1e-3,
                          explore=0.2),
    ),
    "usv": Domain(
        name="usv",
        task=usv.Navigate,
        module=usv,
        state_names=("x", "y", "theta", "theta_dot"),
        position_index=(0, 1),
        observe=_usv_observe,
        true_state=_identity_state,
        policy_factory=_usv_policy,
        initial_params=USV_INITIAL,
        defaults=Defaults(trajectories=10, updates=200, beta=1e-7, max_step=0.002, dtheta=1e-4,
                          schedule="robbins-monro", schedule_decay=20.0, max_iter=5,
                          verify=True),
    ),
    "auv": Domain(
        name="auv",
        task=auv.Navigate,
        module=auv,
        state_names=("x", "y", "z", "yaw", "u", "v", "w", "r"),
        position_index=(0, 1, 2),
        observe=_auv_observe,
        true_state=_auv_true_state,
        policy_factory=_auv_policy,
        initial_params=AUV_INITIAL,
        defaults=Defaults(trajectories=5, updates=50, beta=1e-6, max_step=0.005, dtheta=1e-3),
    ),
}

NAMES = tuple(sorted(DOMAINS))


def get(name):
    """The Domain called `name`."""
    if name not in DOMAINS:
        raise ValueError(f"domain: unknown domain {name!r}; known domains: {list(NAMES)}")
    return DOMAINS[name]
