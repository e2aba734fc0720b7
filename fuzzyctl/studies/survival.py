"""Example 1's IAFC comparison: Wang's indirect adaptive fuzzy controller from random
initialisations of its 50 parameters, without and with its projection.

Each run goes through :func:`fuzzyctl.studies.steps.run_once` (the runner, analytic
simulator) at the printed step; a failed run is re-run at half the step to tell a singular
control (ghat(x) crossing zero: u = (-f_hat + ...) / ghat) from a step artefact.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from fuzzyctl.analysis.metrics import TRANSIENT, compute_metrics
from fuzzyctl.config.experiment import build_config
from fuzzyctl.config.spec import designed_data
from fuzzyctl.core.io import write_json, write_text
from fuzzyctl.core.progress import progress_bar
from fuzzyctl.laws.iafc import IndirectAdaptiveFuzzy
from fuzzyctl.outputs.plots import plot_survival, save_figure
from fuzzyctl.outputs.tables import finite, fmt, md_cell
from fuzzyctl.sim.trajectory import Trajectory
from fuzzyctl.studies.steps import run_once

#: The IAFC comparison of Ex. 1: initialisation seeds 0..19.
SURVIVAL_SEEDS = tuple(range(20))
SURVIVAL_EXPERIMENT = "ex1_pendulum"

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
        "iae": finite(metrics["iae"]),
        "iae_sum": finite(metrics["iae_sum"]),
        "max_control": finite(metrics["max_control"]),
        "min_ghat": finite(np.nanmin(ghat)) if np.any(np.isfinite(ghat)) else None,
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
    data = designed_data(SURVIVAL_EXPERIMENT) if data is None else data
    base = build_config(data, overrides)
    counts = {"afbc": base.build_controller("afbc").n_adapted,
              "iafc": base.build_controller("iafc").n_adapted}
    groups: dict[str, dict[str, Trajectory]] = {}
    ghats: dict[str, dict[str, np.ndarray]] = {}
    records: list[dict] = []
    jobs = [(p, s) for p in (False, True) for s in seeds]
    bar = progress_bar(total=len(jobs), desc="IAFC seeds", enabled=progress, unit="run",
                       keep=True)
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
        second=ghats, second_label=r"$\hat g(x(t))$ (rad/s$^2$ per N)")
    png = save_figure(fig, out / "iafc_survival.png")
    files = [png, png.with_suffix(".svg"),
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

