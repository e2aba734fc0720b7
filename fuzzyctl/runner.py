"""Run one experiment end to end: config -> rollout -> trajectory -> results folder."""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from fuzzyctl.config import to_data
from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.experiment import ExperimentConfig
from fuzzyctl.io import write_json
from fuzzyctl.metrics import compute_metrics
from fuzzyctl.provenance import run_metadata
from fuzzyctl.results import new_run_dir
from fuzzyctl.sim.analytic import simulate
from fuzzyctl.trajectory import Trajectory

Backend = Literal["analytic", "mujoco"]
BACKENDS = ("analytic", "mujoco")
#: MuJoCo engines (:mod:`fuzzyctl.sim.mujoco`): the compiled loop ("compiled"), or the
#: controller inside mjcb_control ("callback"): the same numbers. None: compiled where it
#: can run; the trajectory's meta["engine"] says which ran.
ENGINES = ("compiled", "callback")


@dataclass
class RunRecord:
    """What :func:`run_experiment` produced."""

    path: Path
    trajectory: Trajectory
    metrics: dict
    files: list[str]


def rollout(
    config: ExperimentConfig, *, backend: Backend, controller: str | None = None,
    progress: bool = False, engine: str | None = None,
) -> Trajectory:
    """Simulate ``config`` on ``backend``; returns the trajectory (partial if it diverged,
    with ``success = False``) instead of raising. ``engine``: see :data:`ENGINES` (MuJoCo
    only; the analytic backend ignores it)."""
    if engine is not None and engine not in ENGINES:
        raise ConfigError(f"unknown engine {engine!r}; available: {', '.join(ENGINES)}")
    law = config.build_controller(controller)
    meta = {"experiment": config.name, "controller": controller or config.controller,
            "backend": backend}
    check_backend(config, backend)
    try:
        if backend == "analytic":
            return simulate(config.build_plant(), law, config.reference, np.array(config.x0),
                            config.simulation, progress=progress, meta=meta)
        from fuzzyctl.sim.mujoco import rollout_mujoco

        traj = rollout_mujoco(config, law, progress=progress, engine=engine)
        traj.meta = {**traj.meta, **meta}
        return traj
    except DivergenceError as exc:
        exc.trajectory.meta = {**exc.trajectory.meta, **meta}
        return exc.trajectory


def check_backend(config: ExperimentConfig, backend: str) -> None:
    """Refuse an unknown backend, or MuJoCo for an experiment without a [mujoco] table."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; available: {', '.join(BACKENDS)}")
    if backend == "mujoco" and config.mujoco is None:
        raise ConfigError(f"experiment {config.name!r} has no [mujoco] table; "
                          "use --backend analytic or add one")


def run_experiment(
    config: ExperimentConfig, *, backend: Backend = "analytic", controller: str | None = None,
    out: str | os.PathLike = "results", video: bool = True, progress: bool = False,
    argv: list[str] | None = None, engine: str | None = None,
) -> RunRecord:
    """Run, then write ``out/<experiment>/<run-id>/`` with every artefact of the run."""
    controller = controller or config.controller
    check_backend(config, backend)
    config.build_controller(controller)  # a bad controller fails before any folder exists
    label = f"{backend}-{controller}-seed{config.simulation.seed}"
    run_dir = new_run_dir(out, config.name, label)
    manifest = {
        "experiment": config.name, "backend": backend, "controller": controller,
        "seed": config.simulation.seed, "command": argv if argv is not None else sys.argv,
        "metadata": run_metadata(),
    }
    write_json(run_dir / "config.json", to_data(config))
    started = time.perf_counter()
    traj = rollout(config, backend=backend, controller=controller, progress=progress,
                   engine=engine)
    manifest["wall_time_s"] = round(time.perf_counter() - started, 3)
    manifest["engine"] = traj.meta.get("engine", "compiled")  # the engine that ran
    manifest["success"], manifest["message"] = traj.success, traj.message
    files = ["config.json", "manifest.json", "trajectory.npz", "metrics.json"]
    traj.save(run_dir / "trajectory.npz")
    metrics = compute_metrics(traj)
    metrics |= {"success": traj.success, "message": traj.message,
                "n_adapted": config.build_controller(controller).n_adapted}
    write_json(run_dir / "metrics.json", metrics)
    files += _write_plots(run_dir, config, controller, traj)
    if video and backend == "mujoco" and len(traj) > 1:
        from fuzzyctl.mujoco_plant import configured_model
        from fuzzyctl.render import render_video

        render_video(traj, configured_model(config.mujoco), joint=config.mujoco.joint,
                     path=run_dir / "video.mp4", progress=progress)
        files.append("video.mp4")
    manifest["files"] = files
    write_json(run_dir / "manifest.json", manifest)
    return RunRecord(run_dir, traj, metrics, files)


def _write_plots(run_dir: Path, config: ExperimentConfig, controller: str,
                 traj: Trajectory) -> list[str]:
    from fuzzyctl.paper import adaptive_panels
    from fuzzyctl.plots import plot_paper_figure, save_figure

    layout = "split" if controller == "afbc" and len(config.afbc.steps) > 2 else "joint"
    panels = adaptive_panels(config, layout) if controller == "afbc" else []
    status = "" if traj.success else f" — DIVERGED: {traj.message}"
    fig = plot_paper_figure({controller: traj}, title=f"{config.name} ({controller}, "
                            f"{traj.meta.get('backend', '')}){status}", adaptive_labels=panels)
    save_figure(fig, run_dir / "response.png")
    return ["response.png"]


def with_cli_settings(
    config: ExperimentConfig, *, seed: int | None = None, duration: float | None = None,
    step: float | None = None,
) -> ExperimentConfig:
    """Apply the CLI's --seed/--duration/--step on top of a loaded config."""
    changes = {}
    if seed is not None:
        changes["seed"] = seed
    if duration is not None:
        changes["duration"] = duration
    if step is not None:
        changes["step"] = step
    if not changes:
        return config
    simulation = dataclasses.replace(config.simulation, **changes)
    mujoco = config.mujoco
    if step is not None and mujoco is not None:
        mujoco = dataclasses.replace(mujoco, timestep=step)
    return dataclasses.replace(config, simulation=simulation, mujoco=mujoco)
