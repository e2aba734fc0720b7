"""Pushes: the largest push each controller recovers from, on MuJoCo.

A push is an impulse disturbance on the dynamics (:mod:`fuzzyctl.sim.disturbance`): a
horizontal force on a body's centre of mass for one physics step, of impulse J (N s), at
``PUSH_TIME``. Two cases: Ex. 1's pole (the cart free) and Ex. 3's arm link (motor on,
output noise off so that the push alone is judged), each with every controller the
experiment has (AFBC, IAFC, ideal backstepping; Ex. 3 has no IAFC).

*Recovers* is the verdict's (:func:`fuzzyctl.analysis.verdict.verdict` through
:func:`fuzzyctl.analysis.metrics.compute_metrics`) with the transient ending ``SETTLE`` s after the
push: the run completes, stays inside the model's bounds (the pole not past horizontal),
and tracks again (rms error over the ``TRACKING_WINDOW`` s after that within a quarter of
the reference's rms swing). Not just "did not blow up".

The largest J: J doubles from ``FIRST_IMPULSE`` until a push is not recovered (at most
``MAX_DOUBLINGS`` times), then ``BISECTION_STEPS`` bisections of the bracket; the table
gives the bracket [largest recovered, smallest not recovered], whose width is the stated
tolerance (the first bracket / 2^steps). Bisection assumes recovery is monotone in J (not
checked: a push between two tried ones may fail); the pushes tried are all in
``pushes.json`` and the plot. The pairs run on threads (the compiled
engine releases the GIL). The video shows AFBC on the pole around its largest recovered
push (``VIDEO_WINDOW``).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.config.experiment import ExperimentConfig
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.core.io import write_json, write_text
from fuzzyctl.core.progress import progress_bar
from fuzzyctl.outputs.provenance import run_metadata
from fuzzyctl.outputs.tables import csv_text, finite, fmt, md_head, md_row
from fuzzyctl.sim.trajectory import Trajectory

PUSH_TIME = 2.0  # s: after the start's transient
SETTLE = 2.0  # s after the push before tracking is judged again
TRACKING_WINDOW = 5.0
"""The window (s) after the settle over which a pushed run's tracking is judged."""
HORIZON = PUSH_TIME + SETTLE + TRACKING_WINDOW
MAX_DOUBLINGS = 8
BISECTION_STEPS = 6
QUICK_BISECTION_STEPS = 3
VIDEO_CASES = ("pole",)  # AFBC's largest recovered push, rendered
VIDEO_WINDOW = (PUSH_TIME - 0.5, PUSH_TIME + 3.5)  # s


@dataclass(frozen=True)
class PushCase:
    """Where to push: an experiment, the body (at its centre of mass), the direction
    (world frame), the first impulse tried (N s) and the experiment's overrides."""

    name: str
    experiment: str
    body: str
    direction: tuple[float, float, float]
    first_impulse: float
    overrides: tuple[str, ...] = ()


CASES = (
    PushCase("pole", "ex1_pendulum", "pole", (1.0, 0.0, 0.0), 0.05),
    PushCase("arm link", "ex3_arm_tracking", "link", (1.0, 0.0, 0.0), 1.0,
             ("simulation.noise_variance=0.0",)),
)


def push_overrides(case: PushCase, impulse: float | str) -> tuple[str, ...]:
    """The ``--set`` overrides of the case's experiment with one push of ``impulse`` N s
    at PUSH_TIME."""
    push = (f'{{kind="impulse", entry="dynamics", impulse={impulse}, start={PUSH_TIME!r}, '
            f'body="{case.body}", direction={list(case.direction)!r}}}')
    return (*case.overrides, f"simulation.duration={HORIZON}",
            f"simulation.disturbances=[{push}]", f"verdict.window={TRACKING_WINDOW}")


def push_config(case: PushCase, impulse: float) -> ExperimentConfig:
    """The case's experiment with one push of ``impulse`` N s at PUSH_TIME."""
    return load_experiment(case.experiment, push_overrides(case, repr(float(impulse))))


def try_push(case: PushCase, controller: str, impulse: float) -> tuple[dict, Trajectory]:
    """One push; its record (recovered, the verdict's summary, the peak error after it)."""
    from fuzzyctl.runner import rollout

    traj = rollout(push_config(case, impulse), backend="mujoco", controller=controller)
    metrics = compute_metrics(traj, transient=PUSH_TIME + SETTLE)
    after = traj.t >= PUSH_TIME
    error = np.abs(traj.error[after])
    first = metrics["failed"][0] if metrics["failed"] else None
    return {"impulse": impulse, "recovered": bool(metrics["success"]),
            "summary": metrics["summary"], "detail": first["detail"] if first else "",
            "peak_error": finite(np.nanmax(error)) if np.any(np.isfinite(error)) else None,
            "engine": traj.meta.get("engine")}, traj


def largest_push(case: PushCase, controller: str, *, steps: int = BISECTION_STEPS) -> dict:
    """Doubling, then bisection (module docstring); the record with every push tried and
    the trajectory of the largest recovered one (``"trajectory"``)."""
    tried: list[dict] = []
    best: dict = {"impulse": -1.0, "trajectory": None}  # the largest recovered push

    def push(impulse: float) -> bool:
        record, traj = try_push(case, controller, impulse)
        tried.append(record)
        if record["recovered"] and impulse > best["impulse"]:
            best.update(impulse=impulse, trajectory=traj)
        return record["recovered"]

    out = {"case": case.name, "experiment": case.experiment, "controller": controller,
           "body": case.body}
    if not push(0.0):
        return out | {"low": None, "high": 0.0, "tried": tried, "trajectory": None,
                      "note": "does not track without a push"}
    low, high = 0.0, case.first_impulse
    for _ in range(MAX_DOUBLINGS):
        if not push(high):
            break
        low, high = high, 2 * high
    else:
        return out | {"low": low, "high": None, "tried": tried,
                      "trajectory": best["trajectory"],
                      "note": f"recovered from every push up to {low:g} N s"}
    first = high - low
    for _ in range(steps):
        mid = 0.5 * (low + high)
        if push(mid):
            low = mid
        else:
            high = mid
    return out | {"low": low, "high": high, "tolerance": first / 2**steps, "tried": tried,
                  "trajectory": best["trajectory"], "note": ""}


def write_push_study(out: Path, *, quick: bool = False, video: bool = True,
                     cases: Sequence[PushCase] = CASES, workers: int = 2) -> dict:
    """The study into ``out``: pushes.md (.csv, .json), pushes.png and, for AFBC on each
    case, a video of the largest push it recovered from. Returns the JSON data."""
    from fuzzyctl.outputs.plots import save_figure

    started = time.perf_counter()
    steps = QUICK_BISECTION_STEPS if quick else BISECTION_STEPS
    pairs = [(case, c) for case in cases
             for c in load_experiment(case.experiment).available_controllers()]
    bar = progress_bar(total=len(pairs), desc="pushes", unit="pair", keep=True)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(largest_push, case, c, steps=steps) for case, c in pairs]
        results = []
        for future in futures:
            results.append(future.result())
            bar.update(1)
    bar.close()
    videos = {}
    if video:
        videos = _videos(out, cases, results)
    rows = [{k: v for k, v in r.items() if k != "trajectory"} for r in results]
    runs = sum(len(r["tried"]) for r in rows)
    data = {"push_time": PUSH_TIME, "settle": SETTLE, "horizon": HORIZON,
            "bisection_steps": steps, "max_doublings": MAX_DOUBLINGS, "runs": runs,
            "seconds": round(time.perf_counter() - started, 1), "results": rows,
            "videos": videos, "quick": quick,
            "cases": [dataclasses.asdict(case) | {"overrides": push_overrides(case, "J")}
                      for case in cases],
            "metadata": run_metadata()}
    write_json(out / "pushes.json", data)
    write_text(out / "pushes.csv", csv_text(
        [r | {"tried": len(r["tried"])} for r in rows],
        ("case", "controller", "body", "low", "high", "tolerance", "tried", "note")))
    write_text(out / "pushes.md", _table(data))
    save_figure(_plot(rows, cases), out / "pushes.png")
    return data


def _videos(out: Path, cases: Sequence[PushCase], results: list[dict]) -> dict:
    from fuzzyctl.outputs.render import render_video
    from fuzzyctl.plants.mujoco.plant import configured_model

    made = {}
    for case in cases:
        hit = next((r for r in results if r["case"] == case.name and r["controller"] == "afbc"
                    and r["trajectory"] is not None and r["low"]), None)
        if hit is None or case.name not in VIDEO_CASES:
            continue
        config = push_config(case, hit["low"])
        name = f"{case.name.replace(' ', '_')}_afbc_largest_push.mp4"
        render_video(_window(hit["trajectory"], *VIDEO_WINDOW), configured_model(config.mujoco),
                     joint=config.mujoco.joint, path=out / name, progress=True)
        made[case.name] = {"file": name, "impulse": hit["low"], "window": list(VIDEO_WINDOW)}
    return made


def _window(traj: Trajectory, t0: float, t1: float) -> Trajectory:
    """The samples of ``traj`` with t0 <= t <= t1 (times kept)."""
    keep = (traj.t >= t0 - 1e-9) & (traj.t <= t1 + 1e-9)
    arrays = {f.name: getattr(traj, f.name)[keep] for f in dataclasses.fields(traj)
              if isinstance(getattr(traj, f.name), np.ndarray)}
    return dataclasses.replace(traj, **arrays)


def _table(data: dict) -> str:
    lines = [
        "# The largest push each controller recovers from (MuJoCo)", "",
        f"A horizontal push of impulse J on the body's centre of mass for one physics step "
        f"at t = {data['push_time']:g} s; recovered = the verdict tracked, judged from "
        f"{data['settle']:g} s after the push over {TRACKING_WINDOW:g} s (horizon "
        f"{data['horizon']:g} s). J doubled until a push was not recovered, then "
        f"{data['bisection_steps']} bisections: the largest recovered J and the smallest "
        f"not recovered bracket the limit (tolerance = their gap). {data['runs']} runs, "
        f"{data['seconds']:.0f} s.", ""]
    lines += md_head(["case", "controller", "largest recovered J (N s)",
                      "smallest not recovered (N s)", "tolerance (N s)", "pushes tried",
                      "verdict at the smallest not recovered", "note"])
    for r in data["results"]:
        failed = next((t for t in r["tried"] if t["impulse"] == r["high"]), None)
        why = f"{failed['summary']}: {failed['detail']}" if failed else ""
        lines.append(md_row([r["case"], r["controller"], fmt(r["low"]), fmt(r["high"]),
                             fmt(r.get("tolerance"), 2), len(r["tried"]), why, r["note"]]))
    for case, video in data["videos"].items():
        lines += ["", f"Video: `{video['file']}`, AFBC on the {case} recovering from "
                  f"J = {video['impulse']:.4g} N s (t = {video['window'][0]:g} to "
                  f"{video['window'][1]:g} s)."]
    return "\n".join(lines) + "\n"


def _plot(rows: list[dict], cases: Sequence[PushCase]):
    from fuzzyctl.outputs.plots import new_figure

    fig, axes = new_figure(1, len(cases), width=5.5, row_height=3.6, sharex=False)
    axes = np.atleast_1d(axes).ravel()
    colors = {"afbc": "C0", "iafc": "C1", "ideal": "C2"}
    for ax, case in zip(axes, cases, strict=True):
        for r in (r for r in rows if r["case"] == case.name):
            tried = sorted((t for t in r["tried"] if t["peak_error"] is not None),
                           key=lambda t: t["impulse"])
            color = colors.get(r["controller"], "k")
            ok = [(t["impulse"], t["peak_error"]) for t in tried if t["recovered"]]
            bad = [(t["impulse"], t["peak_error"]) for t in tried if not t["recovered"]]
            if ok:
                ax.plot(*zip(*ok, strict=True), "o", color=color,
                        label=f"{r['controller']}: recovered")
            if bad:
                ax.plot(*zip(*bad, strict=True), "x", color=color,
                        label=f"{r['controller']}: not recovered")
            if r["low"]:
                ax.axvline(r["low"], color=color, ls="--", lw=0.8)
        ax.set_xscale("symlog", linthresh=case.first_impulse / 10)  # J = 0 shown too
        tried = [t["impulse"] for r in rows if r["case"] == case.name for t in r["tried"]]
        ax.set_xlim(0.0, 1.5 * max(tried, default=case.first_impulse))
        ax.set_yscale("log")
        ax.set_xlabel("push impulse J (N s)")
        ax.set_ylabel("peak |e| after the push (rad)")
        ax.set_title(f"{case.name} ({case.experiment}); dashed: largest recovered")
        ax.legend(fontsize=7)
    return fig
