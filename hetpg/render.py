"""Offscreen videos of a policy in the true environment, USBL noise made visible (paper Fig. 4).

    from hetpg import render
    result = render.render_video("usv", policy, "usv.mp4", episodes=1, seed=0)

Each episode starts from the task's fixed start and is simulated in the true environment
(``envs.load(domain, "navigate")``). One frame is rendered per control step (the physics substeps
run in between, inside ``env.step``), so a video at ``fps`` frames per second plays
``fps * control_timestep`` times faster than real time (the default 10 fps: 5x for the point robot
and the USV at Delta = 0.5 s, 2x for the AUV at Delta = 0.2 s).

Every frame shows the robot from a model camera (``tracking`` by default) plus geoms appended to
MuJoCo's scene after ``update_scene`` (:class:`Overlay`):

  trail         a white line through the true positions so far
  measurements  magenta markers at every USBL measurement so far (usbl + beacon position); the
                last few are larger and brighter. They scatter with sigma(r) = alpha_a exp(alpha_x
                r^2), r the horizontal distance to the beacon (Sec. 3.1), so the spread grows as
                the robot moves away from the beacon — the heteroscedastic noise of Fig. 4.
  noise circle  a magenta circle of radius sigma(r) around the robot (one standard deviation)

The goal (green) and the beacon (yellow) are part of the models; the noise parameters are the
model's own ``hetpg.usbl`` config (``envs.common.usbl_noise_parameters``). Rendering uses
``mujoco.Renderer`` directly on the environment's MjModel/MjData; the backend is ``MUJOCO_GL``,
which the entry point chooses before mujoco is imported (``hetpg.runtime.configure``: ``egl``,
Mesa's llvmpipe, on a machine without a display). When no OpenGL context can be made,
:class:`RenderBackendError` says so and names the ``osmesa`` fallback.
"""

import dataclasses
import os
import pathlib
import shutil
import tempfile

import mujoco
import numpy as np

from envs import common
from hetpg import domains
from hetpg.data import episode
from hetpg.files import current_umask

DEFAULT_FPS = 10.0
DEFAULT_CAMERA = "tracking"
FORMATS = ("mp4", "gif", "png")

# Colours (RGBA). Magenta appears nowhere in the models, so markers are easy to tell apart. All
# opaque: MuJoCo sorts and blends translucent geoms in an extra pass, which costs frame rate.
MEASUREMENT_RGBA = np.array([0.85, 0.05, 0.7, 1.0], dtype=np.float32)
RECENT_RGBA = np.array([1.0, 0.0, 1.0, 1.0], dtype=np.float32)
TRAIL_RGBA = np.array([1.0, 1.0, 1.0, 1.0], dtype=np.float32)
RING_RGBA = np.array([1.0, 0.1, 0.85, 1.0], dtype=np.float32)
RING_SEGMENTS = 32
_ANGLES = np.linspace(0.0, 2.0 * np.pi, RING_SEGMENTS + 1)
_CIRCLE = np.stack([np.cos(_ANGLES), np.sin(_ANGLES), np.zeros_like(_ANGLES)], axis=1)
RECENT_MEASUREMENTS = 3
# Markers are cubes standing on a corner (a round, gem-like silhouette from any side): a sphere's
# ~900 triangles cost a fifth of the frame rate for the AUV's 100 markers on llvmpipe, a cube's
# 12 next to nothing. Half size 0.6 of the nominal radius: about a sphere's apparent area.
_CUBE_HALF_SIZE = 0.6


def _cube_tilt():
    yaw, tilt = np.pi / 4, np.arctan(np.sqrt(2.0))  # a body diagonal along z
    rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    return (rx @ rz).reshape(9)


_CUBE_TILT = _cube_tilt()
# Marker sizes are this fraction of the tracking camera's distance to the robot, so they read the
# same on the 2 m USV seen from ~16 m and on the 0.4 m AUV seen from ~4 m.
MARKER_SCALE = 0.022
# The trail is drawn with GL lines (mjGEOM_LINE, width in pixels): capsules cost a fifth of the
# frame rate on llvmpipe for a 40-step trail, lines next to nothing.
TRAIL_PIXELS_PER_HEIGHT = 1.0 / 160.0

_BACKEND_HELP = (
    "MuJoCo could not create an offscreen OpenGL context with MUJOCO_GL={backend!r}: {error}. "
    "On a machine without a GPU or display, MUJOCO_GL=egl renders through Mesa's llvmpipe "
    "(apt-get install libegl1 libgl1-mesa-dri). If EGL is unavailable, use the software "
    "fallback: apt-get install libosmesa6 and run with MUJOCO_GL=osmesa."
)


class RenderBackendError(RuntimeError):
    """No offscreen OpenGL context: the message names MUJOCO_GL and the osmesa fallback."""


def output_format(out):
    """"mp4", "gif" or "png" (a folder of PNG frames: no suffix or a trailing slash)."""
    text = str(out)
    path = pathlib.Path(text)
    if text.endswith(("/", os.sep)) or path.suffix == "":
        return "png"
    suffix = path.suffix.lower()
    if suffix == ".mp4":
        return "mp4"
    if suffix == ".gif":
        return "gif"
    raise ValueError(
        f"out: expected a .mp4 or .gif file or a folder for PNG frames, got {text!r}")


class Overlay:
    """The decoration of one episode: trail, USBL measurement markers and the sigma circle.

    ``record(position, measurement)`` adds one control step (world positions, (3,) each);
    ``add_to(scene)`` appends the geoms to an ``mujoco.MjvScene`` and returns how many it added.
    marker_size: nominal marker radius [m]; trail_width: line width [pixels].
    """

    def __init__(self, marker_size, trail_width, alpha_a, alpha_x, beacon=(0.0, 0.0, 0.0)):
        if not (marker_size > 0 and trail_width > 0):
            raise ValueError(f"marker_size/trail_width: expected > 0, got {marker_size}, "
                             f"{trail_width}")
        self.marker_size = float(marker_size)
        self.trail_width = float(trail_width)
        self.alpha_a, self.alpha_x = float(alpha_a), float(alpha_x)
        self.beacon = np.asarray(beacon, dtype=np.float64).reshape(3)
        self.positions = []
        self.measurements = []

    def clear(self):
        self.positions.clear()
        self.measurements.clear()

    def record(self, position, measurement):
        """Adds the true `position` (3,) and the measured position `measurement` (3,), world frame."""
        self.positions.append(np.asarray(position, dtype=np.float64).reshape(3).copy())
        self.measurements.append(np.asarray(measurement, dtype=np.float64).reshape(3).copy())

    @property
    def n_geoms(self):
        """Geoms ``add_to`` appends: trail segments + markers + the sigma circle's segments."""
        n = len(self.positions)
        return max(n - 1, 0) + len(self.measurements) + (RING_SEGMENTS if n else 0)

    def add_to(self, scene):
        """Appends the overlay's geoms to `scene`; returns how many were added."""
        if scene.ngeom + self.n_geoms > scene.maxgeom:
            raise RuntimeError(
                f"scene: {scene.ngeom} + {self.n_geoms} overlay geoms exceed maxgeom "
                f"{scene.maxgeom}; create the VideoRenderer with a larger max_geom")
        start = scene.ngeom
        identity = np.eye(3).reshape(9)
        zero = np.zeros(3)
        geoms = scene.geoms
        n = scene.ngeom
        for a, b in zip(self.positions[:-1], self.positions[1:]):
            geom = geoms[n]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, zero, zero, identity,
                                TRAIL_RGBA)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, self.trail_width, a, b)
            geom.emission = 0.3
            geom.castshadow = 0
            n += 1
        recent = len(self.measurements) - RECENT_MEASUREMENTS
        for i, point in enumerate(self.measurements):
            is_recent = i >= recent
            size = np.full(3, _CUBE_HALF_SIZE * self.marker_size * (1.6 if is_recent else 1.0))
            mujoco.mjv_initGeom(geoms[n], mujoco.mjtGeom.mjGEOM_BOX, size, point, _CUBE_TILT,
                                RECENT_RGBA if is_recent else MEASUREMENT_RGBA)
            geoms[n].emission = 0.35 if is_recent else 0.2
            geoms[n].castshadow = 0
            n += 1
        if self.positions:
            # The 1-sigma circle around the robot, as GL lines: a translucent filled disc costs
            # a tenth of the frame rate on llvmpipe.
            position = self.positions[-1]
            sigma = common.usbl_noise_sd(np.linalg.norm((position - self.beacon)[:2]),
                                         self.alpha_a, self.alpha_x)
            ring = position + sigma * _CIRCLE
            for a, b in zip(ring[:-1], ring[1:]):
                mujoco.mjv_initGeom(geoms[n], mujoco.mjtGeom.mjGEOM_LINE, zero, zero, identity,
                                    RING_RGBA)
                mujoco.mjv_connector(geoms[n], mujoco.mjtGeom.mjGEOM_LINE, self.trail_width, a, b)
                geoms[n].emission = 0.5
                geoms[n].castshadow = 0
                n += 1
        scene.ngeom = n
        return n - start


class VideoRenderer:
    """``mujoco.Renderer`` on a dm_control physics, plus an :class:`Overlay` per frame.

    width, height: pixels (the model's offscreen buffer is enlarged if needed); camera: a camera
    name of the model. ``frame(overlay)`` -> (height, width, 3) uint8.
    """

    def __init__(self, physics, width=640, height=480, camera=DEFAULT_CAMERA, max_geom=10000):
        for name, value in (("width", width), ("height", height)):
            if not isinstance(value, (int, np.integer)) or value < 16:
                raise ValueError(f"{name}: expected an integer >= 16 pixels, got {value!r}")
        self.physics = physics
        self.model, self.data = physics.model.ptr, physics.data.ptr
        if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera) < 0:
            names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_CAMERA, i)
                     for i in range(self.model.ncam)]
            raise ValueError(f"camera: the model has no camera {camera!r}; cameras: {names}")
        self.camera = camera
        self.width, self.height = int(width), int(height)
        visual = self.model.vis.global_
        visual.offwidth = max(visual.offwidth, self.width)
        visual.offheight = max(visual.offheight, self.height)
        self.renderer = make_renderer(self.model, self.height, self.width, max_geom)

    @property
    def scene(self):
        return self.renderer.scene

    def frame(self, overlay=None):
        """Renders the current physics state with `overlay`'s geoms: (height, width, 3) uint8."""
        self.renderer.update_scene(self.data, camera=self.camera)
        if overlay is not None:
            overlay.add_to(self.renderer.scene)
        return self.renderer.render()

    def close(self):
        self.renderer.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def make_renderer(model, height, width, max_geom=10000):
    """``mujoco.Renderer(model, height, width, max_geom)``; RenderBackendError without OpenGL."""
    try:
        return mujoco.Renderer(model, height, width, max_geom=max_geom)
    except ValueError:
        raise
    except Exception as error:  # the backends raise ImportError, RuntimeError, mujoco.FatalError
        raise RenderBackendError(
            _BACKEND_HELP.format(backend=os.environ.get("MUJOCO_GL"), error=error)) from error


def _camera_distance(model, camera):
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    distance = float(np.linalg.norm(model.cam_pos[cam]))
    # A camera fixed in the world (e.g. overhead, 250 m from the beacon) sees the whole arena:
    # markers sized for a third of its distance stay visible without hiding the paths.
    return distance if model.cam_bodyid[cam] != 0 else distance / 3.0


def make_overlay(physics, camera=DEFAULT_CAMERA, height=480):
    """An empty :class:`Overlay` sized for `camera`, an image `height` and the noise constants."""
    distance = _camera_distance(physics.model.ptr, camera)
    alpha_a, alpha_x = common.usbl_noise_parameters(physics.model.ptr)
    trail_pixels = max(2.0, TRAIL_PIXELS_PER_HEIGHT * height)
    return Overlay(MARKER_SCALE * distance, trail_pixels, alpha_a, alpha_x,
                   beacon=physics.named.data.site_xpos["beacon"].copy())


def _world_measurement(physics, observation):
    return observation["usbl"] + physics.named.data.site_xpos["beacon"]


@dataclasses.dataclass
class Result:
    """What ``render_video`` wrote: the path, frames, size, fps and each episode's true return."""

    path: pathlib.Path
    format: str
    frames: int
    width: int
    height: int
    fps: float
    returns: list


def episode_frames(env, domain, policy, renderer, overlay, steps=None):
    """Yields ``(frame, timestep)`` for one episode (``hetpg.data.episode``): the reset state,
    then after each control step; `overlay` records the path and measurements as it goes.

    The true return is the sum of the timesteps' rewards (the reset's reward is None).
    `steps` caps the number of control steps (None: the environment's time limit).
    """
    physics = env.physics
    overlay.clear()
    for timestep, _ in episode(env, domain, policy, steps=steps):
        overlay.record(physics.named.data.site_xpos["transponder"],
                       _world_measurement(physics, timestep.observation))
        yield renderer.frame(overlay), timestep


class FrameWriter:
    """Writes frames to an .mp4 (H.264), a .gif or a folder of PNGs, atomically.

    Frames go to a temporary name beside `out`; ``close()`` renames it over `out`, so a killed
    render leaves any previous video intact. Use as a context manager: on an exception the
    temporary output is removed.
    """

    def __init__(self, out, fps, width, height):
        import imageio.v2 as imageio

        self._imageio = imageio
        self.out = pathlib.Path(str(out).rstrip("/" + os.sep) or ".")
        self.format = output_format(out)
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps: expected a finite number > 0, got {fps!r}")
        if self.format == "mp4" and (width % 2 or height % 2):
            raise ValueError(f"width/height: H.264 needs even sizes, got {width}x{height}")
        self.fps = float(fps)
        self.count = 0
        self.out.parent.mkdir(parents=True, exist_ok=True)
        if self.format == "png":
            self._tmp = pathlib.Path(tempfile.mkdtemp(dir=self.out.parent,
                                                      prefix=f".{self.out.name}.", suffix=".tmp"))
        else:
            fd, name = tempfile.mkstemp(dir=self.out.parent, prefix=f".{self.out.stem}.",
                                        suffix=self.out.suffix)
            os.close(fd)
            self._tmp = pathlib.Path(name)
        self._frames = []  # GIF frames: written at close
        self._writer = None
        if self.format == "mp4":
            self._writer = imageio.get_writer(
                self._tmp, format="FFMPEG", mode="I", fps=self.fps, codec="libx264", quality=7,
                pixelformat="yuv420p", macro_block_size=1, ffmpeg_log_level="error")

    def append(self, frame):
        """Adds one (height, width, 3) uint8 frame."""
        if self.format == "mp4":
            self._writer.append_data(frame)
        elif self.format == "gif":
            self._frames.append(frame.copy())
        else:
            self._imageio.imwrite(self._tmp / f"frame-{self.count:05d}.png", frame)
        self.count += 1

    def close(self):
        """Finishes the file and renames it to `out`; returns `out`."""
        if self.format == "mp4":
            self._writer.close()
        elif self.format == "gif":
            # Pillow counts the duration in milliseconds; loop=0 repeats forever.
            self._imageio.mimwrite(self._tmp, self._frames, format="GIF",
                                   duration=1000.0 / self.fps, loop=0)
        _make_readable(self._tmp)
        if self.format == "png":
            if self.out.exists():
                old = pathlib.Path(tempfile.mkdtemp(dir=self.out.parent, prefix=".old."))
                os.replace(self.out, old / "frames")
                os.replace(self._tmp, self.out)
                shutil.rmtree(old)
            else:
                os.replace(self._tmp, self.out)
        else:
            os.replace(self._tmp, self.out)
        return self.out

    def abort(self):
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception:
                pass
        if self._tmp.is_dir():
            shutil.rmtree(self._tmp, ignore_errors=True)
        elif self._tmp.exists():
            self._tmp.unlink()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is not None:
            self.abort()


def _make_readable(path):
    """mkstemp/mkdtemp create private (0600/0700) entries; give the output the umask's mode."""
    umask = current_umask()
    if path.is_dir():
        for child in path.iterdir():
            os.chmod(child, 0o666 & ~umask)
        os.chmod(path, 0o777 & ~umask)
    else:
        os.chmod(path, 0o666 & ~umask)


def render_video(domain_name, policy, out, *, episodes=1, seed=0, width=640, height=480,
                 fps=DEFAULT_FPS, camera=DEFAULT_CAMERA, steps=None, progress=True):
    """Simulates `episodes` episodes of `policy` from the task's fixed start and writes a video.

    domain_name: "point", "usv" or "auv"; policy: model state (n,) -> action (m,) (a
    ``hetpg.policy.Policy``). Episodes run back to back in one environment seeded `seed`, so
    episode k sees the k-th USBL noise stream of that seed. steps: control steps per episode
    (None: the task's horizon). out: .mp4, .gif, or a folder (PNG frames). Returns a
    :class:`Result`. Frames: episodes * (steps + 1).
    """
    domain = domains.get(domain_name)
    if not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ValueError(f"episodes: expected a positive integer, got {episodes!r}")
    if steps is not None and (not isinstance(steps, (int, np.integer)) or steps < 1):
        raise ValueError(f"steps: expected a positive integer or None, got {steps!r}")
    output_format(out)
    horizon = domain.horizon if steps is None else int(steps)
    env = domain.make_env("fixed", int(seed), horizon)
    with VideoRenderer(env.physics, width, height, camera) as renderer, \
            FrameWriter(out, fps, width, height) as writer:
        overlay = make_overlay(env.physics, camera, height)
        total = episodes * (horizon + 1)
        bar = _progress(total, f"render {domain.name}", progress)
        returns = []
        for _ in range(episodes):
            total = 0.0
            for frame, timestep in episode_frames(env, domain, policy, renderer, overlay, horizon):
                writer.append(frame)
                total += float(timestep.reward or 0.0)
                bar.update(1)
            returns.append(total)
        bar.close()
        path = writer.close()
    return Result(path, writer.format, writer.count, int(width), int(height), float(fps),
                  returns)


class _NoBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _progress(total, desc, enabled):
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="frame")
