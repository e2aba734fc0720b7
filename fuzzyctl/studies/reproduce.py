"""The README's main job: every paper example reproduced, in MuJoCo too, under one folder.

``reproduce_all(out)`` writes

* ``out/paper/``: Figs. 3-8, the IAE table beside the paper's values, the IAFC survival
  study (:func:`fuzzyctl.studies.paper.reproduce_paper`);
* ``out/<experiment>/<run-id>/``: Examples 1 and 3 simulated in MuJoCo with the paper's
  controller (and IAFC on the cart-pole), and the robot specs of ``experiments/robots/``
  (dm_control's cart-pole and pendulum, a geared arm; the multi-joint two-link arm,
  dm_control's reacher and the Kinova JACO, and these three with their tuned designs), each
  with trajectory, metrics, plots and video;
* ``out/multijoint/``: decentralised AFBC against computed torque and independent PD on
  the two-link arm and the JACO, nominal and with a payload
  (:mod:`fuzzyctl.studies.baselines`);
* ``out/tuned/``: ``tuned.md``, the shipped tuned specs (``<robot>_tuned.toml``, from
  ``fuzzyctl tune``) against the derived designs, from the runs above;
* ``out/physics/``: the real-physics variants table (friction, end stops, limits...);
* ``out/pushes/``: the largest push each controller recovers from, on the pole and on the
  arm's link (:mod:`fuzzyctl.studies.pushes`): table, plot, a video for AFBC;
* ``out/summary.md``: what was made, where, and how long it took;
* ``out/index.html``: the report, every figure, table and video of the above on one page
  (:mod:`fuzzyctl.outputs.report`; relative links, so the folder can be moved).
"""

from __future__ import annotations

import datetime
import sys
import time
from pathlib import Path

from fuzzyctl.config.spec import load_experiment
from fuzzyctl.core.io import write_text
from fuzzyctl.core.progress import progress_bar
from fuzzyctl.outputs.report import write_report
from fuzzyctl.runner import run_experiment
from fuzzyctl.studies.tuning_report import tuned_table
from fuzzyctl.studies.warmup import warm_cache

#: (experiment, controller) pairs run in MuJoCo by ``reproduce``: the paper's Examples 1
#: and 3, then robots nobody wrote for the paper (experiments/robots/, plant specs only).
MUJOCO_RUNS = (
    ("ex1_pendulum", "afbc"), ("ex1_pendulum", "iafc"), ("ex3_arm_tracking", "afbc"),
    ("robots/dmc_cartpole", "afbc"), ("robots/dmc_pendulum", "afbc"),
    ("robots/geared_arm", "afbc"),
    # multi-joint specs (decentralised AFBC, one chain per joint: issue 12)
    ("robots/two_link_arm", "afbc"), ("robots/dmc_reacher", "afbc"),
    ("robots/jaco_arm", "afbc"),
    # the same robots with the designs `fuzzyctl tune` found (fuzzyctl.studies.tuning)
    ("robots/two_link_arm_tuned", "afbc"), ("robots/dmc_reacher_tuned", "afbc"),
    ("robots/jaco_arm_tuned", "afbc"),
)


def reproduce_all(out: Path, *, quick: bool = False) -> dict:
    """Run everything; returns {"text": a summary, "sections": timings and paths}."""
    from fuzzyctl.studies.baselines import write_baselines
    from fuzzyctl.studies.paper import reproduce_paper
    from fuzzyctl.studies.physics import write_physics_table
    from fuzzyctl.studies.pushes import write_push_study

    out = Path(out)
    kept = keep_previous(out, ("paper", "physics", "pushes", "multijoint", "tuned",
                               "summary.md"))
    sections: dict[str, dict] = {}
    started = time.perf_counter()
    warm_cache(log=lambda line: print(line, file=sys.stderr, flush=True))  # on every core
    sections["compile"] = {"path": "numba's cache (fuzzyctl.studies.warmup)",
                           "seconds": time.perf_counter() - started}
    t0 = time.perf_counter()
    reproduce_paper(out / "paper", progress=True, quick=quick)
    sections["paper"] = {"path": str(out / "paper"), "seconds": time.perf_counter() - t0}

    overrides = ("simulation.duration=3.0",) if quick else ()
    metrics: dict[str, dict] = {}  # spec -> its run's metrics (the tuned designs' table)
    bar = progress_bar(total=len(MUJOCO_RUNS), desc="mujoco runs", unit="run", keep=True)
    for name, controller in MUJOCO_RUNS:
        t0 = time.perf_counter()
        record = run_experiment(load_experiment(name, overrides), backend="mujoco",
                                controller=controller, out=out, progress=True)
        metrics.setdefault(name, record.metrics)
        sections[f"mujoco {name} {controller}"] = {
            "path": str(record.path), "seconds": time.perf_counter() - t0,
            "completed": record.trajectory.success, "success": record.metrics["success"],
            "summary": record.metrics["summary"], "iae": record.metrics["iae"],
        }
        bar.update(1)
    bar.close()
    write_text(out / "tuned" / "tuned.md", tuned_table(metrics))
    sections["tuned designs against the derived ones"] = {"path": str(out / "tuned"),
                                                         "seconds": 0.0}

    t0 = time.perf_counter()
    write_baselines(out / "multijoint", quick=quick)
    sections["multi-joint baselines"] = {"path": str(out / "multijoint"),
                                         "seconds": time.perf_counter() - t0}

    t0 = time.perf_counter()
    write_physics_table(out / "physics", quick=quick, progress=True)  # the sweep's pool
    sections["physics variants"] = {"path": str(out / "physics"),
                                    "seconds": time.perf_counter() - t0}

    t0 = time.perf_counter()
    write_push_study(out / "pushes", quick=quick)  # its pairs on threads
    sections["pushes"] = {"path": str(out / "pushes"), "seconds": time.perf_counter() - t0}

    total = time.perf_counter() - started
    lines = ["# fuzzyctl reproduce", "", f"Total wall time: {total:.0f} s"
             + (" (quick mode)" if quick else ""), "", "| part | where | seconds | result |",
             "|---|---|---|---|"]
    for key, info in sections.items():
        result = ""
        if "success" in info:  # the verdict: tracked, or failed: <criterion> at t = ...
            result = (info["summary"] if info["success"] else f"**{info['summary']}**"
                      if info["completed"] else f"**DIVERGED: {info['summary']}**")
            iae = info["iae"]  # a multi-joint run: one per joint
            result += (f", IAE {iae:.3g}" if not isinstance(iae, list) else
                       ", IAE per joint [" + ", ".join(f"{v:.3g}" for v in iae) + "]")
        lines.append(f"| {key} | {info['path']} | {info['seconds']:.0f} | {result} |")
    if kept is not None:
        lines += ["", f"The previous paper/, physics/, pushes/, multijoint/ and summary.md "
                  f"were moved to {kept}."]
    lines += ["", f"The report, with every figure, table and video: {out / 'index.html'}"]
    text = "\n".join(lines) + "\n"
    write_text(out / "summary.md", text)
    write_report(out, sections, summary=text)
    return {"text": text, "sections": sections, "seconds": total}


def keep_previous(out: Path, names: tuple[str, ...]) -> Path | None:
    """Move earlier ``names`` under ``out`` into ``out/previous/<UTC time>/`` (nothing is
    overwritten silently: run folders are new anyway, these summaries would be)."""
    present = [out / n for n in names if (out / n).exists()]
    if not present:
        return None
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y%m%dT%H%M%SZ")
    target = out / "previous" / stamp
    target.mkdir(parents=True, exist_ok=False)
    for path in present:
        path.rename(target / path.name)
    return target


def render_run(run_dir: Path, *, fps: float = 30, width: int = 640, height: int = 480,
               output: Path | None = None) -> Path:
    """Render ``video.mp4`` for a saved MuJoCo run folder.

    Raises:
        ResultsError: the folder is not a complete run (:func:`fuzzyctl.outputs.results.
            require_complete`), or its config.json or trajectory.npz cannot be read.
        ConfigError: the experiment has no [mujoco] table.
    """
    from fuzzyctl.core.io import writable_dir
    from fuzzyctl.errors import ConfigError
    from fuzzyctl.outputs.render import render_video
    from fuzzyctl.outputs.results import load_run
    from fuzzyctl.plants.mujoco.plant import configured_model

    run = load_run(run_dir)
    run_dir, config, traj = run.path, run.config, run.trajectory
    if config.mujoco is None:
        raise ConfigError(f"{run_dir}: the experiment has no [mujoco] table to render")
    path = Path(output) if output is not None else run_dir / "video.mp4"
    writable_dir(path.parent, "--output")
    joint = config.mujoco.joints[0].name if config.multi else config.mujoco.joint
    return render_video(traj, configured_model(config.mujoco), joint=joint,
                        path=path, fps=fps, width=width, height=height, progress=True,
                        camera=config.video)
