"""How closely ``simulation.law_at = "stages"`` reproduces the continuous-time controller.

    MUJOCO_GL=egl .venv/bin/python benchmarks/law_at_stages.py [--duration 20]

For Ex. 1 (cart-pole, AFBC, input disturbance on, h = 0.01) and Ex. 3 (arm with the DC
motor, AFBC, h = 0.001, without and with the file's output noise): the max gaps over the
horizon between the analytic simulator in mode "rk4" (an RK4 of the analytic plant with
the law at every stage) and each MuJoCo engine with the law at RK4's stages, whether the
two engines are equal bit for bit, the same gaps for the default ``law_at = "steps"``
(the sampled-data controller), and, for the noisy arm, what a 1e-15 rad change of x0
does to the analytic run alone (the loop's own amplification of round-off). Also the
compiled engine's wall time per physics step in both modes. The README's "Engines"
section quotes this script's output (~2 min on 2 cores, after the first compile).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from fuzzyctl.config.spec import load_experiment
from fuzzyctl.runner import rollout_mujoco
from fuzzyctl.sim.analytic import simulate

CASES = (
    ("Ex. 1 cart-pole", "ex1_pendulum", 0.01, ()),
    ("Ex. 3 arm + motor, no noise", "ex3_arm_tracking", 0.001, ("simulation.noise_variance=0",)),
    ("Ex. 3 arm + motor, noise", "ex3_arm_tracking", 0.001, ()),
)


def gaps(a, b) -> str:
    n = min(len(a), len(b))
    return " ".join(f"{v:.1e}" for v in np.max(np.abs(a.x[:n] - b.x[:n]), axis=0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="horizon (s)")
    args = parser.parse_args()
    T = args.duration
    print(f"max |x_mujoco - x_analytic_rk4| over {T:g} s (per state: angle, rate[, torque])")
    for label, name, h, extra in CASES:
        cfg = load_experiment(name, ("simulation.law_at=stages", f"mujoco.timestep={h}",
                                     f"simulation.step={h}", *extra))
        settings = dataclasses.replace(cfg.simulation, duration=T, mode="rk4")
        analytic = simulate(cfg.build_plant(), cfg.build_controller(), cfg.reference,
                            np.array(cfg.x0), settings)
        runs, seconds = {}, {}
        for law_at in ("stages", "steps"):
            run = dataclasses.replace(cfg, simulation=dataclasses.replace(cfg.simulation,
                                                                          law_at=law_at))
            for engine in ("compiled", "callback") if law_at == "stages" else ("compiled",):
                start = time.perf_counter()
                runs[law_at, engine] = rollout_mujoco(run, run.build_controller(),
                                                      duration=T, engine=engine)
                seconds[law_at, engine] = time.perf_counter() - start
        same = all(np.array_equal(getattr(runs["stages", "compiled"], f),
                                  getattr(runs["stages", "callback"], f))
                   for f in ("x", "y", "u", "z", "adaptive", "qpos"))
        steps = len(analytic) - 1
        print(f"{label} (h = {h}):")
        print(f"  stages, compiled: {gaps(runs['stages', 'compiled'], analytic)}")
        print(f"  stages, callback: {gaps(runs['stages', 'callback'], analytic)}")
        print(f"  engines bit-identical: {same}")
        print(f"  steps (default), compiled: {gaps(runs['steps', 'compiled'], analytic)}")
        print("  compiled engine per physics step: "
              f"stages {seconds['stages', 'compiled'] / steps * 1e6:.2f} us, "
              f"steps {seconds['steps', 'compiled'] / steps * 1e6:.2f} us (incl. setup)")
        if cfg.simulation.noise_variance > 0:
            x0 = np.array(cfg.x0)
            x0[0] += 1e-15
            nudged = simulate(cfg.build_plant(), cfg.build_controller(), cfg.reference, x0,
                              settings)
            print(f"  analytic vs analytic with x0[0] + 1e-15: {gaps(nudged, analytic)}")


if __name__ == "__main__":
    main()
