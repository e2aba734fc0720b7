"""Run one experiment end to end: config -> rollout -> trajectory -> results folder."""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import mujoco
import numpy as np

from fuzzyctl.analysis.judging import judging
from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.analysis.units import Units, analytic_units, mujoco_units
from fuzzyctl.config.experiment import ExperimentConfig
from fuzzyctl.config.model_cache import (  # noqa: F401 (compiled_model, clear_model_cache: API)
    cached_model,
    clear_model_cache,
    compiled_model,
    mujoco_plant,
    mujoco_table,
)
from fuzzyctl.config.spec import check_run
from fuzzyctl.core.data import to_data
from fuzzyctl.core.io import write_json
from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.laws import controllers
from fuzzyctl.laws.controllers import Controller
from fuzzyctl.laws.protocol import ControlLaw
from fuzzyctl.outputs.export import write_trajectory
from fuzzyctl.outputs.provenance import run_metadata
from fuzzyctl.outputs.results import run_folder
from fuzzyctl.sim.analytic import simulate
from fuzzyctl.sim.mujoco import ENGINES, MujocoSettings, StepObserver, simulate_mujoco
from fuzzyctl.sim.trajectory import Trajectory

Backend = Literal["analytic", "mujoco"]
BACKENDS = ("analytic", "mujoco")


@dataclass
class RunRecord:
    """What :func:`run_experiment` produced."""

    path: Path
    trajectory: Trajectory
    metrics: dict
    files: list[str]


def rollout(
    config: ExperimentConfig, *, backend: Backend | None = None, controller: Controller = None,
    progress: bool = False, engine: str | None = None,
) -> Trajectory:
    """Simulate ``config`` on ``backend`` (default: its own, ``config.default_backend``:
    analytic when it has an analytic plant, else MuJoCo); returns the trajectory (partial if
    it diverged, with ``success = False``) instead of raising.

    ``controller``: a built-in name, a law of your own (a ``"module:factory"`` spec, or a
    law object: :mod:`fuzzyctl.laws.controllers`); default the experiment's. ``engine``: see
    :data:`fuzzyctl.sim.mujoco.ENGINES` (MuJoCo only; the analytic backend runs a law with a kernel
    compiled, one without in Python). ``meta["engine"]`` says which ran, on both backends."""
    if engine is not None and engine not in ENGINES:
        raise ConfigError(f"unknown engine {engine!r}; available: {', '.join(ENGINES)}")
    backend = backend or config.default_backend
    law = config.build_controller(controller)
    check_backend(config, backend)
    meta = {"experiment": config.name, "controller": controller_name(config, controller),
            "backend": backend, "law": type(law).__name__,
            "units": run_units(config, backend).to_data(),
            "judging": judging(config, controller, control_period=control_period(config,
                                                                                backend))}
    try:
        if backend == "analytic":
            return simulate(config.build_plant(), law, config.reference, np.array(config.x0),
                            config.simulation, progress=progress, meta=meta)
        traj = rollout_mujoco(config, law, progress=progress, engine=engine)
        traj.meta = {**traj.meta, **meta}
        return traj
    except DivergenceError as exc:
        exc.trajectory.meta = {**exc.trajectory.meta, **meta}
        return exc.trajectory


def control_period(config: ExperimentConfig, backend: str) -> float:
    """The period (s) at which the law's command changes on ``backend``."""
    if backend == "mujoco":
        mj = mujoco_table(config)
        return float(mj.control_period if mj.control_period is not None
                     else mj.physics_step)
    sim = config.simulation
    return float(sim.step * sim.substeps)


def controller_name(config: ExperimentConfig, controller: Controller = None) -> str:
    """What a run records as its controller: the name or spec, or a law object's class."""
    controller = controller or config.controller
    return controller if isinstance(controller, str) else type(controller).__name__


def run_units(config: ExperimentConfig, backend: str) -> Units:
    """The units of the run's output, control and other joints (:mod:`fuzzyctl.analysis.units`)."""
    if backend == "analytic":
        return analytic_units(config.plant)
    mj = mujoco_table(config)
    if mj.multi:  # a multi-joint run: the first joint's (each joint's: traj.joint)
        first = mj.joints[0]
        return mujoco_units(cached_model(config), first.name, first.actuator_name,
                            motor=first.motor is not None)
    return mujoco_units(cached_model(config), mj.joint, mj.actuator, motor=mj.motor is not None)


def check_backend(config: ExperimentConfig, backend: str) -> None:
    """Refuse an unknown backend, or MuJoCo for an experiment without a [mujoco] table."""
    if backend not in BACKENDS:
        raise ConfigError(f"unknown backend {backend!r}; available: {', '.join(BACKENDS)}")
    if backend == "mujoco" and config.mujoco is None:
        raise ConfigError(f"experiment {config.name!r} has no [mujoco] table; "
                          "use --backend analytic or add one")


def run_experiment(
    config: ExperimentConfig, *, backend: Backend = "analytic", controller: Controller = None,
    out: str | os.PathLike = "results", video: bool = True, progress: bool = False,
    argv: list[str] | None = None, engine: str | None = None, fps: float = 30,
    width: int = 640, height: int = 480,
) -> RunRecord:
    """Run, then write ``out/<experiment>/<run-id>/`` with every artefact of the run.

    Everything that can be checked before the run is checked before its folder exists
    (:func:`fuzzyctl.config.spec.check_run`, the video's ``fps``, ``width`` and ``height``,
    then the output folder); the folder is marked incomplete until its manifest is written
    (:func:`fuzzyctl.outputs.results.run_folder`). Besides the trajectory (``trajectory.npz``) the
    folder holds it as ``trajectory.csv`` (and ``.parquet`` when pyarrow is installed).
    ``controller``: as for :func:`rollout` (a law object is recorded by its class name:
    such a run cannot be run again from its folder alone).
    """
    name = controller_name(config, controller)
    check_backend(config, backend)
    law = config.build_controller(controller)  # once: a factory of your own may design
    check_run(config, backend, law)
    video = video and backend == "mujoco"
    if video:
        from fuzzyctl.outputs.render import check_video_options

        check_video_options(fps=fps, width=width, height=height)
    label = f"{backend}-{controllers.label(controller or config.controller)}-seed" \
        f"{config.simulation.seed}"
    with run_folder(out, config.name, label) as run_dir:
        manifest = {
            "experiment": config.name, "backend": backend, "controller": name,
            "seed": config.simulation.seed, "command": argv if argv is not None else sys.argv,
            "metadata": run_metadata(),
        }
        write_json(run_dir / "config.json", to_data(config))
        # The plotting modules (matplotlib: ~1 s) load beside the run, whose compiled
        # loop releases the GIL; the files are written beside the plots (zlib and Arrow
        # release it too), and every one is written before the manifest.
        with ThreadPoolExecutor(2, thread_name_prefix="fuzzyctl-out") as pool:
            plotting = pool.submit(_plot_modules)
            started = time.perf_counter()
            traj = rollout(config, backend=backend, controller=law, progress=progress,
                           engine=engine)
            traj.meta["controller"] = name
            manifest["wall_time_s"] = round(time.perf_counter() - started, 3)
            manifest["engine"] = traj.meta["engine"]  # the engine that ran
            manifest["law_engine"] = traj.meta.get("law_engine", traj.meta["engine"])
            files = ["config.json", "manifest.json", "trajectory.npz", "metrics.json"]
            saved = pool.submit(traj.save, run_dir / "trajectory.npz")
            tables = pool.submit(write_trajectory, traj, run_dir / "trajectory.csv")
            metrics = compute_metrics(traj)  # success: the verdict's (it tracked)
            metrics |= {"message": traj.message, "n_adapted": int(law.n_adapted)}
            manifest |= {"success": metrics["success"], "summary": metrics["summary"],
                         "message": traj.message}
            write_json(run_dir / "metrics.json", metrics)
            plotting.result()
            plots = _write_plots(run_dir, config, controllers.label(name), traj, metrics)
            saved.result()
            files += [p.name for p in tables.result()] + plots
        if video and len(traj) > 1:
            from fuzzyctl.outputs.render import render_video
            from fuzzyctl.plants.mujoco.plant import configured_model

            joint = (config.mujoco.joints[0].name if config.multi else config.mujoco.joint)
            render_video(traj, configured_model(config.mujoco), joint=joint,
                         path=run_dir / "video.mp4", progress=progress, fps=fps,
                         width=width, height=height, camera=config.video)
            files.append("video.mp4")
        manifest["files"] = files
        write_json(run_dir / "manifest.json", manifest)
    return RunRecord(run_dir, traj, metrics, files)


def _plot_modules() -> None:
    """Import what :func:`_write_plots` needs (matplotlib and the figure module)."""
    import fuzzyctl.outputs.plots  # noqa: F401


def _write_plots(run_dir: Path, config: ExperimentConfig, controller: str,
                 traj: Trajectory, metrics: dict) -> list[str]:
    """response.png (and .svg), titled with the verdict when the run did not track (a
    multi-joint run: one row per joint)."""
    from fuzzyctl.outputs.plots import (
        adaptive_panels,
        figure_files,
        plot_joints,
        plot_paper_figure,
        save_figure,
    )

    if traj.joints is not None:
        status = "" if metrics["success"] else f" — {metrics['summary']}"
        fig = plot_joints({controller: traj}, title=f"{config.name} (decentralised "
                          f"{controller}, mujoco){status}")
        save_figure(fig, run_dir / "response.png")
        return ["response.png"]
    layout = "split" if controller == "afbc" and len(config.afbc.steps) > 2 else "joint"
    panels = adaptive_panels(config, layout) if controller == "afbc" else []
    status = "" if metrics["success"] else f" — {metrics['summary']}"
    fig = plot_paper_figure({controller: traj}, title=f"{config.name} ({controller}, "
                            f"{traj.meta.get('backend', '')}){status}", adaptive_labels=panels)
    save_figure(fig, run_dir / "response.png")
    return figure_files("response.png")


def with_cli_settings(
    config: ExperimentConfig, *, seed: int | None = None, duration: float | None = None,
    step: float | None = None,
) -> ExperimentConfig:
    """Apply the CLI's --seed/--duration/--step on top of a loaded config; --seed is the
    noise seed and IAFC's initial-parameter seed (``iafc.seed``) both."""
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
    iafc = config.iafc
    if seed is not None and iafc is not None:
        iafc = dataclasses.replace(iafc, seed=seed)
    return dataclasses.replace(config, simulation=simulation, mujoco=mujoco, iafc=iafc)


# ------------------------------------------------------ MuJoCo: a config unpacked once


def mujoco_settings(config: ExperimentConfig, *, duration: float | None = None,
                    seed: int | None = None) -> MujocoSettings | tuple[MujocoSettings, ...]:
    """The experiment's [simulation] and [mujoco] tables as the MuJoCo loop's settings; for
    a multi-joint spec one per joint (joint j's noise from seed + j, its own state bound
    and control limit, else the simulation's; every joint gets the input and output
    disturbances, joint 1's settings alone the dynamics pushes, applied once)."""
    mj, sim = mujoco_table(config), config.simulation
    base = MujocoSettings(
        duration=sim.duration if duration is None else float(duration),
        control_period=mj.control_period, noise_variance=sim.noise_variance,
        noise_period=sim.noise_period, seed=sim.seed if seed is None else int(seed),
        control_bound=sim.control_bound, control_limit=sim.control_limit,
        state_bound=mj.state_bound, input_disturbance=mj.input_disturbance,
        disturbances=sim.disturbances, law_at=sim.law_at)
    if not mj.multi:
        return base
    once = tuple(d for d in base.disturbances if d.entry != "dynamics")
    return tuple(dataclasses.replace(
        base, seed=base.seed + i, state_bound=j.state_bound,
        control_limit=base.control_limit if j.control_limit is None else j.control_limit,
        disturbances=base.disturbances if i == 0 else once)  # a push is applied once
        for i, j in enumerate(mj.joints))


def rollout_mujoco(
    config: ExperimentConfig,
    law: ControlLaw,
    *,
    duration: float | None = None,
    seed: int | None = None,
    progress: bool = False,
    model: mujoco.MjModel | None = None,
    on_step: StepObserver | None = None,
    engine: str | None = None,
) -> Trajectory:
    """Run ``law`` on the experiment's MuJoCo model from ``config.x0``: the config
    unpacked (:func:`mujoco_plant`, :func:`mujoco_settings`) and handed to
    :func:`fuzzyctl.sim.mujoco.simulate_mujoco` (its docstring: engines, returns, raises).

    Args:
        config: the experiment; its ``[mujoco]`` table gives model, names, step h,
            integrator, control period, motor, input disturbance and state bound; its
            ``[simulation]`` table the noise, the control bound and the control limit.
        law: a control law of the plant's order.
        duration: horizon (s); default ``config.simulation.duration``.
        seed: noise seed; default ``config.simulation.seed``.
        model: a compiled MjModel to use instead of loading ``config.mujoco.model`` (e.g.
            :func:`compiled_model`, or a variant); never changed.
        progress, on_step, engine: as :func:`~fuzzyctl.sim.mujoco.simulate_mujoco`.
    """
    mj = mujoco_table(config)
    plant = mujoco_plant(config, model)
    settings = mujoco_settings(config, duration=duration, seed=seed)
    meta = {"experiment": config.name, "model": mj.model, "integrator": mj.integrator}
    reference = config.references if config.multi else config.reference
    return simulate_mujoco(plant, law, reference, np.array(config.x0, dtype=float),
                           settings, progress=progress, on_step=on_step, engine=engine,
                           meta=meta)
