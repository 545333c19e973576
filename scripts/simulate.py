"""Steps a suite task with a hand-written heading controller and renders it to a video.

    python scripts/simulate.py --domain usv --out runs/usv-demo.mp4

The placeholder main job until the learner lands: it shows the environment end to end (USBL
measurements in, actions out, offscreen EGL rendering) and prints the episode's true return.
The controller steers toward the goal from the noisy USBL position; it is a demonstration, not
the paper's method.
"""

import argparse
import os
import pathlib
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v2 as imageio  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import envs  # noqa: E402


def heading_controller(domain, observation, goal, spec):
    """Points the robot at the goal as the USBL sees it; clipped to the action spec."""
    error = np.asarray(goal[:2]) - observation["usbl"][:2]
    if domain == "point":
        action = 0.1 * error - 0.5 * observation["velocity"]
    elif domain == "usv":
        bearing = np.arctan2(error[1], error[0])
        turn = np.angle(np.exp(1j * (bearing - observation["heading"][0])))
        action = np.array([turn])
    else:
        bearing = np.arctan2(error[1], error[0])
        turn = np.angle(np.exp(1j * (bearing - observation["orientation"][2])))
        action = np.array([0.5, 1.0, 2.0 * turn - observation["body_rates"][2]])
    return np.clip(action, spec.minimum, spec.maximum)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default="usv", choices=sorted({d for d, _ in envs.ALL_TASKS}))
    parser.add_argument("--task", default="navigate")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--camera", default="tracking")
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--out", type=pathlib.Path, default=None,
                        help="video file (.mp4 or .gif); default runs/<domain>-demo.mp4")
    args = parser.parse_args(argv)

    env = envs.load(args.domain, args.task, task_kwargs={"random": args.seed})
    out = args.out or pathlib.Path("runs") / f"{args.domain}-demo.mp4"
    out.parent.mkdir(parents=True, exist_ok=True)
    spec = env.action_spec()
    goal = env.task.GOAL
    fps = round(1.0 / env.control_timestep())
    timestep = env.reset()
    total = 0.0
    frames = [env.physics.render(args.height, args.width, camera_id=args.camera)]
    for _ in tqdm(range(round(env._step_limit)), desc=f"{args.domain} episode", unit="step"):
        timestep = env.step(heading_controller(args.domain, timestep.observation, goal, spec))
        total += timestep.reward
        frames.append(env.physics.render(args.height, args.width, camera_id=args.camera))
    partial = out.with_name(out.stem + ".partial" + out.suffix)
    imageio.mimwrite(partial, frames, fps=fps)
    partial.replace(out)  # atomic: a killed run leaves no half-written video behind
    distance = np.linalg.norm(env.physics.position() - np.asarray(goal))
    print(f"{args.domain}/{args.task}: true return {total:.1f}, final distance to goal "
          f"{distance:.1f} m, video {out} ({len(frames)} frames at {fps} fps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
