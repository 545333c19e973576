"""Point robot (paper Sec. 3.3): a planar double integrator positioned by USBL.

True state s = (x, x_dot, y, y_dot); action a = (u_x, u_y), the velocity change over one control
step of Delta = 0.5 s, realised exactly (constant force m u / Delta, see models/point.xml):

    x_dot' = x_dot + u_x                      (exact, as in the paper)
    x'     = x + Delta x_dot + 0.2625 u_x     (semi-implicit Euler over 20 substeps of 0.025 s;
                                               the paper's forward Euler drops the 0.2625 u_x)

and the same for y. Actions outside [-10, 10] are clipped; NaN or inf raises ValueError.
Observations: ``usbl`` (noisy position relative to the beacon, 3) and ``velocity`` (x_dot, y_dot,
noise free).
"""

import numpy as np
from dm_control.utils import containers

from envs import common

CONTROL_TIMESTEP = 0.5  # Delta [s]
HORIZON = 20  # T control steps
_DEFAULT_TIME_LIMIT = CONTROL_TIMESTEP * HORIZON
# Position gain of the action over one step (see the module docstring and models/point.xml).
ACTION_POSITION_GAIN = 0.2625

SUITE = containers.TaggedTasks()


def get_model_and_assets():
    """Returns a tuple containing the model XML string and a dict of assets."""
    return common.read_model("point.xml"), common.ASSETS


@SUITE.add("benchmarking")
def navigate(time_limit=_DEFAULT_TIME_LIMIT, random=None, environment_kwargs=None, start="fixed"):
    """The paper's task: from ``Navigate.START`` to ``Navigate.GOAL`` in ``HORIZON`` steps."""
    physics = Physics.from_xml_string(*get_model_and_assets())
    task = Navigate(start=start, random=random)
    return common.make_environment(physics, task, time_limit, CONTROL_TIMESTEP, environment_kwargs)


class Physics(common.Physics):
    """Physics of the point robot."""

    def position(self):
        """True planar position (x, y) [m]."""
        return self.named.data.qpos[["x", "y"]].copy()

    def velocity(self):
        """True planar velocity (x_dot, y_dot) [m/s]."""
        return self.named.data.qvel[["x", "y"]].copy()

    def state(self):
        """The paper's true state (x, x_dot, y, y_dot)."""
        (x, y), (vx, vy) = self.position(), self.velocity()
        return np.array([x, vx, y, vy])


class Navigate(common.Navigate):
    """The paper's point-robot task; `start="uniform"` draws s from STATE_BOX."""

    START = (40.0, 0.0, 40.0, 0.0)
    GOAL = (100.0, 100.0)
    # (x, x_dot, y, y_dot) of Alg. 2's uniform data starts: positions near the beacon, where the
    # USBL noise is small enough for the GPs to learn the dynamics (docs/notes/envs.md).
    STATE_BOX = ((0.0, -10.0, 0.0, -10.0), (60.0, 10.0, 60.0, 10.0))

    def set_state(self, physics, state):
        x, vx, y, vy = state
        physics.named.data.qpos[["x", "y", "yaw"]] = [x, y, 0.0]
        physics.named.data.qvel[["x", "y", "yaw"]] = [vx, vy, 0.0]

    def get_observation(self, physics):
        return self.observation(usbl=physics.usbl(), velocity=physics.velocity())
