"""What the learner knows of each suite domain: its model state, reward, policy and defaults.

The learner models the *observed* state, as the robot would: the USBL position (noisy, the
heteroscedastic part) plus the noise-free proprioceptive channels. ``observe`` builds that vector
from a dm_env observation; ``true_state`` builds the same coordinates from the true physics state
(for evaluation only). Rewards on model states use ``envs.common.navigate_reward``, the very
function the environment rewards with.

Model states:
  point  (x, x_dot, y, y_dot)                      the paper's state
  usv    (x, y, theta, theta_dot)                  the paper's state
  auv    (x, y, z, yaw, u, v, w, r)                the paper's 12-dimensional state less roll,
                                                   pitch, p and q, which the vehicle holds at 0
                                                   (unactuated and unexcited, models/auv.xml)

Defaults (``Domain.defaults``) were chosen by short sweeps on the het model, seeds 0 and 1,
recorded in the closing notes of the policy-gradient issue and in README.md.

Point: beta 1e-6, max_step 0.01, dtheta 1e-3, N = 10, U = 200, gamma = 1; the data-start box
of envs/point.py narrowed to the low-noise [0, 60]^2 with +-10 m/s (see there); rollouts
"sample" with 10 particles (hetpg.rollout has the mean/sample numbers); exploration noise 0.2
of the action half-range (2 m/s) on data collection. Why exploration: u = K (s - s_goal) is an
exact linear function of the model inputs, so the data cannot tell the action's effect from the
velocity's. The fitted f-process for delta-x put a lengthscale of e^8 on x_dot and explained
delta-x by (x, u) instead, and the model gradient's cosine with the true-dynamics gradient
over updates 1-4 was -0.14, -0.83, -0.95, -0.96 (seed 0, mean rollouts); with 0.2 it is 0.98,
0.98, 0.23, 0.96. 200 updates, het, true return from the fixed start: -6275 -> -1733 (seed 0,
final distance 3.8 m), -6280 -> -2686 (seed 1, 3.2 m); without exploration -4966 (28.9 m) and
-1791 (3.1 m). A hand-tuned linear gain gets about -1770. ``sample_particles`` is the particle
count used when rollout is "sample" and particles is not given.

USV (seeds 0 and 1, 60-update trials, then 200-update runs): steps "normalized" to length
max_step = 0.002 along the model gradient, a model line search over 4 halvings, and the
Robbins-Monro decay 20 on the step length (beta is unused by the normalized rule). The model
gradient's norm spans 1e1 to 1e7 between updates, so the capped Eq. 5 step (beta 1e-7, cap
0.005, the old default) was sometimes 1e-5 of the cap and sometimes overshot: seed 0 ended on a
plateau where omega is clipped at every visited state (zero gradient, -14705), seed 1 zig-zagged
around -11500 (both measured after the warm-start fix of hetpg.gp, which was the first lever:
before it the heading model of seed 0 lost its yaw-rate dependence at update 2). With the new
step both seeds sit at about -9190 from update 3 (closest approach 1-9 m) in the 60-update
trials; 200 updates with 10 EM iterations per update: -18037 -> -9155 (seed 0, closest
approach 5.3 m), -9127 (seed 1, 3.4 m), against about -9090 for a hand-written heading
controller. EM iterations per update: 5
(max_iter), which cut the mean fit from 4.46 s (alone) to 2.6-3.2 s (two runs on two cores)
per update, with the same outcome: 200 updates, seed 0 -9168 and seed 1 -9165 (closest
approach 6.3 and 5.6 m at update 200), against -9155 and -9127 (5.3 and 3.4 m) with 10. No exploration noise (not measured with it). The data-start box is
envs/usv.py's.

AUV: not tuned (beta, max_step, dtheta as for point, capped steps, no exploration); see
README.md for what its runs give.
"""

import dataclasses

import numpy as np

from envs import auv, common, point, usv
from hetpg.policy import ComposedPolicy, LinearPolicy, TilePolicy


@dataclasses.dataclass(frozen=True)
class Domain:
    name: str
    state_names: tuple
    position_index: tuple  # indices of the rewarded position in the model state
    goal_state: np.ndarray  # model-state coordinates of the goal (zeros for rates)
    start_state: np.ndarray  # the task's fixed start, in model-state coordinates
    horizon: int
    control_timestep: float
    observe: callable  # dm_env observation -> model state (n,)
    true_state: callable  # physics.state() -> model state (n,)
    make_policy: callable  # params or None -> the domain's default policy
    defaults: dict

    @property
    def n_state(self):
        return len(self.state_names)

    @property
    def goal(self):
        """The rewarded goal position."""
        return self.goal_state[list(self.position_index)]

    def reward(self, states):
        """Reward of model states (..., n) -> (...,), the environment's own function."""
        return common.navigate_reward(states[..., list(self.position_index)], self.goal)


# Initial parameters: weak, hand-set feedback that moves the robot (Alg. 2 needs actions that vary
# with the state in its first data set; an all-zero policy gives the model nothing to learn the
# action's effect from) but is far from good: true returns from the fixed start, seed 0,
# point -6301 (best hand-tuned gains reach about -1770), usv -18037 (straight east; hand-tuned
# about -9090), auv see README.
POINT_INITIAL = np.array([[-0.02, -0.1, 0.0, 0.0],
                          [0.0, 0.0, -0.02, -0.1]]).ravel()  # u = K (s - s_goal)
USV_INITIAL = np.tile([0.0, 0.0, -0.1, -0.5], 4)  # per tile: w on (e_x, e_y, theta, theta_dot)
AUV_INITIAL = np.concatenate([
    np.array([[-0.002, -0.002, 0.0, -0.5, 0.0],      # u_f on (e_x, e_y, e_z, u, w)
              [0.0, 0.0, -0.01, 0.0, -0.5]]).ravel(),  # u_v
    np.tile([0.0, 0.0, -0.1, -0.5], 4),              # u_d per tile on (e_x, e_y, yaw, r)
])


def _point_policy(params=None):
    goal = np.array([100.0, 0.0, 100.0, 0.0])
    return LinearPolicy(goal, inputs=[0, 1, 2, 3], low=[-10, -10], high=[10, 10],
                        params=POINT_INITIAL if params is None else params)


def _usv_policy(params=None):
    goal = np.array([100.0, 100.0, 0.0, 0.0])
    limit = usv.MAX_YAW_RATE
    return TilePolicy(goal, position=[0, 1], inputs=[0, 1, 2, 3], low=[-limit], high=[limit],
                      params=USV_INITIAL if params is None else params)


def _auv_policy(params=None):
    goal = np.array([100.0, 100.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    linear = LinearPolicy(goal, inputs=[0, 1, 2, 4, 6], low=[-0.5, -1.0], high=[0.5, 1.0])
    heading = TilePolicy(goal, position=[0, 1], inputs=[0, 1, 3, 7], low=[-0.5], high=[0.5])
    return ComposedPolicy([linear, heading], params=AUV_INITIAL if params is None else params)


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


_AUV_TRUE = [0, 1, 2, 5, 6, 7, 8, 11]

DOMAINS = {
    "point": Domain(
        name="point",
        state_names=("x", "x_dot", "y", "y_dot"),
        position_index=(0, 2),
        goal_state=np.array([100.0, 0.0, 100.0, 0.0]),
        start_state=np.array(point.Navigate.START),
        horizon=point.HORIZON,
        control_timestep=point.CONTROL_TIMESTEP,
        observe=_point_observe,
        true_state=lambda s: np.asarray(s, dtype=np.float64).copy(),
        make_policy=_point_policy,
        defaults=dict(beta=1e-6, max_step=0.01, dtheta=1e-3, explore=0.2, trajectories=10,
                      updates=200, gamma=1.0, rollout="sample", sample_particles=10),
    ),
    "usv": Domain(
        name="usv",
        state_names=("x", "y", "theta", "theta_dot"),
        position_index=(0, 1),
        goal_state=np.array([100.0, 100.0, 0.0, 0.0]),
        start_state=np.array(usv.Navigate.START),
        horizon=usv.HORIZON,
        control_timestep=usv.CONTROL_TIMESTEP,
        observe=_usv_observe,
        true_state=lambda s: np.asarray(s, dtype=np.float64).copy(),
        make_policy=_usv_policy,
        defaults=dict(beta=1e-7, max_step=0.002, step_rule="normalized", line_search=4,
                      schedule="robbins-monro", schedule_decay=20.0, dtheta=1e-4, max_iter=5,
                      trajectories=10, updates=200, gamma=1.0),
    ),
    "auv": Domain(
        name="auv",
        state_names=("x", "y", "z", "yaw", "u", "v", "w", "r"),
        position_index=(0, 1, 2),
        goal_state=np.array([100.0, 100.0, 100.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
        start_state=np.array(auv.Navigate.START)[_AUV_TRUE],
        horizon=auv.HORIZON,
        control_timestep=auv.CONTROL_TIMESTEP,
        observe=_auv_observe,
        true_state=lambda s: np.asarray(s, dtype=np.float64)[_AUV_TRUE],
        make_policy=_auv_policy,
        defaults=dict(beta=1e-6, max_step=0.005, dtheta=1e-3, trajectories=5, updates=50,
                      gamma=1.0),
    ),
}


def get(name):
    """The Domain called `name`."""
    if name not in DOMAINS:
        raise ValueError(f"domain: unknown domain {name!r}; known domains: {sorted(DOMAINS)}")
    return DOMAINS[name]
