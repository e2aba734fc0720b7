"""Bring your own robot through the Python API: an MJCF model and a plant spec (an
experiment file with no analytic plant and no controller table), the controller derived
from the model, checked, run on MuJoCo, judged.

    python examples/own_robot.py                   # 20 s
    python examples/own_robot.py --quick           # 4 s (long enough to judge)
    python examples/own_robot.py --out my_robot/   # where the two files are written

The robot is a 0.5 m, 1 kg link hanging from a hinge with a torque motor (+-20 N m); the
spec asks its angle to track 0.3 sin t. Replace MODEL and SPEC by your own (the README's
"Bring your own robot" lists every key). Exit status 0 when the run tracked, 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import fuzzyctl

QUICK_DURATION = 4.0  # s

MODEL = """\
<mujoco model="my_arm">
  <compiler angle="radian"/>
  <worldbody>
    <body name="link" pos="0 0 1">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0.05"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.5" size="0.03" mass="1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder_motor" joint="shoulder" ctrllimited="true" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
"""

SPEC = """\
name = "my_arm"
description = "a hanging 0.5 m link tracking 0.3 sin t"
x0 = [0.0, 0.0]                 # (q, q')

[reference]                     # y_m = 0.3 sin t
amplitudes = [0.3]
frequencies = [1.0]

[simulation]
duration = {duration}           # s

[mujoco]
model = "my_arm.xml"            # relative to this file
joint = "shoulder"
actuator = "shoulder_motor"
timestep = 0.002                # s
integrator = "RK4"
"""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_DURATION:g} s horizon")
    parser.add_argument("--out", type=Path, help="folder for my_arm.xml and my_arm.toml "
                        "(default: a temporary folder)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.out or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "my_arm.xml").write_text(MODEL)
        spec = folder / "my_arm.toml"
        spec.write_text(SPEC.format(duration=QUICK_DURATION if args.quick else 20.0))

        # What `fuzzyctl check my_arm.toml` prints: the checks, and the derived controller.
        print(fuzzyctl.check_spec(spec).text())
        config = fuzzyctl.load_experiment(spec)  # the [afbc] table derived from the model
        traj = fuzzyctl.rollout(config, backend="mujoco")
    metrics = fuzzyctl.compute_metrics(traj)
    print(f"{config.name}: IAE = {metrics['iae']:.6g} rad s over {metrics['duration']:g} s, "
          f"max|u| = {metrics['max_control']:.4g} N m, verdict: {metrics['summary']}")
    return 0 if metrics["success"] else 1


if __name__ == "__main__":
    sys.exit(main())
