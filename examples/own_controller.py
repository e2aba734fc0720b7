"""Your own controller in the testbed: PD (compiled with numba) and LQR (designed with
python-control on the linearised cart-pole, written in Python) against the paper's AFBC on
the same physics: Example 1 on the analytic ODE and on the MuJoCo cart-pole.

The laws are in ``own_controller_laws.py`` beside this file. PD is named by its spec (a
file and a factory, as an experiment file's ``controller = "..."`` or ``--controller``
would name it); LQR is passed as an object. Both go through the same ``fuzzyctl.rollout``,
verdict and metrics as the built-in laws; then PD writes a whole results folder through
``run_experiment`` (config, trajectory, metrics, plot, and without ``--quick`` a video).
Needs python-control (``pip install "fuzzyctl[control]"``).

    python examples/own_controller.py [--quick] [--out results]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from own_controller_laws import lqr  # beside this script

import fuzzyctl

HERE = Path(__file__).resolve().parent
PD_SPEC = f"{HERE / 'own_controller_laws.py'}:pd"


def row(name: str, backend: str, traj: fuzzyctl.Trajectory) -> dict:
    metrics = fuzzyctl.compute_metrics(traj)  # judged from its derived transient
    engine = traj.meta["engine"]  # compiled / callback (MuJoCo), compiled / python (ODE)
    if traj.meta.get("law_engine") == "python" and engine != "python":
        engine += ", law in Python"
    drift = (float(np.max(np.abs(traj.qpos[:, 0]))) if traj.qpos is not None else None)
    return {"controller": name, "backend": backend, "engine": engine, "iae": metrics["iae"],
            "late": metrics["max_error_after_transient"], "max_u": metrics["max_control"],
            "verdict": metrics["summary"], "drift": drift}


def table(rows: list[dict]) -> str:
    head = ("| controller | backend | engine | IAE (rad s) | max abs(e) after the transient "
            "(rad) | max abs(u) (N) | verdict | max abs(cart) (m) |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        drift = "-" if r["drift"] is None else f"{r['drift']:.3g}"
        lines.append(f"| {r['controller']} | {r['backend']} | {r['engine']} | {r['iae']:.4g} | "
                     f"{r['late']:.3g} | {r['max_u']:.3g} | {r['verdict']} | {drift} |")
    return "\n".join(lines)


NOTES = """\
What each controller knows (an honest comparison):
* AFBC (the paper's law): no model of the pole; adapts two scalars per fuzzy step.
* PD: no model in the law, but its gains (kp = 100, kd = 20) were chosen on the linearised
  pole (x_2' = 15.8 x_1 + 1.46 u); it has no feedforward, so it lags the reference.
* LQR: the linearised nominal model twice, in the gain (Q = diag(100, 1), R = 0.01) and
  in the feedforward of y_m''; it would lose accuracy as the plant leaves the model (mass,
  length changes: `fuzzyctl sweep` with controllers = [...] measures that).
* None of them controls the cart: the rail is unbounded in Wang's example, so the cart's
  drift (last column, MuJoCo) is part of every result."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="4 s (long enough to judge) instead of 20 s")
    parser.add_argument("--out", default="results", help="results root of the PD run")
    args = parser.parse_args()
    duration = 4.0 if args.quick else 20.0
    config = fuzzyctl.load_experiment("ex1_pendulum", (f"simulation.duration={duration}",))
    controllers = {"AFBC": "afbc", "PD": PD_SPEC, "LQR": lqr(config)}
    rows = []
    for backend in ("analytic", "mujoco"):
        for name, controller in controllers.items():
            traj = fuzzyctl.rollout(config, backend=backend, controller=controller)
            rows.append(row(name, backend, traj))
            r = rows[-1]
            print(f"{name} on {backend}: IAE = {r['iae']:.6g} rad s over {duration:g} s, "
                  f"engine: {r['engine']}, verdict: {r['verdict']}")
    print()
    print(table(rows))
    print()
    print(NOTES)
    # The experiment-file route: controller = "<file>:pd", a whole results folder.
    spec = fuzzyctl.load_experiment("ex1_pendulum", (f"simulation.duration={duration}",
                                                     f"controller={PD_SPEC!r}"))
    record = fuzzyctl.run_experiment(spec, backend="mujoco", out=args.out,
                                     video=not args.quick)
    print(f"\nPD results folder: {record.path} ({', '.join(record.files)})")


if __name__ == "__main__":
    main()
