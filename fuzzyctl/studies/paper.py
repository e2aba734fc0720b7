"""Reproduce Section 6 of Ho, Wong & Rad (2008): Figs. 3-8, the IAE values, and the IAFC
comparison of Example 1, as files in one folder.

Two choices the paper leaves to us are made here, in the open:

* **The step.** The paper prints 0.01 s. With its gains and the seeded output noise some
  runs diverge there (the tanh term's gain (thetahat phi)^2 / lambda grows until RK4 at
  0.01 s is unstable). :func:`choose_step` runs the printed step first and, only if that
  diverges, successively smaller steps, holding each noise sample for the printed step
  (``simulation.noise_period``) so the noise process stays the paper's. Every attempt is
  returned and written to the table: which step was used, and why.
* **What "IAE" means.** Both the integral of |e| and the paper-style sum of |e_k| on the
  printed 0.01 s grid are reported (EQUATIONS.md, open point 6).

``reproduce_paper(out_dir)`` writes::

    fig3.png ... fig8.png          the paper's figures (Fig. 3 IAFC, Figs. 4-8 AFBC)
    compare_<experiment>.png       every controller of an experiment overlaid
    <experiment>_<controller>.npz  each trajectory (fuzzyctl.trajectory.Trajectory)
    iae_table.md/.csv/.json        one row per experiment and controller
    iafc_survival.md/.json/.png    Ex. 1's IAFC over random initialisations, +- projection
    manifest.json                  configs, overrides, seeds, versions, git revision
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import textwrap
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from fuzzyctl.config import apply_overrides, from_data, to_data
from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.experiment import ExperimentConfig, read_experiment_data
from fuzzyctl.io import write_json, write_text
from fuzzyctl.laws.iafc import IndirectAdaptiveFuzzy
from fuzzyctl.metrics import TRANSIENT, compute_metrics
from fuzzyctl.plots import (
    AdaptivePanel,
    plot_comparison,
    plot_paper_figure,
    plot_survival,
    save_figure,
)
from fuzzyctl.progress import progress_bar
from fuzzyctl.provenance import run_metadata
from fuzzyctl.sim.analytic import SimulationSettings, simulate
from fuzzyctl.tables import fmt, md_cell
from fuzzyctl.trajectory import Trajectory

#: Steps tried by :func:`choose_step`, largest first (the printed step always comes first).
STEP_CANDIDATES = (0.01, 0.005, 0.002, 0.001)
#: The paper's experiments, in the order of its figures.
EXPERIMENTS = (
    "ex1_pendulum", "ex2_tracking", "ex2_regulation", "ex3_arm_tracking", "ex3_arm_regulation",
)
#: quick=True: horizon (s) and number of IAFC seeds (for tests).
QUICK_HORIZON = 3.0
QUICK_SEEDS = 4
#: The IAFC comparison of Ex. 1: initialisation seeds 0..19.
SURVIVAL_SEEDS = tuple(range(20))
SURVIVAL_EXPERIMENT = "ex1_pendulum"

CONTROLLER_NAMES = {
    "afbc": "AFBC (proposed)",
    "iafc": "IAFC (Wang)",
    "ideal": "ideal backstepping (exact model)",
}


# --------------------------------------------------------------------------- step choice


def build_config(data: Mapping, overrides: Sequence[str] = ()) -> ExperimentConfig:
    """An experiment from already-read TOML data (as ``load_experiment`` does from a file).

    :func:`reproduce_paper` reads every experiment file once, at its start, and builds all
    its configs from that snapshot: one run never mixes two versions of a file.
    """
    return from_data(ExperimentConfig, apply_overrides(dict(data), tuple(overrides)))


@dataclass(frozen=True)
class Attempt:
    """One rollout tried by :func:`choose_step`.

    Attributes:
        step: integration step (s).
        noise_period: noise sample hold (s), the printed step.
        success: the rollout reached the horizon.
        message: the simulator's message ("completed" or why it stopped).
        t_reached: last simulated time (s).
        wall_time: seconds of computation.
        warnings: distinct floating-point warnings raised during the run (e.g. overflow
            just before a divergence), and ``n_warnings`` how many in all.
    """

    step: float
    noise_period: float | None
    success: bool
    message: str
    t_reached: float
    wall_time: float
    warnings: tuple[str, ...] = ()
    n_warnings: int = 0

    def describe(self) -> str:
        if self.success:
            return f"{self.step:g} s: bounded to t = {self.t_reached:g} s"
        return f"{self.step:g} s: {self.message}"

    def to_data(self) -> dict:
        data = dataclasses.asdict(self)
        data["warnings"] = list(self.warnings)
        return data


class StepChoice(NamedTuple):
    """What :func:`choose_step` returns; unpacks as ``(step, trajectory, tried)``.

    ``step`` is the largest step whose rollout stayed bounded; when none did, the step of
    the rollout that got furthest, and ``trajectory.success`` is False.
    """

    step: float
    trajectory: Trajectory
    tried: tuple[Attempt, ...]

    @property
    def bounded(self) -> bool:
        return bool(self.trajectory.success)

    @property
    def diverged_steps(self) -> list[float]:
        return [a.step for a in self.tried if not a.success]

    @property
    def reason(self) -> str:
        """One sentence for the table: which step, and why."""
        if not self.tried[0].success:
            prefix = "printed step diverged; " if self.bounded else "every step diverged; "
        else:
            prefix = "printed step bounded; "
        return prefix + "; ".join(a.describe() for a in self.tried)


def step_ladder(printed: float, candidates: Iterable[float]) -> list[float]:
    """The printed step, then every smaller candidate, largest first."""
    smaller = sorted({float(c) for c in candidates if c < printed * (1 - 1e-9)}, reverse=True)
    return [float(printed), *smaller]


def run_once(
    config: ExperimentConfig,
    controller: str,
    settings: SimulationSettings,
    *,
    progress: bool = False,
    meta: Mapping | None = None,
) -> tuple[Trajectory, Attempt]:
    """One rollout of ``controller`` on ``config``'s plant with ``settings``.

    A divergence is not an error here: the partial trajectory comes back with
    ``success=False`` and the :class:`Attempt` records where and why it stopped.
    """
    meta = {
        "experiment": config.name,
        "controller": controller,
        "step": settings.step,
        "noise_period": settings.noise_period,
        "noise_seed": settings.seed,
        "duration": settings.duration,
        **(meta or {}),
    }
    if controller == "iafc" and config.iafc is not None:
        meta |= {"iafc_seed": config.iafc.seed, "iafc_projection": config.iafc.projection}
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            traj = simulate(config.build_plant(), config.build_controller(controller),
                            config.reference, np.asarray(config.x0, dtype=float), settings,
                            progress=progress, meta=meta)
        except DivergenceError as exc:
            traj = exc.trajectory
    seen = tuple(dict.fromkeys(str(w.message) for w in caught if w.category is RuntimeWarning))
    attempt = Attempt(
        step=settings.step,
        noise_period=settings.noise_period,
        success=bool(traj.success),
        message=traj.message,
        t_reached=float(traj.t[-1]) if len(traj.t) else 0.0,
        wall_time=time.perf_counter() - start,
        warnings=seen,
        n_warnings=len(caught),
    )
    return traj, attempt


def choose_step(
    config: ExperimentConfig,
    candidates: Sequence[float] = STEP_CANDIDATES,
    *,
    controller: str | None = None,
    progress: bool = False,
) -> StepChoice:
    """Run at the printed step; if that diverges, at each smaller candidate in turn.

    The printed step is ``config.paper.step`` (else ``config.simulation.step``). Every
    attempt holds a noise sample for ``noise_period`` = the printed step (or the config's
    own ``noise_period``), so the noise sequence is the same at every step. Stops at the
    first bounded rollout.

    Returns:
        ``StepChoice(step, trajectory, tried)``: the largest bounded step and its
        trajectory, and every :class:`Attempt` in order. If no step is bounded, the
        furthest-reaching attempt (``trajectory.success`` is False).

    Raises:
        ConfigError: no candidate could be run (each was refused by
            :class:`SimulationSettings`, e.g. not dividing the noise period).
    """
    controller = controller or config.controller
    base = config.simulation
    printed = config.printed_step
    noise_period = base.noise_period if base.noise_period is not None else printed
    tried: list[Attempt] = []
    best: tuple[float, float, Trajectory] | None = None  # (t_reached, -step, trajectory)
    for step in step_ladder(printed, candidates):
        try:
            settings = dataclasses.replace(base, step=step, noise_period=noise_period)
        except ConfigError as exc:
            tried.append(Attempt(step, noise_period, False, f"skipped: {exc}", 0.0, 0.0))
            continue
        traj, attempt = run_once(config, controller, settings, progress=progress,
                                 meta={"printed_step": printed})
        tried.append(attempt)
        if attempt.success:
            return StepChoice(step, traj, tuple(tried))
        if best is None or (attempt.t_reached, -step) > best[:2]:
            best = (attempt.t_reached, -step, traj)
    if best is None:
        raise ConfigError(
            f"{config.name}: no step of {list(candidates)} could be run: "
            + "; ".join(a.message for a in tried)
        )
    return StepChoice(-best[1], best[2], tuple(tried))


#: A bounded step counts as resolved when the next smaller candidate changes the IAE by at
#: most IAE_TOLERANCE and the final adaptive estimates by at most ADAPTIVE_TOLERANCE.
IAE_TOLERANCE = 0.05
ADAPTIVE_TOLERANCE = 0.10


@dataclass(frozen=True)
class ResolutionCheck:
    """The chosen step's rollout repeated at the next smaller candidate step.

    Bounded is not resolved: close to RK4's stability limit a rollout can stay bounded
    while its control chatters and its estimates drift far from the small-step solution
    (the high-gain tanh term acts like a switching term, so the chattering, and the |z_i|
    that feeds thetahat_i', scale with the step). Changes are relative to the smaller step.

    Attributes:
        step: the smaller step (s).
        success: that rollout reached the horizon too.
        message: its simulator message.
        iae_change: |IAE(chosen) - IAE(smaller)| / IAE(smaller).
        max_control_change: the same for max |u|.
        adaptive_change: ||a(T; chosen) - a(T; smaller)|| / ||a(T; smaller)|| for the final
            adaptive state (None for a law without one).
        wall_time: seconds of computation.
    """

    step: float
    success: bool
    message: str
    iae_change: float | None
    max_control_change: float | None
    adaptive_change: float | None
    wall_time: float

    @property
    def resolved(self) -> bool:
        if not self.success or self.iae_change is None or self.iae_change > IAE_TOLERANCE:
            return False
        return self.adaptive_change is None or self.adaptive_change <= ADAPTIVE_TOLERANCE

    def describe(self) -> str:
        verdict = "resolved" if self.resolved else "NOT resolved"
        if not self.success:
            return f"at {self.step:g} s: {self.message} ({verdict})"
        parts = [f"IAE {100 * self.iae_change:.1f}%"]
        if self.adaptive_change is not None:
            parts.append(f"final estimates {100 * self.adaptive_change:.0f}%")
        parts.append(f"max |u| {100 * self.max_control_change:.0f}%")
        return f"vs {self.step:g} s: " + ", ".join(parts) + f" ({verdict})"

    def to_data(self) -> dict:
        return dataclasses.asdict(self) | {"resolved": self.resolved}


def _relative(value: float, reference: float) -> float:
    return abs(value - reference) / max(abs(reference), 1e-12)


def check_resolution(
    config: ExperimentConfig,
    choice: StepChoice,
    candidates: Sequence[float] = STEP_CANDIDATES,
    *,
    controller: str | None = None,
    progress: bool = False,
) -> ResolutionCheck | None:
    """Re-run ``choice`` at the next candidate below its step and compare.

    None when the choice is not bounded or no smaller candidate exists.
    """
    smaller = step_ladder(choice.step, candidates)[1:]
    if not choice.bounded or not smaller:
        return None
    controller = controller or config.controller
    ref_traj = choice.trajectory
    settings = dataclasses.replace(config.simulation, step=smaller[0],
                                   noise_period=ref_traj.meta.get("noise_period"))
    traj, attempt = run_once(config, controller, settings, progress=progress,
                             meta={"purpose": "resolution check"})
    if not attempt.success:
        return ResolutionCheck(smaller[0], False, attempt.message, None, None, None,
                               attempt.wall_time)
    grid = config.printed_step
    mine = compute_metrics(ref_traj, sample_period=grid)
    theirs = compute_metrics(traj, sample_period=grid)
    adaptive = None
    if traj.adaptive.shape[1]:
        adaptive = float(np.linalg.norm(ref_traj.adaptive[-1] - traj.adaptive[-1])
                         / max(np.linalg.norm(traj.adaptive[-1]), 1e-12))
    return ResolutionCheck(
        step=smaller[0], success=True, message=attempt.message,
        iae_change=_relative(mine["iae"], theirs["iae"]),
        max_control_change=_relative(mine["max_control"], theirs["max_control"]),
        adaptive_change=adaptive, wall_time=attempt.wall_time,
    )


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


def adaptive_panels(config: ExperimentConfig, layout: str) -> list[AdaptivePanel]:
    """Columns and labels of the AFBC estimates to plot, for ``layout`` (see PaperFigure).

    The adaptive state is (psi_1, thetahat_1, ..., psi_n, thetahat_n); steps with a known
    model (``fuzzy = false``, step 1 of Ex. 1 and 3) keep theirs constant and are left out.
    """
    if layout == "none":
        return []
    fuzzy = [i for i, step in enumerate(config.afbc.steps) if step.fuzzy]
    thetas = {2 * i + 1: rf"$\hat\theta_{i + 1}$" for i in fuzzy}
    psis = {2 * i: rf"$\psi_{i + 1}$" for i in fuzzy}
    if layout == "joint":
        return [thetas | psis]
    if layout == "split":
        return [thetas, psis]
    raise ValueError(f"adaptive layout must be 'none', 'joint' or 'split', got {layout!r}")


def _figure_title(caption: str, run: RunResult) -> str:
    choice, traj = run.choice, run.choice.trajectory
    note = f"step {choice.step:g} s"
    if choice.diverged_steps:
        note += " (diverged at " + ", ".join(f"{s:g}" for s in choice.diverged_steps) + " s)"
    if not traj.success:
        note += f"; DIVERGED at t = {traj.t[-1]:.2f} s"
    lines = [caption, note]
    if run.check is not None:
        lines.append(f"step check {run.check.describe()}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- table


@dataclass
class RunResult:
    """One (experiment, controller) run of :func:`reproduce_paper`."""

    config: ExperimentConfig
    controller: str
    choice: StepChoice
    file: str
    check: ResolutionCheck | None = None


def _finite(value: float | None) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def table_row(run: RunResult, *, transient: float) -> dict:
    """The IAE-table row of one run (JSON-ready: NaN becomes None)."""
    cfg, traj, choice = run.config, run.choice.trajectory, run.choice
    metrics = compute_metrics(traj, transient=transient, sample_period=cfg.printed_step)
    paper = cfg.paper.iae if run.controller == "afbc" else None
    figure = next((f"Fig. {f.number}" for f in PAPER_FIGURES
                   if f.experiment == cfg.name and f.controller == run.controller), "")
    return {
        "experiment": cfg.name,
        "figure": figure,
        "controller": run.controller,
        "bounded": choice.bounded,
        "status": "bounded" if choice.bounded else f"diverged at t = {traj.t[-1]:.2f} s",
        "printed_step": cfg.printed_step,
        "step": choice.step,
        "steps_diverged": choice.diverged_steps,
        "step_reason": choice.reason,
        "horizon": cfg.simulation.duration,
        "t_reached": float(traj.t[-1]),
        "iae": _finite(metrics["iae"]),
        "iae_sum": _finite(metrics["iae_sum"]),
        "iae_sum_grid": cfg.printed_step,
        "paper_iae": paper,
        "paper_note": cfg.paper.note if run.controller == "afbc" else "",
        "max_error_after_transient": _finite(metrics["max_error_after_transient"]),
        "transient": transient,
        "max_control": _finite(metrics["max_control"]),
        "n_adapted": int(cfg.build_controller(run.controller).n_adapted),
        "resolution_check": run.check.to_data() if run.check is not None else None,
        "resolved": run.check.resolved if run.check is not None else None,
        "step_check": run.check.describe() if run.check is not None else "not checked",
        "wall_time": sum(a.wall_time for a in choice.tried)
        + (run.check.wall_time if run.check is not None else 0.0),
        "file": run.file,
    }






def format_iae_table(rows: Sequence[Mapping]) -> str:
    """The IAE table as GitHub markdown, with the step-choice notes under it."""
    transient = rows[0]["transient"] if rows else TRANSIENT
    grid = rows[0]["iae_sum_grid"] if rows else 0.01
    head = ["experiment", "fig.", "controller", "status", "step used (s)",
            "diverged at steps (s)", "horizon (s)", r"IAE $\int\|e\|dt$",
            rf"$\sum\|e_k\|$ ({grid:g} s grid)", "paper IAE",
            rf"max $\|e\|$, t ≥ {transient:g} s", r"max $\|u\|$", "adapted params",
            "step check (next smaller step)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        paper = fmt(r["paper_iae"]) if r["paper_iae"] is not None else (
            "not printed" if r["controller"] == "afbc" else "—")
        cells = [r["experiment"], r["figure"] or "—", r["controller"], r["status"],
                 fmt(r["step"]), ", ".join(f"{s:g}" for s in r["steps_diverged"]) or "none",
                 fmt(r["horizon"]), fmt(r["iae"]), fmt(r["iae_sum"]), paper,
                 fmt(r["max_error_after_transient"]), fmt(r["max_control"]),
                 str(r["n_adapted"]), r["step_check"]]
        lines.append("| " + " | ".join(md_cell(c) for c in cells) + " |")
    notes = ["", "Step choice (the paper prints 0.01 s; a smaller step is used only when the "
             "printed one diverges, the noise sample held for the printed step):", ""]
    notes += [f"* {r['experiment']} / {r['controller']}: {md_cell(r['step_reason'])}; "
              f"step check {md_cell(r['step_check'])}" for r in rows]
    notes += ["", "Step check: the chosen step's run repeated at the next smaller candidate; "
              f"'resolved' = IAE within {100 * IAE_TOLERANCE:g}% and final adaptive estimates "
              f"within {100 * ADAPTIVE_TOLERANCE:g}% (relative to the smaller step). Bounded "
              "is not resolved: near the stability limit of RK4 the control chatters and the "
              "estimates depend on the step."]
    notes += ["", "IAE two ways: the integral of |x_1 - y_m| dt (the paper's definition) and "
              f"the sum of |e_k| over samples every {grid:g} s with no dt factor, which is "
              "what the paper's printed values look like (EQUATIONS.md, open point 6). "
              "The paper prints no IAE for Ex. 1 and none for the other controllers.", ""]
    return "\n".join(lines + notes)


_CSV_FIELDS = ("experiment", "figure", "controller", "status", "printed_step", "step",
               "steps_diverged", "horizon", "t_reached", "iae", "iae_sum", "iae_sum_grid",
               "paper_iae", "max_error_after_transient", "transient", "max_control",
               "n_adapted", "resolved", "step_check", "wall_time", "step_reason", "file")


def write_iae_table(out: Path, rows: Sequence[Mapping]) -> list[Path]:
    """``iae_table.md``, ``.csv`` and ``.json`` in ``out``, atomically."""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=_CSV_FIELDS, extrasaction="ignore",
                            lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({**r, "steps_diverged": " ".join(f"{s:g}" for s in r["steps_diverged"])})
    return [
        write_text(out / "iae_table.md", "# IAE: ours vs the paper\n\n" + format_iae_table(rows)),
        write_text(out / "iae_table.csv", buf.getvalue()),
        write_json(out / "iae_table.json", {"rows": list(rows)}),
    ]


# --------------------------------------------------------------------------- IAFC survival


def iafc_ghat(law: IndirectAdaptiveFuzzy, traj: Trajectory) -> np.ndarray:
    """ghat(x(t)) = theta_g(t) . xi(x(t)) along an IAFC trajectory: u = (...) / ghat."""
    seen = np.array(traj.x, dtype=float)
    seen[:, 0] = traj.y
    m = law.basis.n_rules
    with np.errstate(all="ignore"):
        xi = law.basis(seen)
        return np.einsum("kl,kl->k", traj.adaptive[:, m:], xi)


def _stats(values: Sequence[float]) -> dict:
    if not values:
        return {"n": 0, "min": None, "median": None, "mean": None, "max": None}
    v = np.asarray(values, dtype=float)
    return {"n": int(v.size), "min": float(v.min()), "median": float(np.median(v)),
            "mean": float(v.mean()), "max": float(v.max())}


def _survival_run(data: Mapping, seed: int, projection: bool, overrides: Sequence[str], *,
                  transient: float) -> tuple[dict, Trajectory, np.ndarray]:
    """One IAFC initialisation at the printed step, confirmed at half the step if it fails."""
    cfg = build_config(data, (*overrides, f"iafc.seed={seed}",
                              f"iafc.projection={str(projection).lower()}"))
    printed = cfg.printed_step
    settings = dataclasses.replace(cfg.simulation, noise_period=printed)
    traj, attempt = run_once(cfg, "iafc", settings)
    record = {"seed": seed, "projection": projection, "survived": attempt.success,
              "attempt": attempt.to_data()}
    if not attempt.success:
        half = dataclasses.replace(settings, step=printed / 2)
        _, check = run_once(cfg, "iafc", half)
        record["confirm"] = check.to_data()
        record["step_artefact"] = check.success
    metrics = compute_metrics(traj, transient=transient, sample_period=printed)
    ghat = iafc_ghat(cfg.build_controller("iafc"), traj)
    record |= {
        "t_reached": attempt.t_reached,
        "iae": _finite(metrics["iae"]),
        "iae_sum": _finite(metrics["iae_sum"]),
        "max_control": _finite(metrics["max_control"]),
        "min_ghat": _finite(np.nanmin(ghat)) if np.any(np.isfinite(ghat)) else None,
        "ghat_crossed_zero": bool(np.nanmin(ghat) <= 0) if np.any(np.isfinite(ghat)) else None,
    }
    return record, traj, ghat


def iafc_survival(
    out: Path,
    *,
    seeds: Sequence[int] = SURVIVAL_SEEDS,
    overrides: Sequence[str] = (),
    transient: float = TRANSIENT,
    progress: bool = True,
    afbc_row: Mapping | None = None,
    data: Mapping | None = None,
) -> dict:
    """Ex. 1's IAFC from ``seeds`` random initialisations, without and with projection.

    A run survives when it reaches the horizon at the printed step (no DivergenceError);
    a failed run is re-run at half the step to tell a singular control (fails again)
    from a step artefact. Writes ``iafc_survival.md``, ``.json`` and ``.png``. ``data`` is
    the experiment file's content (read from disk when None).
    """
    data = read_experiment_data(SURVIVAL_EXPERIMENT) if data is None else data
    base = build_config(data, overrides)
    counts = {"afbc": base.build_controller("afbc").n_adapted,
              "iafc": base.build_controller("iafc").n_adapted}
    groups: dict[str, dict[str, Trajectory]] = {}
    ghats: dict[str, dict[str, np.ndarray]] = {}
    records: list[dict] = []
    jobs = [(p, s) for p in (False, True) for s in seeds]
    bar = progress_bar(total=len(jobs), desc="IAFC seeds", enabled=progress, unit="run")
    for projection, seed in jobs:
        bar.set_postfix_str(f"seed {seed}, projection {projection}")
        record, traj, ghat = _survival_run(data, seed, projection, overrides,
                                           transient=transient)
        group = "with projection" if projection else "without projection"
        groups.setdefault(group, {})[f"seed {seed}"] = traj
        ghats.setdefault(group, {})[f"seed {seed}"] = ghat
        records.append(record)
        bar.update(1)
    bar.close()
    summary = {"experiment": SURVIVAL_EXPERIMENT, "seeds": list(seeds),
               "horizon": base.simulation.duration, "step": base.simulation.step,
               "adapted_parameters": counts, "afbc": dict(afbc_row or {}), "groups": {}}
    for projection in (False, True):
        mine = [r for r in records if r["projection"] == projection]
        alive = [r for r in mine if r["survived"]]
        summary["groups"]["with" if projection else "without"] = {
            "projection": projection,
            "runs": len(mine),
            "survived": len(alive),
            "diverged": len(mine) - len(alive),
            "diverged_also_at_half_step": sum(1 for r in mine if r.get("confirm")
                                              and not r["step_artefact"]),
            "iae": _stats([r["iae"] for r in alive]),
            "iae_sum": _stats([r["iae_sum"] for r in alive]),
        }
    summary["runs"] = records
    fig = plot_survival(
        groups, title=f"Ex. 1, IAFC from {len(seeds)} random initialisations in "
        f"[-2, 2] ({counts['iafc']} adapted parameters; AFBC adapts {counts['afbc']})",
        second=ghats, second_label=r"$\hat g(x(t))$")
    files = [save_figure(fig, out / "iafc_survival.png"),
             write_json(out / "iafc_survival.json", summary),
             write_text(out / "iafc_survival.md", format_survival(summary))]
    summary["files"] = [p.name for p in files]
    return summary


def format_survival(summary: Mapping) -> str:
    """The IAFC survival summary as markdown."""
    c = summary["adapted_parameters"]
    lines = [
        "# Ex. 1: IAFC over random initialisations", "",
        f"{len(summary['seeds'])} seeds (iafc.seed = {summary['seeds'][0]}.."
        f"{summary['seeds'][-1]}), parameters uniform in [-2, 2], horizon "
        f"{summary['horizon']:g} s, step {summary['step']:g} s. A run survives when it "
        "reaches the horizon (no DivergenceError); a failed run is re-run at half the step "
        "to tell a singular control from a step artefact.", "",
        f"Adapted parameters: AFBC {c['afbc']} (psi_2, thetahat_2), IAFC {c['iafc']} "
        "(theta_f and theta_g, 25 rules each).", "",
        "| projection | runs | survived | diverged | diverged at half step too | "
        "IAE integral (survivors) min / median / max | sum abs(e_k) min / median / max |",
        "|---|---|---|---|---|---|---|",
    ]
    for g in summary["groups"].values():
        i, s = g["iae"], g["iae_sum"]
        lines.append(
            f"| {'yes' if g['projection'] else 'no'} | {g['runs']} | {g['survived']} | "
            f"{g['diverged']} | {g['diverged_also_at_half_step']} | "
            f"{fmt(i['min'])} / {fmt(i['median'])} / {fmt(i['max'])} | "
            f"{fmt(s['min'])} / {fmt(s['median'])} / {fmt(s['max'])} |")
    afbc = summary.get("afbc") or {}
    if afbc:
        lines += ["", f"AFBC on the same experiment: IAE integral {fmt(afbc.get('iae'))}, "
                  f"sum {fmt(afbc.get('iae_sum'))}, {afbc.get('status', '')}."]
    lines += ["", "| seed | projection | survived | t reached (s) | IAE integral | min ghat | "
              "message |", "|---|---|---|---|---|---|---|"]
    for r in summary["runs"]:
        message = r["attempt"]["message"]
        if r.get("confirm"):
            message += f"; at half step: {r['confirm']['message']}"
        lines.append(f"| {r['seed']} | {'yes' if r['projection'] else 'no'} | "
                     f"{'yes' if r['survived'] else 'no'} | {fmt(r['t_reached'])} | "
                     f"{fmt(r['iae'])} | {fmt(r['min_ghat'])} | {md_cell(message)} |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- driver


def paper_runs() -> list[tuple[str, str]]:
    """(experiment, controller) pairs: each paper figure's run, plus the ideal controller."""
    runs = []
    for name in EXPERIMENTS:
        runs += [(f.experiment, f.controller) for f in PAPER_FIGURES if f.experiment == name]
        runs.append((name, "ideal"))
    return runs


def reproduce_paper(
    out_dir: str | Path,
    *,
    progress: bool = True,
    quick: bool = False,
    candidates: Sequence[float] = STEP_CANDIDATES,
    check_steps: bool = True,
) -> dict:
    """Run every experiment of Section 6 and write figures, trajectories and tables.

    Args:
        out_dir: folder for the results (created; existing files are replaced atomically).
        progress: show progress bars (on a terminal only).
        quick: a short horizon (``QUICK_HORIZON`` s) and ``QUICK_SEEDS`` IAFC seeds, for
            tests; the results are not the paper's.
        candidates: the steps :func:`choose_step` may fall back to.
        check_steps: repeat each chosen run at the next smaller candidate
            (:func:`check_resolution`) and report how much IAE, u and estimates change.

    Returns:
        ``{"rows": IAE-table rows, "survival": IAFC summary, "files": [...],
        "elapsed_s": ..., "out_dir": ...}``.
    """
    start = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    overrides = (f"simulation.duration={QUICK_HORIZON}",) if quick else ()
    files_data = {name: read_experiment_data(name) for name in EXPERIMENTS}  # one snapshot
    configs = {name: build_config(files_data[name], overrides) for name in EXPERIMENTS}
    horizon = min(cfg.simulation.duration for cfg in configs.values())
    transient = TRANSIENT if horizon > TRANSIENT else horizon / 2
    files: list[Path] = []
    results: dict[tuple[str, str], RunResult] = {}

    jobs = paper_runs()
    bar = progress_bar(total=len(jobs), desc="paper runs", enabled=progress, unit="run")
    for name, controller in jobs:
        bar.set_postfix_str(f"{name} / {controller}")
        choice = choose_step(configs[name], candidates, controller=controller,
                             progress=progress)
        path = choice.trajectory.save(out / f"{name}_{controller}.npz")
        files.append(path)
        check = None
        if check_steps:
            check = check_resolution(configs[name], choice, candidates, controller=controller,
                                     progress=progress)
        results[(name, controller)] = RunResult(configs[name], controller, choice, path.name,
                                                check)
        bar.update(1)
    bar.close()

    rows = [table_row(r, transient=transient) for r in results.values()]
    files += write_iae_table(out, rows)
    files += _write_figures(out, results)
    afbc_ex1 = next(r for r in rows if r["experiment"] == SURVIVAL_EXPERIMENT
                    and r["controller"] == "afbc")
    seeds = SURVIVAL_SEEDS[:QUICK_SEEDS] if quick else SURVIVAL_SEEDS
    survival = iafc_survival(out, seeds=seeds, overrides=overrides, transient=transient,
                             progress=progress, afbc_row=afbc_ex1,
                             data=files_data[SURVIVAL_EXPERIMENT])
    files += [out / name for name in survival["files"]]
    elapsed = time.perf_counter() - start
    manifest = {
        "metadata": run_metadata(),
        "quick": quick,
        "elapsed_s": elapsed,
        "overrides": list(overrides),
        "step_candidates": list(candidates),
        "configs": {name: to_data(cfg) for name, cfg in configs.items()},
        "experiment_files": files_data,
        "runs": [{
            "experiment": r.config.name, "controller": r.controller, "file": r.file,
            "step": r.choice.step, "noise_seed": r.config.simulation.seed,
            "iafc_seed": r.config.iafc.seed if r.controller == "iafc" else None,
            "attempts": [a.to_data() for a in r.choice.tried],
            "resolution_check": r.check.to_data() if r.check is not None else None,
        } for r in results.values()],
        "survival": {"experiment": SURVIVAL_EXPERIMENT, "seeds": list(seeds),
                     "overrides": ["iafc.seed=<seed>", "iafc.projection=<true|false>"]},
        "files": sorted(p.name for p in files) + ["manifest.json"],
    }
    files.append(write_json(out / "manifest.json", manifest))
    return {"out_dir": str(out), "rows": rows, "survival": survival,
            "files": sorted(p.name for p in files), "elapsed_s": elapsed}


def _write_figures(out: Path, results: Mapping[tuple[str, str], RunResult]) -> list[Path]:
    """fig3.png..fig8.png and compare_<experiment>.png."""
    files = []
    for spec in PAPER_FIGURES:
        run = results[(spec.experiment, spec.controller)]
        traj = run.choice.trajectory
        fig = plot_paper_figure(
            {CONTROLLER_NAMES[spec.controller]: traj},
            title=_figure_title(spec.caption, run),
            adaptive_labels=adaptive_panels(run.config, spec.adaptive))
        files.append(save_figure(fig, out / f"fig{spec.number}.png"))
    for name in EXPERIMENTS:
        runs = {CONTROLLER_NAMES[c]: r.choice.trajectory for (e, c), r in results.items()
                if e == name}
        cfg = next(r.config for (e, _), r in results.items() if e == name)
        title = textwrap.fill(f"{cfg.description}: controllers compared", 70)
        fig = plot_comparison(runs, title=title)
        files.append(save_figure(fig, out / f"compare_{name}.png"))
    return files
