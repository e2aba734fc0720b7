"""Reproduce Figs. 3-8, the IAE values and the IAFC comparison of Ho, Wong & Rad (2008).

    python experiments/paper_figures.py --out paper_results
    python experiments/paper_figures.py --quick --out /tmp/paper_quick   # 3 s horizons

All the work is in :func:`fuzzyctl.studies.paper.reproduce_paper`; see its module for what is
written and how the integration step is chosen.
"""

from __future__ import annotations

import argparse
import sys

from fuzzyctl.studies.paper import QUICK_HORIZON, QUICK_SEEDS, format_iae_table, reproduce_paper


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Reproduce the paper's Figs. 3-8, IAE table and IAFC survival study.")
    parser.add_argument("--out", default="paper_results",
                        help="output folder (default: %(default)s)")
    parser.add_argument("--quick", action="store_true",
                        help=f"short runs ({QUICK_HORIZON:g} s, {QUICK_SEEDS} IAFC seeds): "
                        "a smoke test, not the paper's results")
    parser.add_argument("--no-progress", action="store_true", help="hide progress bars")
    args = parser.parse_args(argv)
    result = reproduce_paper(args.out, progress=not args.no_progress, quick=args.quick)
    print(format_iae_table(result["rows"]))
    for key, group in result["survival"]["groups"].items():
        print(f"IAFC {key} projection: {group['survived']}/{group['runs']} survive")
    print(f"{len(result['files'])} files in {result['out_dir']} "
          f"({result['elapsed_s']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
