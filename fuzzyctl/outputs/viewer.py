"""Replay a saved run in MuJoCo's interactive viewer: ``fuzzyctl view RUN``.

Nothing is simulated: the viewer shows the recorded poses (``traj.qpos``; for an analytic
run of an experiment with a ``[mujoco]`` table, the model's ``qpos0`` with the tracked
joint at x_1) at the recorded times, in real time (``speed`` x), looping until the window
is closed. The viewer needs a display: on a machine without one (no ``DISPLAY`` or
``WAYLAND_DISPLAY`` on Linux) :func:`view_run` refuses with
:class:`DisplayUnavailableError`, saying what to do instead (``fuzzyctl render``). The
viewer runs in a child process whose MuJoCo uses GLFW (see :func:`view_run`); tried
under ``xvfb-run`` on this project's machine (Mesa llvmpipe): the run replays.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from fuzzyctl.errors import ConfigError, FuzzyctlError


class DisplayUnavailableError(FuzzyctlError):
    """There is no display for MuJoCo's viewer window."""


def display_available(environ: dict | None = None, platform: str | None = None) -> bool:
    """True where a window can open (:func:`fuzzyctl.outputs.gl.has_display`)."""
    from fuzzyctl.outputs.gl import has_display

    return has_display(environ, platform)


def replay_poses(model, traj, joint: str) -> np.ndarray:
    """The (K, nq) poses to show: ``traj.qpos``, or ``qpos0`` with the joint at x_1."""
    from fuzzyctl.plants.mujoco.models import joint_id

    address = int(model.jnt_qposadr[joint_id(model, joint)])
    if traj.qpos is not None:
        poses = np.array(traj.qpos, dtype=float)
    else:
        poses = np.tile(np.asarray(model.qpos0, dtype=float), (len(traj.t), 1))
    poses[:, address] = np.asarray(traj.x, dtype=float)[:, 0]
    return poses


def replay(model, data, times: np.ndarray, poses: np.ndarray, *, is_running: Callable[[], bool],
           sync: Callable[[], None], speed: float = 1.0, loop: bool = True,
           clock: Callable[[], float] = time.monotonic,
           sleep: Callable[[float], None] = time.sleep) -> int:
    """Show ``poses[k]`` at wall time ``(times[k] - times[0]) / speed``, calling ``sync``
    after each; once through, or again and again with ``loop`` while ``is_running()``.
    Poses whose time has passed are skipped (a slow display drops frames, never lags).
    Returns the number of poses shown."""
    import mujoco

    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"speed must be a finite number > 0, got {speed!r}")
    shown = 0
    elapsed = (np.asarray(times, dtype=float) - float(times[0])) / speed
    while is_running():
        start = clock()
        k = 0
        while k < len(elapsed) and is_running():
            now = clock() - start
            # the last pose whose time has come: skip the ones a slow display missed
            k = max(k, int(np.searchsorted(elapsed, now, side="right")) - 1)
            data.qpos[:] = poses[k]
            data.time = float(times[k])
            mujoco.mj_forward(model, data)
            sync()
            shown += 1
            k += 1
            if k < len(elapsed):
                sleep(max(0.0, elapsed[k] - (clock() - start)))
        if not loop:
            break
        sleep(0.5)  # a pause before the next pass
    return shown


def view_run(run_dir: str | Path, *, speed: float = 1.0, loop: bool = True) -> int:
    """Open MuJoCo's viewer on the run's model and replay the run; returns when the window
    is closed (or, without ``loop``, after one pass) with the viewer process's exit status.

    The viewer runs in a child process (``python -m fuzzyctl.outputs.viewer``) whose MuJoCo uses
    GLFW (:func:`fuzzyctl.outputs.gl.viewer_environment`): this process may already have loaded
    MuJoCo with the headless EGL backend, which the viewer's window cannot use.

    Raises:
        DisplayUnavailableError: no display here.
        ResultsError: not a complete run folder.
        ConfigError: the experiment has no [mujoco] table, or a bad ``speed``.
        RuntimeError: the viewer process died (a crash in MuJoCo's viewer or its OpenGL).
    """
    import subprocess

    from fuzzyctl.outputs.gl import viewer_environment

    run = _checked(run_dir, speed)
    command = [sys.executable, "-m", "fuzzyctl.outputs.viewer", str(run.path),
               "--speed", repr(speed)]
    status = subprocess.run(command + ([] if loop else ["--once"]),
                            env=viewer_environment(), check=False).returncode
    if status < 0:
        raise RuntimeError(f"MuJoCo's viewer process died (signal {-status}); "
                           f"`fuzzyctl render {run.path}` makes a video instead")
    return status


def _checked(run_dir: str | Path, speed: float):
    """The run, if it can be viewed here."""
    from fuzzyctl.outputs.results import load_run

    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"--speed must be a finite number > 0, got {speed!r}")
    run = load_run(run_dir)
    if run.config.mujoco is None:
        raise ConfigError(f"{run.path}: the experiment has no [mujoco] table, so there is no "
                          "model to show; view a run made with --backend mujoco")
    if not display_available():
        raise DisplayUnavailableError(
            "no display to open MuJoCo's viewer on (neither DISPLAY nor WAYLAND_DISPLAY is "
            f"set: a headless machine or an ssh session without -X); render the run to a "
            f"video instead: fuzzyctl render {run.path}")
    return run


def _view_here(run_dir: str, *, speed: float, loop: bool) -> int:
    """The viewer itself, in this process (MuJoCo must load with GLFW here)."""
    import mujoco
    import mujoco.viewer

    from fuzzyctl.plants.mujoco.plant import configured_model

    run = _checked(run_dir, speed)
    model = configured_model(run.config.mujoco)
    data = mujoco.MjData(model)
    poses = replay_poses(model, run.trajectory, run.config.mujoco.joint)
    with mujoco.viewer.launch_passive(model, data) as handle:
        return replay(model, data, np.asarray(run.trajectory.t), poses,
                      is_running=handle.is_running, sync=handle.sync, speed=speed, loop=loop)


def main(argv: list[str] | None = None) -> None:
    """``python -m fuzzyctl.outputs.viewer RUN [--speed S] [--once]``: the viewer process."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m fuzzyctl.outputs.viewer")
    parser.add_argument("run_dir")
    parser.add_argument("--speed", type=float, default=1.0)
    parser.add_argument("--once", action="store_true")
    args = parser.parse_args(argv)
    try:
        shown = _view_here(args.run_dir, speed=args.speed, loop=not args.once)
        print(f"replayed {shown} poses of {args.run_dir}")
    except FuzzyctlError as exc:
        print(f"fuzzyctl view: error: {exc}", file=sys.stderr)
        sys.stdout.flush()
        os._exit(2)
    sys.stdout.flush()
    sys.stderr.flush()
    # Straight out: MuJoCo's viewer thread can crash in GLFW's teardown at interpreter
    # exit (seen under Xvfb) after the window is gone; there is nothing left to clean up.
    os._exit(0)


if __name__ == "__main__":
    main()
