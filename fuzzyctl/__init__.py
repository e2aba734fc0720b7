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
:mod:`fuzzyctl.render` do it themselves.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: Every public name, by the module that defines it (each documented there). A name that is
#: also a submodule's (``fuzzyctl.verdict``, ``fuzzyctl.mujoco_plant``) is left out: importing
#: the submodule would replace it. The verdict comes with :func:`compute_metrics`.
_EXPORTS = {
    # experiments and plant specs
    "load_experiment": "fuzzyctl.spec",
    "available_experiments": "fuzzyctl.experiment",
    "experiments_dir": "fuzzyctl.experiment",
    "ExperimentConfig": "fuzzyctl.experiment",
    "check_spec": "fuzzyctl.spec",
    "available_models": "fuzzyctl.models",
    "load_model": "fuzzyctl.models",
    # running: a config end to end, or its pieces
    "run_experiment": "fuzzyctl.runner",
    "RunRecord": "fuzzyctl.runner",
    "rollout": "fuzzyctl.runner",
    "rollout_mujoco": "fuzzyctl.runner",
    "compiled_model": "fuzzyctl.runner",
    "mujoco_settings": "fuzzyctl.runner",
    "simulate": "fuzzyctl.sim.analytic",
    "SimulationSettings": "fuzzyctl.sim.analytic",
    "simulate_mujoco": "fuzzyctl.sim.mujoco",
    "MujocoSettings": "fuzzyctl.sim.mujoco",
    "run_sweep": "fuzzyctl.sweep",
    "tune": "fuzzyctl.tuning",
    "RobustnessSet": "fuzzyctl.tuning",
    # control laws
    "CONTROLLERS": "fuzzyctl.laws",
    "ControlLaw": "fuzzyctl.laws.protocol",
    "LawOutput": "fuzzyctl.laws.protocol",
    "AdaptiveFuzzyBackstepping": "fuzzyctl.laws.afbc",
    "IndirectAdaptiveFuzzy": "fuzzyctl.laws.iafc",
    "IdealBackstepping": "fuzzyctl.laws.ideal",
    "CompiledLaw": "fuzzyctl.laws.kernel",
    # Gymnasium (the gym extra)
    "FuzzyctlEnv": "fuzzyctl.gym_env",
    "SineSum": "fuzzyctl.core.reference",
    # results
    "Trajectory": "fuzzyctl.trajectory",
    "compute_metrics": "fuzzyctl.metrics",
    "model_bounds": "fuzzyctl.verdict",
    "plot_paper_figure": "fuzzyctl.plots",
    "plot_comparison": "fuzzyctl.plots",
    "plot_survival": "fuzzyctl.plots",
    "save_figure": "fuzzyctl.plots",
    "render_video": "fuzzyctl.render",
    "render_frames": "fuzzyctl.render",
    "ensure_gl_backend": "fuzzyctl.gl",
    # saved runs: read back, data out, side by side, replay, the report
    "load_run": "fuzzyctl.results",
    "SavedRun": "fuzzyctl.results",
    "write_trajectory": "fuzzyctl.export",
    "trajectory_columns": "fuzzyctl.export",
    "compare_runs": "fuzzyctl.compare",
    "view_run": "fuzzyctl.viewer",
    "write_report": "fuzzyctl.report",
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
