"""The paper's Figs. 3-8 re-drawn from our runs, and every controller of an experiment
overlaid (``compare_<experiment>.png``).

The estimate panels come from :func:`fuzzyctl.outputs.plots.adaptive_panels`, which
:mod:`fuzzyctl.runner` also plots for a single AFBC run.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from fuzzyctl.outputs.plots import adaptive_panels, plot_comparison, plot_paper_figure, save_figure

if TYPE_CHECKING:  # the runner imports this module: no import of the runner from here
    from fuzzyctl.studies.steps import RunResult

#: The paper's experiments, in the order of its figures.
EXPERIMENTS = (
    "ex1_pendulum", "ex2_tracking", "ex2_regulation", "ex3_arm_tracking", "ex3_arm_regulation",
)

CONTROLLER_NAMES = {
    "afbc": "AFBC (proposed)",
    "iafc": "IAFC (Wang)",
    "ideal": "ideal backstepping (exact model)",
}


# --------------------------------------------------------------------------- figures


@dataclass(frozen=True)
class PaperFigure:
    """One of the paper's Figs. 3-8.

    ``adaptive`` is the layout of the estimated-parameter panels: "none" (Fig. 3 shows
    only output and control), "joint" (all thetahat_i, psi_i in (c): Figs. 4-6) or
    "split" (thetahat_i in (c), psi_i in (d): Figs. 7-8).
    """

    number: int
    experiment: str
    controller: str
    adaptive: str
    caption: str


PAPER_FIGURES = (
    PaperFigure(3, "ex1_pendulum", "iafc", "none",
                r"Fig. 3: inverted pendulum, IAFC (Wang), $y_m = (\pi/30)\sin t$"),
    PaperFigure(4, "ex1_pendulum", "afbc", "joint",
                r"Fig. 4: inverted pendulum, proposed AFBC, $y_m = (\pi/30)\sin t$"),
    PaperFigure(5, "ex2_tracking", "afbc", "joint",
                r"Fig. 5: second-order system, AFBC, $y_m = (\pi/5)(\sin t + 0.3\sin 3t)$"),
    PaperFigure(6, "ex2_regulation", "afbc", "joint",
                r"Fig. 6: second-order system, AFBC, $y_m = 0$"),
    PaperFigure(7, "ex3_arm_tracking", "afbc", "split",
                r"Fig. 7: one-link robot, AFBC, $y_m = (\pi/5)(\sin 0.5t + 0.5\sin 1.5t)$"),
    PaperFigure(8, "ex3_arm_regulation", "afbc", "split",
                r"Fig. 8: one-link robot, AFBC, $y_m = 0$"),
)


def _figure_title(caption: str, run: RunResult) -> str:
    choice, traj = run.choice, run.choice.trajectory
    note = f"step {choice.step:g} s"
    if choice.diverged_steps:
        note += " (diverged at " + ", ".join(f"{s:g}" for s in choice.diverged_steps) + " s)"
    if not traj.success:
        note += f"; DIVERGED at t = {traj.t[-1]:.2f} s"
    lines = [caption, note]
    if run.check is not None:
        lines.append(run.check.plain())
    return "\n".join(lines)


def write_figures(out: Path, results: Mapping[tuple[str, str], RunResult]) -> list[Path]:
    """fig3.png..fig8.png and compare_<experiment>.png, each with its .svg."""
    files = []
    for spec in PAPER_FIGURES:
        run = results[(spec.experiment, spec.controller)]
        traj = run.choice.trajectory
        fig = plot_paper_figure(
            {CONTROLLER_NAMES[spec.controller]: traj},
            title=_figure_title(spec.caption, run),
            adaptive_labels=adaptive_panels(run.config, spec.adaptive))
        path = save_figure(fig, out / f"fig{spec.number}.png")
        files += [path, path.with_suffix(".svg")]
    for name in EXPERIMENTS:
        runs = {CONTROLLER_NAMES[c]: r.choice.trajectory for (e, c), r in results.items()
                if e == name}
        cfg = next(r.config for (e, _), r in results.items() if e == name)
        title = textwrap.fill(f"{cfg.description}: controllers compared", 70)
        fig = plot_comparison(runs, title=title)
        path = save_figure(fig, out / f"compare_{name}.png")
        files += [path, path.with_suffix(".svg")]
    return files
