"""The paper's Example 1 (Wang's inverted pendulum tracking (pi/30) sin t) through the
Python API: the same experiment file on the analytic ODE and on the MuJoCo cart-pole, the
IAE and the verdict of each, and one figure with both.

    python examples/paper_ex1.py                     # 20 s, the horizon of the paper's figures
    python examples/paper_ex1.py --quick             # 4 s (long enough to judge)
    python examples/paper_ex1.py --out ex1.png       # where the figure goes

Exit status 0 when both runs tracked (see the README's "Verdicts"), 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys

import fuzzyctl

QUICK_DURATION = 4.0  # s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help=f"{QUICK_DURATION:g} s horizon")
    parser.add_argument("--out", default="ex1_analytic_vs_mujoco.png", help="figure (PNG)")
    args = parser.parse_args(argv)

    # Overrides use the `--set` syntax of `fuzzyctl run` (values are TOML).
    overrides = (f"simulation.duration={QUICK_DURATION}",) if args.quick else ()
    config = fuzzyctl.load_experiment("ex1_pendulum", overrides)

    runs = {}
    tracked = True
    for backend in ("analytic", "mujoco"):
        traj = fuzzyctl.rollout(config, backend=backend)  # the paper's law (config.controller)
        metrics = fuzzyctl.compute_metrics(traj)  # IAE two ways, and the verdict
        print(f"{backend}: IAE = {metrics['iae']:.6g} rad s over {metrics['duration']:g} s, "
              f"max|u| = {metrics['max_control']:.4g} N, verdict: {metrics['summary']}")
        runs[f"AFBC, {backend}"] = traj
        tracked = tracked and metrics["success"]

    figure = fuzzyctl.plot_comparison(runs, title=f"{config.name}: analytic ODE vs MuJoCo")
    print(f"figure: {fuzzyctl.save_figure(figure, args.out)}")
    return 0 if tracked else 1


if __name__ == "__main__":
    sys.exit(main())
