"""Render a run to MP4 through the Python API: the paper's Ex. 1 on the MuJoCo cart-pole,
the model compiled once and given both to the rollout and to the renderer.

    python examples/render_video.py                       # 5 s, 640x480 at 30 fps
    python examples/render_video.py --quick               # 4 s, 320x240 at 15 fps
    python examples/render_video.py --out ex1.mp4

The video shows the cart-pole, a green ghost at the reference pose, time and error in the
frame and a strip plot of x_1 and y_m below (``fuzzyctl.render_video``'s options turn each
off). Rendering is off-screen (EGL, no display or GPU needed).
"""

from __future__ import annotations

import argparse
import sys

import fuzzyctl

# Before anything imports mujoco: MuJoCo picks its OpenGL backend once, at import.
fuzzyctl.ensure_gl_backend()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="4 s (long enough to judge), 320x240 at 15 fps")
    parser.add_argument("--out", default="ex1_pendulum.mp4", help="MP4 file")
    args = parser.parse_args(argv)
    duration, fps, width, height = (4.0, 15, 320, 240) if args.quick else (5.0, 30, 640, 480)

    config = fuzzyctl.load_experiment("ex1_pendulum", (f"simulation.duration={duration}",))
    model = fuzzyctl.compiled_model(config)  # the MjModel of config.mujoco, compiled once
    law = config.build_controller()  # the experiment's controller (AFBC) as a pure law
    traj = fuzzyctl.rollout_mujoco(config, law, model=model)
    print(f"{config.name}: {len(traj)} samples, {traj.message}, "
          f"verdict: {fuzzyctl.compute_metrics(traj)['summary']}")
    path = fuzzyctl.render_video(traj, model, joint=config.mujoco.joint, path=args.out,
                                 fps=fps, width=width, height=height)
    print(f"video: {path} ({fps} fps, {width}x{height} view)")
    return 0 if traj.success else 1


if __name__ == "__main__":
    sys.exit(main())
