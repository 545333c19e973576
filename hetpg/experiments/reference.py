"""Hand-made controllers, the yardstick of the training tables' return criterion: how well a
person does on each task without learning, measured in the true environment.

    point  the linear gain u = -0.5 (p - p_goal) - 1.0 v per axis: each step cancels the velocity
           and heads for the goal at half the position error per second (the policy class of
           the learner, ``domains.get("point").make_policy``)
    usv    the heading controller omega = clip(0.5 (psi* - theta), +-15 deg/s), psi* the bearing
           to the goal from the measured position, the heading error wrapped to (-pi, pi]
    auv    none (docs/results.md's Fig. 3b section has its hand-made policies)

Both act on the observed state, as the learner's policies do (``hetpg.data.episode``), so the
USBL noise reaches them too; their return is the mean over REFERENCE_SEEDS evaluation episodes
from the task's fixed start (``reference_return``). The gains are the ones behind
docs/notes/learner.md's "about -1770" and "about -9090".
"""

import functools

import numpy as np

from envs import usv
from hetpg import domains
from hetpg.data import collect

REFERENCE_SEEDS = tuple(range(10))  # environment seeds of the evaluation episodes
POINT_GAIN = np.array([[-0.5, -1.0, 0.0, 0.0],
                       [0.0, 0.0, -0.5, -1.0]])  # u = K (s - s_goal), s = (x, x_dot, y, y_dot)
USV_HEADING_GAIN = 0.5  # [1/s] omega per radian of heading error


class HeadingController:
    """The USV's hand-written controller: turn toward the goal's bearing, at most the yaw-rate
    limit. Called on a model state (x, y, theta, theta_dot) like a ``hetpg.policy.Policy``."""

    def __init__(self, goal, gain=USV_HEADING_GAIN, limit=usv.MAX_YAW_RATE):
        self.goal = np.asarray(goal, dtype=np.float64)[:2]
        self.gain = float(gain)
        self.high = np.array([limit])
        self.low = -self.high

    def __call__(self, state):
        bearing = np.arctan2(self.goal[1] - state[1], self.goal[0] - state[0])
        error = np.angle(np.exp(1j * (bearing - state[2])))  # wrapped to (-pi, pi]
        return np.clip([self.gain * error], self.low, self.high)


def reference_controller(domain_name):
    """The hand-made controller of `domain_name`, or None when it has none."""
    domain = domains.get(domain_name)
    if domain_name == "point":
        return domain.make_policy(POINT_GAIN.ravel())
    if domain_name == "usv":
        return HeadingController(domain.goal)
    return None


@functools.lru_cache(maxsize=None)
def reference_return(domain_name):
    """Mean true return of the hand-made controller of `domain_name` over REFERENCE_SEEDS
    episodes from the fixed start (at the task's T); None when the domain has none."""
    controller = reference_controller(domain_name)
    if controller is None:
        return None
    domain = domains.get(domain_name)
    returns = [collect(domain.make_env("fixed", seed), domain, controller, 1).rewards.sum()
               for seed in REFERENCE_SEEDS]
    return float(np.mean(returns))
