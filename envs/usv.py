"""Underactuated surface vessel (paper Sec. 3.4), positioned by USBL.

True state s = (x, y, theta, theta_dot); action omega, the commanded yaw rate in rad/s, within
+-15 deg/s (clipped; NaN or inf raises ValueError). The paper's model, per step of Delta = 0.5 s:

    x' = x + Delta V cos(theta),   y' = y + Delta V sin(theta),   V = 5 m/s
    theta' = theta + Delta theta_dot,   theta_dot' = theta_dot + (Delta / tau)(omega - theta_dot)

MuJoCo realises it with a surge thruster balanced by surge drag, strong sway drag (no side slip)
and a yaw-rate servo whose lag reproduces the theta_dot update exactly at every control step
(models/usv.xml); heading and position integrate continuously within the step.
Observations: ``usbl`` (3), ``heading`` (theta, rad, not wrapped) and ``yaw_rate`` (theta_dot),
the last two noise free (a compass and a gyro).
"""

import numpy as np
from dm_control.utils import containers

from envs import common

CONTROL_TIMESTEP = 0.5  # Delta [s]
HORIZON = 40  # T control steps
_DEFAULT_TIME_LIMIT = CONTROL_TIMESTEP * HORIZON
SPEED = 5.0  # V [m/s]
MAX_YAW_RATE = np.deg2rad(15.0)  # |omega| <= 15 deg/s
# tau of the paper's printed equation theta_dot' = theta_dot + (Delta / tau)(omega - theta_dot),
# read in seconds: Delta / tau = 0.5 / 3 = 1/6 of the rate error is removed per control step. (The
# text calls tau "a 3-step delay"; its equation, which we follow, is what fixes the factor.)
LAG_TAU = 3.0

SUITE = containers.TaggedTasks()


def get_model_and_assets():
    """Returns a tuple containing the model XML string and a dict of assets."""
    return common.read_model("usv.xml"), common.ASSETS


@SUITE.add("benchmarking")
def navigate(time_limit=_DEFAULT_TIME_LIMIT, random=None, environment_kwargs=None, start="fixed"):
    """The paper's task: from ``Navigate.START`` to ``Navigate.GOAL`` in ``HORIZON`` steps."""
    physics = Physics.from_xml_string(*get_model_and_assets())
    task = Navigate(start=start, random=random)
    return common.make_environment(physics, task, time_limit, CONTROL_TIMESTEP, environment_kwargs)


class Physics(common.Physics):
    """Physics of the USV."""

    def position(self):
        """True planar position (x, y) [m]."""
        return self.named.data.qpos[["x", "y"]].copy()

    def heading(self):
        """True heading theta [rad], counter-clockwise from the x axis, not wrapped."""
        return self.named.data.qpos["yaw"].item()

    def yaw_rate(self):
        """True yaw rate theta_dot [rad/s]."""
        return self.named.data.qvel["yaw"].item()

    def surge_speed(self):
        """Body-frame forward speed [m/s]."""
        vx, vy = self.named.data.qvel[["x", "y"]]
        theta = self.heading()
        return float(np.cos(theta) * vx + np.sin(theta) * vy)

    def state(self):
        """The paper's true state (x, y, theta, theta_dot)."""
        x, y = self.position()
        return np.array([x, y, self.heading(), self.yaw_rate()])


class Navigate(common.Navigate):
    """The paper's USV task; `start="uniform"` draws s from STATE_BOX."""

    START = (40.0, 40.0, 0.0, 0.0)
    GOAL = (100.0, 100.0)
    # (x, y, theta, theta_dot) of Alg. 2's uniform data starts: positions near the beacon, as for
    # the point robot (docs/notes/envs.md), any heading, yaw rates within the command range.
    STATE_BOX = (
        (0.0, 0.0, -np.pi, -MAX_YAW_RATE),
        (60.0, 60.0, np.pi, MAX_YAW_RATE),
    )

    def action_spec(self, physics):
        """One action, omega [rad/s]; the surge thruster is held at full thrust."""
        return common.bounded([-MAX_YAW_RATE], [MAX_YAW_RATE], name="omega")

    def set_state(self, physics, state):
        x, y, theta, theta_dot = state
        physics.named.data.qpos[["x", "y", "yaw"]] = [x, y, theta]
        physics.named.data.qvel[["x", "y", "yaw"]] = [
            SPEED * np.cos(theta), SPEED * np.sin(theta), theta_dot,
        ]

    def before_step(self, action, physics):
        (omega,) = self.checked_action(action, physics)
        physics.named.data.ctrl[["surge", "omega"]] = [1.0, omega]

    def get_observation(self, physics):
        return self.observation(
            usbl=physics.usbl(), heading=physics.heading(), yaw_rate=physics.yaw_rate()
        )
