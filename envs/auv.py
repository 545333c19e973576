"""Six-degree-of-freedom AUV (paper Sec. 3.5) with the VideoRay Pro III constants, positioned by USBL.

True state (12): position (x, y, z), orientation (roll, pitch, yaw), body-frame linear velocity
(u, v, w) and body rates (p, q, r). Actions (u_f, u_v, u_d): forward and vertical accelerations
[m/s^2] and the heading acceleration [rad/s^2], clipped to [-0.5, 0.5], [-1, 1], [-0.5, 0.5]; NaN
or inf raises ValueError. Body-frame dynamics (models/auv.xml, hetpg.hydrodynamics):

    u_dot = a1 v r + a2 u + a3 u|u| + u_f,     v_dot = b1 u r + b2 v + b3 v|v|
    w_dot = c1 w + c2 w|w| + u_v,              r_dot = d1 r + d2 r|r| + u_d

Terminal surge speed at u_f = 0.5 is about 0.33 m/s: over T = 100 steps of 0.2 s the vehicle
covers a few metres of the 131 m to the goal, which is why the paper's Fig. 3b shows both models
doing poorly; the vehicle is not retuned to hide that.
Observations: ``usbl`` (3), ``orientation`` (roll, pitch, yaw; yaw continuous over the episode,
not wrapped, like the USV's heading), ``body_velocity`` (u, v, w) and ``body_rates`` (p, q, r),
the last three noise free (AHRS and DVL).
"""

import mujoco
import numpy as np
from dm_control.utils import containers

from envs import common

CONTROL_TIMESTEP = 0.2  # Delta [s]
HORIZON = 100  # T control steps
_DEFAULT_TIME_LIMIT = CONTROL_TIMESTEP * HORIZON

# The paper's constants in its notation; their source: docs/notes/envs.md.
COEFFICIENTS = dict(
    a1=-3.119, a2=-0.4897, a3=-3.113,
    b1=0.3207, b2=-0.9702, b3=-5.079,
    c1=-0.9367, c2=-6.673,
    d1=-1.949, d2=-38.14,
)

SUITE = containers.TaggedTasks()


def get_model_and_assets():
    """Returns a tuple containing the model XML string and a dict of assets."""
    return common.read_model("auv.xml"), common.ASSETS


@SUITE.add("benchmarking")
def navigate(time_limit=_DEFAULT_TIME_LIMIT, random=None, environment_kwargs=None, start="fixed"):
    """The paper's task: from ``Navigate.START`` to ``Navigate.GOAL`` in ``HORIZON`` steps."""
    physics = Physics.from_xml_string(*get_model_and_assets())
    task = Navigate(start=start, random=random)
    return common.make_environment(physics, task, time_limit, CONTROL_TIMESTEP, environment_kwargs)


def euler_from_quat(quat):
    """Roll, pitch, yaw (ZYX convention) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = quat
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def wrap_angle(angle):
    """`angle` [rad] wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def quat_from_euler(roll, pitch, yaw):
    """Unit quaternion (w, x, y, z) of ZYX Euler angles."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


class Physics(common.Physics):
    """Physics of the AUV."""

    _yaw = None  # the yaw reference of ``orientation``; None: the quaternion's own yaw

    def position(self):
        """True position (x, y, z) of the body frame [m]."""
        return self.named.data.qpos["root"][:3].copy()

    def reset(self, *args, **kwargs):
        """dm_control's reset; the next ``orientation`` starts from the quaternion's yaw."""
        self._yaw = None
        super().reset(*args, **kwargs)

    def orientation(self):
        """Roll, pitch, yaw [rad]; yaw is continuous over an episode, not wrapped to (-pi, pi].

        The quaternion's yaw is unwrapped against the yaw last read or set (``set_yaw``): the
        nearest equivalent angle to it. A yaw that jumps by 2 pi when the vehicle turns through
        west would be a step in the learner's yaw targets that no smooth model fits (and that
        the heteroscedastic GP would take for noise); the USV's heading, a hinge angle, is
        continuous too. Read it at least every half turn (the task does, every control step).
        The reference is not part of ``get_state`` / ``set_state`` nor of a pickle: after
        restoring a state from elsewhere, ``set_yaw`` the yaw it had.
        """
        roll, pitch, yaw = euler_from_quat(self.named.data.qpos["root"][3:7])
        if self._yaw is not None:
            yaw = self._yaw + wrap_angle(yaw - self._yaw)
        self._yaw = yaw
        return np.array([roll, pitch, yaw])

    def copy(self, share_model=False):
        """dm_control's copy, with the yaw reference."""
        copied = super().copy(share_model=share_model)
        copied._yaw = self._yaw
        return copied

    def set_yaw(self, yaw):
        """Makes `yaw` (any real angle) the reference that ``orientation`` unwraps against."""
        self._yaw = float(yaw)

    def rotation(self):
        """Body-to-world rotation matrix (3, 3)."""
        return self.named.data.xmat["auv"].reshape(3, 3).copy()

    def body_velocity(self):
        """Body-frame linear velocity (u, v, w) [m/s]."""
        return self.rotation().T @ self.named.data.qvel["root"][:3]

    def body_rates(self):
        """Body-frame angular velocity (p, q, r) [rad/s]."""
        return self.named.data.qvel["root"][3:6].copy()

    def state(self):
        """The paper's true state (x, y, z, roll, pitch, yaw, u, v, w, p, q, r)."""
        return np.concatenate(
            [self.position(), self.orientation(), self.body_velocity(), self.body_rates()]
        )


class Navigate(common.Navigate):
    """The paper's AUV task; `start="uniform"` draws the state from STATE_BOX."""

    START = (40.0, 40.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    GOAL = (100.0, 100.0, 100.0)
    # Roll and pitch stay 0; body velocities span what the actions can reach within the horizon.
    STATE_BOX = (
        (0.0, 0.0, 0.0, 0.0, 0.0, -np.pi, -0.3, -0.1, -0.3, 0.0, 0.0, -0.1),
        (140.0, 140.0, 140.0, 0.0, 0.0, np.pi, 0.3, 0.1, 0.3, 0.0, 0.0, 0.1),
    )

    def set_state(self, physics, state):
        state = np.asarray(state, dtype=np.float64)
        position, euler, velocity, rates = state[:3], state[3:6], state[6:9], state[9:12]
        quat = quat_from_euler(*euler)
        physics.named.data.qpos["root"] = np.concatenate([position, quat])
        # The free joint's linear velocity is in the world frame, its angular velocity in the body's.
        rotation = np.empty(9)
        mujoco.mju_quat2Mat(rotation, quat)
        physics.named.data.qvel["root"] = np.concatenate([rotation.reshape(3, 3) @ velocity, rates])
        physics.set_yaw(euler[2])

    def get_observation(self, physics):
        return self.observation(
            usbl=physics.usbl(),
            orientation=physics.orientation(),
            body_velocity=physics.body_velocity(),
            body_rates=physics.body_rates(),
        )
