"""The paper's controllers on physics it never tested: friction, damping, end stops, force,
torque and voltage limits, mass and length +-30 %, more sensor noise (MuJoCo).

    python experiments/physics_variants.py --out results/physics
    python experiments/physics_variants.py --quick --out /tmp/physics_quick   # 2 s, subset

All the work is in :func:`fuzzyctl.studies.physics.write_physics_table` (the variants are
:mod:`fuzzyctl.studies.physics_variants`); see its module for what each column means.
"""

from __future__ import annotations

import argparse
import sys

from fuzzyctl.studies.physics import QUICK_HORIZON, format_physics_table, write_physics_table
from fuzzyctl.sweep.spec import POOLS


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Run AFBC, IAFC and ideal backstepping on MuJoCo variants of the "
        "cart-pole (Ex. 1) and the arm (Ex. 3) and write a table of IAE, max |u| and "
        "boundedness.")
    parser.add_argument("--out", default="results/physics",
                        help="output folder (default: %(default)s)")
    parser.add_argument("--quick", action="store_true",
                        help=f"{QUICK_HORIZON:g} s horizons and a subset of the variants: a "
                        "smoke test, not the results")
    parser.add_argument("--workers", type=int, default=None,
                        help="parallel runs (default: every CPU; 0 = one after the other)")
    parser.add_argument("--pool", choices=POOLS, default="threads",
                        help="threads of this process or spawned processes "
                        "(default: %(default)s)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    args = parser.parse_args(argv)
    if args.workers is not None and args.workers < 0:
        parser.error(f"--workers must be >= 0, got {args.workers}")
    result = write_physics_table(args.out, quick=args.quick, progress=not args.no_progress,
                                 workers=args.workers, pool=args.pool)
    print(format_physics_table(result["rows"], quick=args.quick))
    failed = sum(r["status"] == "failed" for r in result["rows"])
    print(f"{len(result['rows'])} runs ({failed} failed), {len(result['files'])} files in "
          f"{result['out_dir']} ({result['elapsed_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
