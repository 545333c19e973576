"""Renders a policy's episodes in the true environment to a video (offscreen, EGL by default).

    hetpg-render --run runs/usv-het-n10-s0 --out usv.mp4   # the run's final policy
    hetpg-render --domain auv --out auv.mp4                 # the default initial policy
    hetpg-render --domain usv --out usv.gif --camera overhead --episodes 3
    hetpg-render --domain point --out frames/               # a folder of PNG frames

One frame per control step (physics substeps in between), so at --fps 10 the point robot and
the USV (Delta = 0.5 s) play 5x faster than real time and the AUV (Delta = 0.2 s) 2x. The video
shows the trail of true positions, the USBL measurements (magenta; the latest three larger) and
a magenta circle of radius sigma(r), the noise standard deviation at the robot (hetpg/render.py).
MUJOCO_GL defaults to egl without a display; set MUJOCO_GL=osmesa for the software fallback.
"""

import argparse
import os
import sys

try:
    from hetpg import domains, render
    from hetpg.cli import (existing_path, non_negative_int, option_message, positive_float,
                           positive_int)
    from hetpg.runs import RunDirectoryError, read_config, read_policy
except (ImportError, RuntimeError, OSError) as _error:
    # mujoco refuses an unknown MUJOCO_GL, and dm_control an unusable EGL, when first imported.
    if "GL" not in str(_error):
        raise
    sys.exit(f"hetpg-render: error: no OpenGL backend for MUJOCO_GL="
             f"{os.environ.get('MUJOCO_GL')!r}: {_error}\nOn a machine without a GPU or display "
             "use MUJOCO_GL=egl (Mesa's llvmpipe); if EGL is unavailable, use the software "
             "fallback: apt-get install libosmesa6 and run with MUJOCO_GL=osmesa.")


# render_video's arguments that name an option in their errors ("camera: the model has no ...").
OPTIONS = {"out": "--out", "camera": "--camera", "width": "--width", "height": "--height",
           "width/height": "--width/--height", "fps": "--fps", "episodes": "--episodes",
           "steps": "--steps"}


def output(text):
    """--out's type: a format render_video writes, checked before anything renders."""
    try:
        render.output_format(text)
    except ValueError as error:  # "out: expected ..."; argparse puts "argument --out: " first
        raise argparse.ArgumentTypeError(str(error).removeprefix("out: ")) from None
    return text


def parser():
    p = argparse.ArgumentParser(prog="hetpg-render", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--run", type=existing_path, default=None,
                   help="run directory: render its final policy (policy.npz)")
    p.add_argument("--domain", choices=domains.NAMES, default=None,
                   help="domain (with no --run: its default initial policy)")
    p.add_argument("--out", type=output, required=True,
                   help="output: .mp4 (H.264), .gif, or a folder (no suffix / trailing /) of PNGs")
    p.add_argument("--camera", default=render.DEFAULT_CAMERA, help="model camera name")
    p.add_argument("--width", type=positive_int, default=640)
    p.add_argument("--height", type=positive_int, default=480)
    p.add_argument("--fps", type=positive_float, default=render.DEFAULT_FPS,
                   help="video frame rate (one frame per control step)")
    p.add_argument("--episodes", type=positive_int, default=1, help="episodes back to back")
    p.add_argument("--seed", type=non_negative_int, default=0,
                   help="environment (USBL noise) seed")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="control steps per episode (default: the run's or the task's horizon)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def policy_to_render(args, p):
    """(domain name, policy, horizon) from --run and/or --domain; argparse errors otherwise."""
    if args.run is None and args.domain is None:
        p.error("give --run RUN_DIR (its final policy) or --domain NAME (its initial policy)")
    if args.run is None:
        domain = domains.get(args.domain)
        return domain.name, domain.make_policy(), None
    try:
        config = read_config(args.run)
        policy = read_policy(args.run)
    except (RunDirectoryError, ValueError, OSError, KeyError) as error:
        p.error(f"argument --run: {error}")
    if args.domain is not None and args.domain != config.domain:
        p.error(f"argument --domain: {args.domain} contradicts the run's domain "
                f"{config.domain!r} ({args.run}/config.json)")
    return config.domain, policy, config.horizon


def main(argv=None):
    p = parser()
    args = p.parse_args(argv)
    domain, policy, horizon = policy_to_render(args, p)
    try:
        result = render.render_video(
            domain, policy, args.out, episodes=args.episodes, seed=args.seed, width=args.width,
            height=args.height, fps=args.fps, camera=args.camera, steps=args.steps or horizon,
            progress=not args.no_progress)
    except render.RenderBackendError as error:
        p.exit(2, f"{p.prog}: error: {error}\n")
    except ValueError as error:
        p.error(option_message(error, OPTIONS))
    returns = ", ".join(f"{r:.1f}" for r in result.returns)
    print(f"{result.path}: {result.frames} frames {result.width}x{result.height} at "
          f"{result.fps:g} fps ({result.format}); true return per episode: {returns}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
