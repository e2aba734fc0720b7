"""fuzzyctl: adaptive fuzzy backstepping control (Ho, Wong & Rad 2008) with a MuJoCo testbed.

The Python API is the objects the ``fuzzyctl`` command itself uses, importable from here::

    import fuzzyctl

    config = fuzzyctl.load_experiment("ex1_pendulum")          # or a path to a TOML file
    traj = fuzzyctl.rollout(config, backend="mujoco")          # a fuzzyctl.Trajectory
    metrics = fuzzyctl.compute_metrics(traj)                   # IAE, ..., and the verdict
    print(metrics["iae"], metrics["summary"])

``examples/`` holds a runnable script for each use (the paper's Ex. 1 on both simulators,
a robot of your own, a video, a controller of your own, the Gymnasium environment); the
README's "Python API" section lists what is here.

Names are imported on first use (PEP 562), so ``import fuzzyctl`` loads neither MuJoCo nor
numba and changes no environment variable. To render videos from your own script, select
MuJoCo's off-screen backend before anything imports ``mujoco`` (``MUJOCO_GL=egl`` in the
environment, or :func:`fuzzyctl.ensure_gl_backend` first); the ``fuzzyctl`` command and
:mod:`fuzzyctl.outputs.render` do it themselves.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: Every public name, by the module that defines it (each documented there). A name that is
#: also a subpackage's (``fuzzyctl.config``, ``fuzzyctl.sweep``) is left out: importing the
#: subpackage would replace it. The verdict comes with :func:`compute_metrics`.
_EXPORTS = {
    # experiments and plant specs
    "load_experiment": "fuzzyctl.config.spec",
    "available_experiments": "fuzzyctl.config.experiment",
    "experiments_dir": "fuzzyctl.config.experiment",
    "ExperimentConfig": "fuzzyctl.config.experiment",
    "check_spec": "fuzzyctl.config.spec",
    "available_models": "fuzzyctl.plants.mujoco.models",
    "load_model": "fuzzyctl.plants.mujoco.models",
    # running: a config end to end, or its pieces
    "run_experiment": "fuzzyctl.runner",
    "RunRecord": "fuzzyctl.runner",
    "rollout": "fuzzyctl.runner",
    "rollout_mujoco": "fuzzyctl.runner",
    "compiled_model": "fuzzyctl.runner",
    "mujoco_settings": "fuzzyctl.runner",
    "simulate": "fuzzyctl.sim.analytic",
    "SimulationSettings": "fuzzyctl.sim.analytic",
    "simulate_mujoco": "fuzzyctl.sim.mujoco.run",
    "MujocoSettings": "fuzzyctl.sim.mujoco.plan",
    "run_sweep": "fuzzyctl.sweep.run",
    "tune": "fuzzyctl.studies.tuning",
    "RobustnessSet": "fuzzyctl.studies.tuning",
    # control laws
    "CONTROLLERS": "fuzzyctl.laws",
    "register_law": "fuzzyctl.laws.registry",
    "law_names": "fuzzyctl.laws.registry",
    "ControlLaw": "fuzzyctl.laws.protocol",
    "LawOutput": "fuzzyctl.laws.protocol",
    "AdaptiveFuzzyBackstepping": "fuzzyctl.laws.afbc",
    "IndirectAdaptiveFuzzy": "fuzzyctl.laws.iafc",
    "IdealBackstepping": "fuzzyctl.laws.ideal",
    "CompiledLaw": "fuzzyctl.laws.kernel",
    # Gymnasium (the gym extra)
    "FuzzyctlEnv": "fuzzyctl.envs.gym",
    "SineSum": "fuzzyctl.core.reference",
    # results
    "Trajectory": "fuzzyctl.sim.trajectory",
    "compute_metrics": "fuzzyctl.analysis.metrics",
    "model_bounds": "fuzzyctl.plants.mujoco.bounds",
    "plot_paper_figure": "fuzzyctl.outputs.plots",
    "plot_comparison": "fuzzyctl.outputs.plots",
    "plot_survival": "fuzzyctl.outputs.plots",
    "save_figure": "fuzzyctl.outputs.plots",
    "render_video": "fuzzyctl.outputs.render",
    "render_frames": "fuzzyctl.outputs.render",
    "ensure_gl_backend": "fuzzyctl.outputs.gl",
    # saved runs: read back, data out, side by side, replay, the report
    "load_run": "fuzzyctl.outputs.results",
    "SavedRun": "fuzzyctl.outputs.results",
    "write_trajectory": "fuzzyctl.outputs.export",
    "trajectory_columns": "fuzzyctl.outputs.export",
    "compare_runs": "fuzzyctl.outputs.compare",
    "view_run": "fuzzyctl.outputs.viewer",
    "write_report": "fuzzyctl.outputs.report",
    # errors
    "FuzzyctlError": "fuzzyctl.errors",
    "ConfigError": "fuzzyctl.errors",
    "ModelError": "fuzzyctl.errors",
    "DivergenceError": "fuzzyctl.errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    """Import ``name``'s module on first use and keep the object (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'fuzzyctl' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
