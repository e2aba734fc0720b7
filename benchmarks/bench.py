"""fuzzyctl's benchmarks: what the compiled closed loops cost, side by side.

    make bench                                        # everything (~13 min on 2 cores)
    python benchmarks/bench.py --only analytic,mujoco # some sections
    python benchmarks/bench.py --quick                # a smoke run: fewer, shorter repeats

Sections (benchmarks/README.md says what each compares and why):

  analytic  20 s analytic closed loop (paper gains, fuzzyctl.sim.analytic.simulate, RK4)
            for Ex. 1, Ex. 2, Ex. 3 and Ex. 3 with phi != 0: time per RK4 step as a ratio
            to one bare RK4 ``mj_step`` of the matching MJCF model (goal <= 3x), and the
            speed-up over python-control's ``input_output_response`` of the same loop
            (goal >= 50x);
  mujoco    the MuJoCo closed loop per physics step (compiled engine, and the callback
            engine) against bare ``mj_step`` in C (``mujoco.rollout.rollout``, open loop):
            AFBC, IAFC and the ideal law on the cart-pole, AFBC and ideal on the arm with
            motor, AFBC on each robot spec (goal <= 1.5x);
  run       the whole ``fuzzyctl run --no-video`` of Ex. 3 (a process, every output
            written), 100 s minus 0.01 s, per step against one bare RK4 ``mj_step``
            (goal <= 1.5x): AFBC and ideal on MuJoCo, AFBC analytic;
  sweep     the shipped MuJoCo sweep (experiments/sweeps/ex1_pole_mujoco.toml) in physics
            steps per second on all cores against open-loop ``mujoco.rollout`` of the same
            model on as many threads (goal >= 50 %), and its 1 -> 2 worker speed-up
            (goal >= 1.8x);
  video     a 20 s video rendered on all cores against one (bench_video);
  compile   a cold compile of everything (a subprocess, empty NUMBA_CACHE_DIR: one short
            run of every law / engine / backend; goal <= 60 s) and a warm start (a
            subprocess on that cache: import + one short rollout; goal <= 1 s).

The two sides of every ratio run in this one process, their repeats interleaved (A B A B
...), and the ratio is that of the best times. A section that fails prints its error and
the others go on. The summary table goes to stdout, everything (machine, versions, date)
to benchmarks/latest.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
import tomllib
import traceback
from collections.abc import Callable
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SECTIONS = ("analytic", "mujoco", "run", "sweep", "video", "compile")
SWEEP_FILE = ROOT / "experiments" / "sweeps" / "ex1_pole_mujoco.toml"


# ------------------------------------------------------------------ helpers


def timed(fn: Callable[[], object], clock: Callable[[], float] = time.perf_counter) -> float:
    start = clock()
    fn()
    return clock() - start


def interleaved(sides: dict[str, Callable[[], object]], repeats: int,
                clock: Callable[[], float] = time.perf_counter) -> dict[str, float]:
    """Best time of each side over ``repeats`` rounds (wall time, or ``clock``: CPU time
    with ``time.process_time`` for single-threaded sides on a shared machine); the order
    of the sides alternates from round to round."""
    best = {k: math.inf for k in sides}
    names = list(sides)
    for r in range(repeats):
        for k in (names if r % 2 == 0 else names[::-1]):
            best[k] = min(best[k], timed(sides[k], clock))
    return best


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict:
    import numba

    try:
        nproc = int(subprocess.run(["nproc"], capture_output=True, text=True).stdout)
    except (OSError, ValueError):
        nproc = os.cpu_count()
    return {
        "nproc": nproc, "cpu_model": cpu_model(), "python": sys.version.split()[0],
        "mujoco": mujoco.__version__, "numba": numba.__version__, "numpy": np.__version__,
        "platform": platform.platform(),
        "load_average_at_start": list(os.getloadavg()),
    }


def versions() -> dict:
    from importlib import metadata

    out = {}
    for name in ("fuzzyctl", "mujoco", "numba", "llvmlite", "numpy", "scipy", "control"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def git_commit() -> str | None:
    done = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True)
    return done.stdout.strip() or None


def us(seconds: float) -> str:
    return f"{seconds * 1e6:.2f} us"


def table(title: str, header: list[str], rows: list[list]) -> None:
    rows = [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    print(f"\n{title}")
    print("  " + "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    for row in rows:
        print("  " + "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)))


def goal(name: str, value: float, text: str, target: str, met: bool) -> dict:
    """One row of the summary table."""
    return {"benchmark": name, "value": value, "measured": text, "target": target,
            "met": bool(met)}


def finite(obj):
    """JSON-safe copy: non-finite floats become None."""
    if isinstance(obj, dict):
        return {str(k): finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def bare_rollout(model: mujoco.MjModel, cfg, steps: int,
                 control: np.ndarray | None = None) -> Callable[[], object]:
    """Open-loop ``mujoco.rollout.rollout`` (MuJoCo's C loop, no Python per step, no
    callback) of ``steps`` steps from the experiment's initial state: with ``control``
    (steps x nu) the closed loop's own commands replayed, so MuJoCo steps through the same
    states and contacts as the closed loop; else zero control."""
    from fuzzyctl.runner import mujoco_plant

    plant = mujoco_plant(cfg, model)  # one joint, or a multi-joint spec's JointsPlant
    data = mujoco.MjData(model)
    plant.set_state(data, np.asarray(cfg.x0, dtype=float))
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state, spec)
    if control is not None:
        return lambda: mujoco.rollout.rollout(model, data, state, control=control)
    return lambda: mujoco.rollout.rollout(model, data, state, nstep=steps)


def closed_loop_controls(cfg, law, model: mujoco.MjModel, steps: int) -> np.ndarray | None:
    """The actuator commands of the closed loop's first ``steps`` steps (data.ctrl after
    each step, read by an ``on_step`` observer on the callback engine, whose trajectory
    is the compiled engine's bit for bit), or None when the command changes inside a step
    (an input disturbance or a motor under RK4: one command per step cannot replay it)."""
    from fuzzyctl.runner import rollout_mujoco

    h = cfg.mujoco.physics_step
    controls = np.zeros((steps, model.nu))

    def record(m, d, k):
        controls[k] = d.ctrl

    traj = rollout_mujoco(cfg, law, duration=steps * h, model=model, on_step=record)
    if traj.meta["stages"] != "none" or not traj.success:
        return None
    return controls


def phi_law(cfg):
    """The paper's AFBC with phi != 0 (the law on jets): every step's disturbance bound
    set to constant = gain = 1e-3. (0.5 and 1 make Ex. 3's loop with the paper's gains
    diverge within 0.02 s, analytic and MuJoCo alike; 0.1 / 0.01 within 1.6 s. The cost
    per step does not depend on the values, only on phi != 0.)"""
    from fuzzyctl.laws.afbc import AdaptiveFuzzyBackstepping, DisturbanceBound

    bound = DisturbanceBound(constant=1e-3, gain=1e-3)
    steps = [dataclasses.replace(s, bound=bound) for s in cfg.afbc.steps]
    return AdaptiveFuzzyBackstepping(steps, gamma_power=cfg.afbc.gamma_power)


# ------------------------------------------------------------------ analytic


ANALYTIC_CASES = (  # (label, experiment, MJCF model of the same robot, phi != 0)
    ("Ex. 1 cart-pole", "ex1_pendulum", "ex1_pendulum", False),
    ("Ex. 2 tracking", "ex2_tracking", "ex1_pendulum", False),
    ("Ex. 3 arm", "ex3_arm_tracking", "ex3_arm_tracking", False),
    ("Ex. 3 arm, phi != 0", "ex3_arm_tracking", "ex3_arm_tracking", True),
)


def control_system(plant, law, reference):
    """python-control's NonlinearIOSystem of the same closed loop: state [x, adaptive],
    the update calls the plant's ``.dynamics`` and the law (Python calls of the same
    compiled code)."""
    import control

    from fuzzyctl.sim.analytic import reference_order

    n, order = plant.order, reference_order(law)

    def update(t, s, u, params):
        x, a = s[:n], s[n:]
        out = law(t, x, a, reference.derivatives(t, order))
        return np.concatenate([plant.dynamics(t, x, out.u), out.adaptive_rate])

    size = n + law.initial_adaptive_state().shape[0]
    return control.NonlinearIOSystem(update, None, inputs=0, states=size,
                                     name="closed_loop")


def analytic(quick: bool, repeats: int, log: Callable[[str], None]) -> dict:
    rows, summary = [], []
    for label, name, model_name, phi in ANALYTIC_CASES:
        try:
            row = analytic_one(label, name, model_name, phi, quick, repeats)
        except Exception as error:  # noqa: BLE001  (reported, the others go on)
            traceback.print_exc()
            rows.append({"case": label, "error": f"{type(error).__name__}: {error}"})
            continue
        rows.append(row)
        log(f"  analytic {label}: {row['ratio_to_mj_step']:.2f}x mj_step, "
            f"{row['speedup_over_control']:.0f}x python-control")
        summary.append(goal(f"analytic {label}: RK4 step / bare mj_step",
                            row["ratio_to_mj_step"], f"{row['ratio_to_mj_step']:.2f}x",
                            "<= 3x", row["ratio_to_mj_step"] <= 3.0))
        summary.append(goal(f"analytic {label}: speed-up over python-control",
                            row["speedup_over_control"], f"{row['speedup_over_control']:.0f}x",
                            ">= 50x", row["speedup_over_control"] >= 50.0))
    return {"cases": rows, "summary": summary}


def analytic_one(label, name, model_name, phi, quick, repeats) -> dict:
    import control

    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.runner import compiled_model
    from fuzzyctl.sim.analytic import simulate

    cfg = load_experiment(name)
    # noise off on both sides: python-control's continuous solver cannot take a sampled
    # noise; the cost per step of simulate is the same with it
    settings = dataclasses.replace(cfg.simulation, noise_variance=0.0,
                                   duration=4.0 if quick else 20.0)
    plant = cfg.build_plant()
    law = phi_law(cfg) if phi else cfg.build_controller("afbc")
    x0 = np.asarray(cfg.x0, dtype=float)
    steps = settings.n_steps
    model_cfg = load_experiment(model_name)
    model = compiled_model(model_cfg)
    if model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4:
        raise RuntimeError(f"{model_name}'s model does not integrate with RK4")
    got: dict = {}

    def run_simulate():
        got["sim"] = simulate(plant, law, cfg.reference, x0, settings)

    run_simulate()  # compile (or load from the cache)
    if not got["sim"].success:
        raise RuntimeError(f"simulate: {got['sim'].message}")
    best = interleaved({"simulate": run_simulate,
                        "mj_step": bare_rollout(model, model_cfg, steps)}, repeats)
    per_step = {k: v / steps for k, v in best.items()}

    # python-control on the same grid (t_eval = simulate's samples), its default solver
    # (scipy solve_ivp RK45, rtol 1e-3, atol 1e-6); a shorter horizon when 20 s would take
    # too long, the time then scaled per grid step
    system = control_system(plant, law, cfg.reference)
    s0 = np.concatenate([x0, law.initial_adaptive_state()])
    t = got["sim"].t
    probe_n = min(len(t), int(round(1.0 / settings.step)) + 1)
    probe = timed(lambda: control.input_output_response(system, t[:probe_n],
                                                        initial_state=s0))
    budget = 2.0 if quick else 5.0
    n_grid = int(min(len(t), max(probe_n, (probe_n - 1) * budget / max(probe, 1e-9) + 1)))
    pc_runs = 1 if probe * (n_grid / probe_n) > budget / 3 else 2
    pc_best = math.inf
    for _ in range(pc_runs):
        start = time.perf_counter()
        got["ct"] = control.input_output_response(system, t[:n_grid], initial_state=s0)
        pc_best = min(pc_best, time.perf_counter() - start)
    pc_per_step = pc_best / (n_grid - 1)
    resp, sim = got["ct"], got["sim"]
    gap = float(np.max(np.abs(resp.states[0] - sim.x[:n_grid, 0])))
    return {
        "case": label, "experiment": name, "phi_nonzero": phi, "mjcf_model": model_name,
        "step": settings.step, "duration": settings.duration, "rk4_steps": steps,
        "rules": [b.n_rules for b in getattr(law, "bases", ()) if b is not None],
        "adaptive_states": int(law.initial_adaptive_state().shape[0]),
        "repeats": repeats, "best_s": best,
        "seconds_per_step": {"simulate": per_step["simulate"],
                             "bare_mj_step_rk4": per_step["mj_step"],
                             "python_control": pc_per_step},
        "ratio_to_mj_step": per_step["simulate"] / per_step["mj_step"],
        "speedup_over_control": pc_per_step / per_step["simulate"],
        "python_control": {
            "solver": "solve_ivp RK45 (python-control default, rtol 1e-3, atol 1e-6), "
                      "t_eval = simulate's grid",
            "horizon_s": float(t[n_grid - 1]), "grid_steps": n_grid - 1, "runs": pc_runs,
            "seconds": pc_best, "success": bool(resp.success),
            "max_abs_dy_vs_simulate": gap,
        },
    }


# ------------------------------------------------------------------ mujoco


MUJOCO_CASES = (  # (label, experiment, law)
    ("cart-pole (Ex. 1) AFBC", "ex1_pendulum", "afbc"),
    ("cart-pole (Ex. 1) IAFC", "ex1_pendulum", "iafc"),
    ("cart-pole (Ex. 1) ideal", "ex1_pendulum", "ideal"),
    ("arm + motor (Ex. 3) AFBC", "ex3_arm_tracking", "afbc"),
    ("arm + motor (Ex. 3) ideal", "ex3_arm_tracking", "ideal"),
    ("robots/dmc_cartpole AFBC", "robots/dmc_cartpole", "afbc"),
    ("robots/dmc_pendulum AFBC", "robots/dmc_pendulum", "afbc"),
    ("robots/geared_arm AFBC", "robots/geared_arm", "afbc"),
    # decentralised AFBC on 6 joints (issue 12): 6 x 25 rules per step
    ("robots/jaco_arm AFBC, 6 joints", "robots/jaco_arm", "afbc"),
)


def mujoco_loop(quick: bool, repeats: int, log: Callable[[str], None]) -> dict:
    rows, summary = [], []
    for label, name, controller in MUJOCO_CASES:
        try:
            row = mujoco_one(label, name, controller, quick, repeats)
        except Exception as error:  # noqa: BLE001  (reported, the others go on)
            traceback.print_exc()
            rows.append({"case": label, "error": f"{type(error).__name__}: {error}"})
            continue
        rows.append(row)
        q = row["ratios"]
        log(f"  mujoco {label}: compiled {q['compiled']:.2f}x, callback {q['callback']:.1f}x")
        summary.append(goal(f"mujoco {label}: compiled step / bare mj_step", q["compiled"],
                            f"{q['compiled']:.2f}x", "<= 1.5x", q["compiled"] <= 1.5))
    return {"cases": rows, "summary": summary}


def mujoco_one(label, name, controller, quick, repeats) -> dict:
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.runner import compiled_model, rollout_mujoco

    cfg = load_experiment(name)
    law = cfg.build_controller(controller)
    model = compiled_model(cfg)
    h = cfg.mujoco.physics_step
    steps = int(round(min(20.0, (2_000 if quick else 10_000) * h) / h))
    cb_steps = 200 if quick else 500

    def compiled(n):
        def run():
            traj = rollout_mujoco(cfg, law, duration=n * h, model=model)
            if not traj.success:
                raise RuntimeError(traj.message)
        return run

    def callback():
        traj = rollout_mujoco(cfg, law, duration=cb_steps * h, model=model, engine="callback")
        if not traj.success:
            raise RuntimeError(traj.message)

    compiled(1)()  # compile (or load from the cache)
    callback()
    control = closed_loop_controls(cfg, law, model, steps)
    best = interleaved({"bare": bare_rollout(model, cfg, steps, control),
                        "compiled": compiled(steps), "compiled_1_step": compiled(1),
                        "callback": callback}, repeats, clock=time.process_time)
    bare = best["bare"] / steps
    per_step = {"bare_mj_step": bare, "compiled": best["compiled"] / steps,
                "compiled_marginal": (best["compiled"] - best["compiled_1_step"]) / (steps - 1),
                "callback": best["callback"] / cb_steps}
    return {
        "case": label, "experiment": name, "law": controller, "timestep": h,
        "integrator": cfg.mujoco.integrator, "motor": cfg.mujoco.motor is not None,
        "input_disturbance": bool(cfg.mujoco.input_disturbance.amplitudes),
        "noise_variance": cfg.simulation.noise_variance,
        "steps": steps, "callback_steps": cb_steps, "repeats": repeats,
        "bare_control": "zero" if control is None else "replayed", "clock": "process_time",
        "seconds_per_step": per_step, "compiled_call_setup_s": best["compiled_1_step"],
        "ratios": {"compiled": per_step["compiled"] / bare,
                   "compiled_marginal": per_step["compiled_marginal"] / bare,
                   "callback": per_step["callback"] / bare},
    }


# ------------------------------------------------------------------ sweep


def shipped_sweep():
    """The shipped sweep file as it is; if it does not load because of its
    ``engine = "auto"`` (older spelling; every law now runs on the compiled engine), with
    engine "compiled" and a note saying so."""
    from fuzzyctl.errors import ConfigError
    from fuzzyctl.sweep.spec import load_sweep

    try:
        return load_sweep(SWEEP_FILE), None
    except ConfigError as error:
        data = tomllib.loads(SWEEP_FILE.read_text())
        if data.get("engine") != "auto":
            raise
        data["engine"] = "compiled"
        return load_sweep(data), (f"the shipped file does not load ({error}); run with "
                                  "engine = \"compiled\" (what \"auto\" meant for AFBC, and "
                                  "every law is compiled now)")


def sweep_bench(quick: bool, workers: int, repeats: int, log: Callable[[str], None]) -> dict:
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.runner import compiled_model
    from fuzzyctl.sweep.run import run_sweep

    sweep, note = shipped_sweep()
    limit = 12 if quick else None
    counts = sorted({1, workers})
    pools = ("threads", "processes")  # the default first; the same runs on both
    seconds: dict[str, dict[str, list[float]]] = {p: {str(w): [] for w in counts}
                                                  for p in pools}
    inside: dict[str, dict[str, float]] = {p: {} for p in pools}
    results: dict = {}
    # the fixed cost: the same sweep again on its own folder, every run's record there
    # (resumed: nothing to run; the records read, the table, plots and manifest written)
    order = [(p, w) for p in pools for w in counts]
    resumed_s: list[float] = []
    for r in range(repeats):
        for pool, w in (order if r % 2 == 0 else order[::-1]):
            with tempfile.TemporaryDirectory() as out:
                start = time.perf_counter()
                result = run_sweep(sweep, out, workers=w, limit=limit, progress=False,
                                   pool=pool)
                seconds[pool][str(w)].append(time.perf_counter() - start)
                if pool == "threads" and w == workers:
                    start = time.perf_counter()
                    again = run_sweep(sweep, out, workers=w, limit=limit, progress=False,
                                      pool=pool)
                    resumed_s.append(time.perf_counter() - start)
                    if again.executed:
                        raise RuntimeError(f"the resumed sweep ran {again.executed} runs")
            if result.counts.get("failed", 0):  # diverged runs are results, not errors
                raise RuntimeError(f"sweep runs failed: {result.counts}")
            results[(pool, str(w))] = result
            inside[pool][str(w)] = sum(float(row.get("wall_time_s") or 0.0)
                                       for row in result.rows)
    base = load_experiment(sweep.experiment_file)
    h = base.mujoco.physics_step
    rows = results[("threads", str(workers))].rows
    physics_steps = int(sum(round(float(row["t_end"]) / h) for row in rows))
    runs = len(rows)
    best_by_pool = {p: {k: min(v) for k, v in seconds[p].items()} for p in pools}
    best = best_by_pool["threads"]
    steps_per_s = {k: physics_steps / v for k, v in best.items()}

    # open loop: the same number of runs x steps on the base model (scaled pole variants
    # cost the same), mujoco.rollout with one MjData per thread
    model = compiled_model(base)
    per_run = int(round(physics_steps / runs))
    data0 = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data0, state, spec)
    initial = np.tile(state, (runs, 1))
    pools = {str(w): [mujoco.MjData(model) for _ in range(w)] for w in counts}

    def open_loop(w):
        return lambda: mujoco.rollout.rollout(model, pools[str(w)], initial, nstep=per_run)

    open_best = interleaved({str(w): open_loop(w) for w in counts}, 3)
    open_steps_per_s = {k: runs * per_run / v for k, v in open_best.items()}
    fraction = steps_per_s[str(workers)] / open_steps_per_s[str(workers)]
    speedup = best["1"] / best[str(workers)]
    # steady state: the steps over the sweep's time less its fixed cost
    fixed_s = min(resumed_s)
    steady = physics_steps / max(best[str(workers)] - fixed_s, 1e-9)
    steady_fraction = steady / open_steps_per_s[str(workers)]
    processes = best_by_pool["processes"]
    log(f"  sweep: {steps_per_s[str(workers)]:.0f} steps/s on {workers} threads "
        f"({fraction:.1%} of open loop), {speedup:.2f}x over 1; processes: "
        f"{physics_steps / processes[str(workers)]:.0f} steps/s, "
        f"{processes['1'] / processes[str(workers)]:.2f}x over 1")
    summary = [
        goal(f"sweep ex1_pole_mujoco: steps/s on {workers} workers / open-loop "
             f"mujoco.rollout ({workers} threads)", fraction, f"{fraction:.1%}", ">= 50 %",
             fraction >= 0.5),
        goal(f"sweep ex1_pole_mujoco: 1 -> {workers} workers speed-up", speedup,
             f"{speedup:.2f}x", ">= 1.8x", speedup >= 1.8),
        goal(f"sweep ex1_pole_mujoco, steady state (less the fixed cost): steps/s on "
             f"{workers} workers / open loop", steady_fraction, f"{steady_fraction:.1%}",
             ">= 50 %", steady_fraction >= 0.5),
        goal("sweep ex1_pole_mujoco: fixed cost per sweep (the sweep resumed, nothing to "
             "run)", fixed_s, f"{fixed_s:.2f} s", "<= 1 s", fixed_s <= 1.0),
    ]
    return {
        "sweep_file": str(SWEEP_FILE.relative_to(ROOT)), "note": note, "runs": runs,
        "counts": results[("threads", str(workers))].counts,
        "limit": limit, "physics_steps": physics_steps, "workers": workers,
        "pool": "threads (the default; the summary's lines)",
        "repeats": repeats, "seconds": seconds["threads"], "best_s": best,
        "steps_per_s": steps_per_s,
        "time_inside_runs_s": inside["threads"],
        "steps_per_s_inside_runs_one_core": {k: physics_steps / v
                                             for k, v in inside["threads"].items() if v > 0},
        "processes": {"seconds": seconds["processes"], "best_s": processes,
                      "steps_per_s": {k: physics_steps / v for k, v in processes.items()},
                      "time_inside_runs_s": inside["processes"],
                      "speedup": processes["1"] / processes[str(workers)]},
        "open_loop": {"what": "mujoco.rollout.rollout, zero control, base model, one MjData "
                              "per thread", "best_s": open_best,
                      "steps_per_s": open_steps_per_s},
        "fraction_of_open_loop": fraction, "speedup": speedup,
        "steady_state": {"what": "fixed cost: the sweep run again on its folder (every "
                                 "record there: read, table, plots, manifest); steady: "
                                 "the steps over the best sweep time less that",
                         "resumed_s": resumed_s, "fixed_cost_s": fixed_s,
                         "steps_per_s": steady, "fraction_of_open_loop": steady_fraction},
        "summary": summary,
    }


# ------------------------------------------------------------------ whole run

RUN_CASES = (  # (label, experiment, backend, law)
    ("ex3_arm_tracking AFBC, mujoco", "ex3_arm_tracking", "mujoco", "afbc"),
    ("ex3_arm_tracking ideal, mujoco", "ex3_arm_tracking", "mujoco", "ideal"),
    ("ex3_arm_tracking AFBC, analytic", "ex3_arm_tracking", "analytic", "afbc"),
)
RUN_SECONDS, EMPTY_SECONDS = 100.0, 0.01


def run_command(name: str, backend: str, controller: str, duration: float,
                out: str) -> list[str]:
    return [sys.executable, "-m", "fuzzyctl", "run", name, "--no-video", "--backend",
            backend, "--controller", controller, "--duration", repr(duration), "--out", out,
            "-q"]


def whole_run(quick: bool, repeats: int, log: Callable[[str], None]) -> dict:
    """The whole ``fuzzyctl run --no-video`` (a fresh process: start-up, checks, the run,
    trajectory.npz / .csv / .parquet, metrics, verdict, plots, manifest) of a 100 s
    horizon minus the same with a near-empty one (0.01 s), per step, against one bare
    RK4 ``mj_step`` of the experiment's model (mujoco.rollout, zero control, CPU time):
    what a step costs the user with every output written. Wall time, best of interleaved
    repeats."""
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.runner import compiled_model

    rows, summary = [], []
    seconds = 20.0 if quick else RUN_SECONDS
    for label, name, backend, controller in RUN_CASES:
        cfg = load_experiment(name)
        h = cfg.mujoco.physics_step if backend == "mujoco" else \
            cfg.simulation.step * cfg.simulation.substeps
        steps = int(round(seconds / h))
        empty_steps = int(round(EMPTY_SECONDS / h))
        model = compiled_model(cfg)
        bare = bare_rollout(model, cfg, steps - empty_steps)
        with tempfile.TemporaryDirectory() as out:
            def run(duration, out=out, name=name, backend=backend, controller=controller):
                def go():
                    done = subprocess.run(run_command(name, backend, controller, duration,
                                                      out),
                                          env={**os.environ, "MUJOCO_GL": "egl"},
                                          capture_output=True, text=True)
                    if done.returncode not in (0, 1):  # 1: the verdict failed, a result
                        raise RuntimeError(f"fuzzyctl run failed:\n{done.stderr}")
                return go

            run(seconds)()  # the numba cache warm, the files' first write done
            best = {"full": math.inf, "empty": math.inf, "bare": math.inf}
            sides = {"full": (run(seconds), time.perf_counter),
                     "empty": (run(EMPTY_SECONDS), time.perf_counter),
                     "bare": (bare, time.process_time)}
            names = list(sides)
            for r in range(repeats):
                for k in (names if r % 2 == 0 else names[::-1]):
                    fn, clock = sides[k]
                    best[k] = min(best[k], timed(fn, clock))
        bare_step = best["bare"] / (steps - empty_steps)
        per_step = (best["full"] - best["empty"]) / (steps - empty_steps)
        ratio = per_step / bare_step
        rows.append({"case": label, "experiment": name, "backend": backend, "law": controller,
                     "step": h, "horizon_s": seconds, "steps": steps,
                     "empty_horizon_s": EMPTY_SECONDS, "repeats": repeats,
                     "best_s": best, "seconds_per_step": {"run": per_step, "bare": bare_step},
                     "ratio": ratio,
                     "command": " ".join(run_command(name, backend, controller, seconds,
                                                     "OUT")[1:])})
        log(f"  run {label}: {best['full']:.2f} s ({seconds:.0f} s) - {best['empty']:.2f} s "
            f"({EMPTY_SECONDS} s): {us(per_step)} per step, {ratio:.2f}x a bare step")
        summary.append(goal(f"whole fuzzyctl run {label}, {seconds:.0f} s: per step / bare "
                            "mj_step", ratio, f"{ratio:.2f}x", "<= 1.5x", ratio <= 1.5))
    return {"cases": rows, "summary": summary}


# ------------------------------------------------------------------ compile

# Fresh interpreters (``python -c``) on the NUMBA_CACHE_DIR the parent sets.
_COLD_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
import dataclasses
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.sim.analytic import simulate
from fuzzyctl.runner import rollout_mujoco
sys.path.insert(0, sys.argv[1])
from bench import phi_law
t1 = time.perf_counter()
done, failed = [], []
for name in ("ex1_pendulum", "ex2_tracking", "ex3_arm_tracking", "robots/dmc_cartpole",
             "robots/dmc_pendulum", "robots/geared_arm"):
    cfg = load_experiment(name)
    laws = {}
    for c in ("afbc", "iafc", "ideal"):
        try:
            laws[c] = cfg.build_controller(c)
        except Exception as e:
            failed.append([name, c, "build", f"{type(e).__name__}: {e}"])
    if name.startswith("ex3"):
        laws["afbc_phi"] = phi_law(cfg)
    for c, law in laws.items():
        runs = []
        if getattr(cfg, "plant", None) is not None:
            s = dataclasses.replace(cfg.simulation, duration=0.05)
            runs.append(("analytic", lambda: simulate(cfg.build_plant(), law, cfg.reference,
                                                      cfg.x0, s)))
        if cfg.mujoco is not None:
            for engine in ("compiled", "callback"):
                runs.append((engine, lambda e=engine: rollout_mujoco(
                    cfg, law, duration=0.05, engine=e)))
        for what, run in runs:
            t = time.perf_counter()
            try:
                run()
                done.append([name, c, what, time.perf_counter() - t])
            except Exception as e:
                failed.append([name, c, what, f"{type(e).__name__}: {e}"])
for name in ("robots/two_link_arm", "robots/jaco_arm"):  # several joints: 2, 6
    cfg = load_experiment(name)
    t = time.perf_counter()
    try:
        rollout_mujoco(cfg, cfg.build_controller("afbc"), duration=0.02, engine="compiled")
        done.append([name, "afbc", "compiled", time.perf_counter() - t])
    except Exception as e:
        failed.append([name, "afbc", "compiled", f"{type(e).__name__}: {e}"])
print(json.dumps({"import_s": t1 - t0, "runs_s": time.perf_counter() - t1,
                  "total_s": time.perf_counter() - t0, "done": done, "failed": failed}))
"""

# A robot nobody ran, with a number of joints no shipped robot has (3): the first
# `fuzzyctl run --no-video` of its spec with the built-ins in the cache.
_UNSEEN_CHILD = r"""
import json, subprocess, sys, time
t0 = time.perf_counter()
done = subprocess.run([sys.executable, "-m", "fuzzyctl", "run", sys.argv[1], "--backend",
                       "mujoco", "--no-video", "--duration", "4", "--out", sys.argv[2], "-q"],
                      capture_output=True, text=True)
print(json.dumps({"wall_s": time.perf_counter() - t0, "returncode": done.returncode,
                  "stderr": done.stderr[-500:]}))
"""

# A law of your own, compiled with numba (examples/own_controller_laws.py's PD): a 3 s
# Ex. 1 run on MuJoCo's compiled engine; run twice, the second loads its entry from disk.
_USER_LAW_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
sys.path.insert(0, sys.argv[1])
from own_controller_laws import PD
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.runner import rollout_mujoco
cfg = load_experiment("ex1_pendulum")
run = rollout_mujoco(cfg, PD(100.0, 20.0), duration=3.0)
print(json.dumps({"wall_s": time.perf_counter() - t0, "engine": run.meta["engine"]}))
"""

_WARM_CHILD = r"""
import time
t0 = time.perf_counter()
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.runner import rollout_mujoco
t1 = time.perf_counter()
cfg = load_experiment("ex1_pendulum")
rollout_mujoco(cfg, cfg.build_controller("afbc"), duration=0.1)
t2 = time.perf_counter()
import json
print(json.dumps({"import_s": t1 - t0, "rollout_s": t2 - t1, "total_s": t2 - t0}))
"""


def _child(code: str, env: dict, *args: str) -> tuple[dict, float]:
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True,
                          text=True, timeout=600)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"child failed ({done.returncode}):\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1]), wall


def _unseen_robot(env: dict, folder: Path) -> dict:
    """The first run of a random 3-joint arm (:data:`_UNSEEN_CHILD`), or why not."""
    generator = ROOT.parent / "shared" / "robots" / "random_arm.py"
    if not generator.is_file():
        return {"skipped": f"no {generator}"}
    spec = subprocess.run([sys.executable, str(generator), "--seed", "5", "--joints", "3",
                           "--out", str(folder / "arm")], capture_output=True, text=True,
                          check=True).stdout.strip()
    return _child(_UNSEEN_CHILD, env, spec, str(folder / "runs"))[0]


def compile_bench(quick: bool, log: Callable[[str], None]) -> dict:
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache, "MUJOCO_GL": "egl"}
        cold, cold_wall = _child(_COLD_CHILD, env, str(HERE))
        log(f"  cold compile: {cold_wall:.1f} s")
        warm_runs = [_child(_WARM_CHILD, env) for _ in range(1 if quick else 3)]
        warm_all, warm_all_wall = _child(_COLD_CHILD, env, str(HERE))
        unseen = _unseen_robot(env, Path(cache))
        user = [_child(_USER_LAW_CHILD, env, str(ROOT / "examples"))[0] for _ in range(2)]
    warm, warm_wall = min(warm_runs, key=lambda r: r[1])
    log(f"  warm start: {warm_wall:.2f} s")
    log(f"  unseen 3-joint arm, first run: {unseen.get('wall_s', float('nan')):.1f} s")
    log(f"  a user's compiled law, 3 s run: {user[0]['wall_s']:.1f} s, then "
        f"{user[1]['wall_s']:.1f} s in a new process")
    summary = [
        goal("cold compile of everything (subprocess, empty numba cache)", cold_wall,
             f"{cold_wall:.1f} s", "<= 60 s", cold_wall <= 60.0),
        goal("warm start (subprocess: import + one short rollout)", warm_wall,
             f"{warm_wall:.2f} s", "<= 1 s", warm_wall <= 1.0),
    ]
    if "wall_s" in unseen:
        summary.append(goal(
            "first run of an unseen 3-joint arm (fuzzyctl run --no-video, 4 s, warm cache)",
            unseen["wall_s"], f"{unseen['wall_s']:.1f} s", "<= 5 s", unseen["wall_s"] <= 5.0))
    second = user[1]["wall_s"]
    summary.append(goal("a user's compiled law: second 3 s run in a new process",
                        second, f"{second:.1f} s", "<= 3 s", second <= 3.0))
    return {
        "cold": {"wall_s": cold_wall, **cold}, "warm": {"wall_s": warm_wall, **warm},
        "warm_walls_s": [w for _, w in warm_runs],
        "warm_everything": {"wall_s": warm_all_wall, "import_s": warm_all["import_s"],
                            "runs_s": warm_all["runs_s"]},
        "unseen_robot": unseen, "user_law_runs": user,
        "what": "cold: every law (afbc, iafc, ideal; afbc with phi != 0 on ex3) on every "
                "backend/engine (analytic; mujoco compiled and callback) of ex1, ex2, ex3 "
                "and the three robot specs, 0.05 s each, and decentralised AFBC on the "
                "two-link arm and the JACO (compiled engine), in a fresh interpreter with an "
                "empty NUMBA_CACHE_DIR; wall time of the subprocess. warm: import + a 0.1 s "
                "rollout of ex1 AFBC (compiled engine) on that cache, best of the runs. "
                "unseen_robot: `fuzzyctl run` of a random 3-joint arm (shared/robots/"
                "random_arm.py --joints 3) on that cache. user_law_runs: the PD of "
                "examples/own_controller_laws.py, 3 s on MuJoCo, in two fresh processes.",
        "summary": summary,
    }


# ------------------------------------------------------------------ video (wiring)


def video_section(full: bool, workers: int, log: Callable[[str], None]) -> dict:
    """bench_video at its quick size (320 x 240, one repeat) unless --video-full (640 x
    480, two repeats: about 15 minutes on this 2-core machine, over the run's budget)."""
    v = bench_video(not full, workers)
    target = v.get("goal_speedup_2_cores", 1.8)
    cores = v["speedup_over_one_thread"]  # the goal: on all cores vs on one core
    log(f"  video: {cores:.2f}x on {workers} processes over the renderer on one core, "
        f"{v['speedup']:.2f}x over one process (whose llvmpipe threads use every core)")
    v["summary"] = [goal(f"video {v['video_seconds']:.0f} s: {workers} processes vs one core",
                         cores, f"{cores:.2f}x", f">= {target}x", cores >= target)]
    return v


# ------------------------------------------------------------------ (e) video

# Run in a fresh interpreter (``python -c``): MUJOCO_GL=egl before mujoco loads, and the
# render workers ('spawn') then re-import no benchmark script.
_VIDEO_CHILD = r"""
import json, os, sys, tempfile, time
from pathlib import Path
os.environ.setdefault("MUJOCO_GL", "egl")
import numpy as np
from fuzzyctl.outputs.render import render_video
p = json.loads(sys.argv[1])
try:  # a real 20 s cart-pole run (Ex. 1 on MuJoCo)
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.plants.mujoco.plant import configured_model
    from fuzzyctl.runner import rollout
    cfg = load_experiment("ex1_pendulum")
    traj = rollout(cfg, backend="mujoco")  # the default engine
    model, joint, source = configured_model(cfg.mujoco), cfg.mujoco.joint, "ex1_pendulum"
except Exception as error:  # the API moved: a synthetic swing of the same length
    from fuzzyctl.plants.mujoco.models import load_model
    from fuzzyctl.sim.trajectory import Trajectory
    t = np.arange(2001) * 0.01
    x1 = 0.4 * np.exp(-t / 5) * np.cos(2 * t)
    x = np.stack([x1, np.gradient(x1, 0.01)], axis=1)
    traj = Trajectory(t=t, x=x, y=x1.copy(), y_m=np.zeros_like(t), u=np.zeros_like(t),
                      z=x.copy(), adaptive=np.zeros((len(t), 1)), qpos=None)
    model, joint = load_model("cartpole"), "pole_hinge"
    source = f"synthetic ({type(error).__name__}: {error})"
seconds = {str(w): [] for w in p["workers"]}
same = True
with tempfile.TemporaryDirectory() as folder:
    for r in range(p["repeats"]):
        for w in (p["workers"] if r % 2 == 0 else p["workers"][::-1]):
            out = Path(folder) / f"w{w}.mp4"
            start = time.perf_counter()
            render_video(traj, model, joint=joint, path=out, fps=p["fps"], width=p["width"],
                         height=p["height"], workers=w)
            seconds[str(w)].append(time.perf_counter() - start)
    files = [(Path(folder) / f"w{w}.mp4").read_bytes() for w in p["workers"]]
    same = all(f == files[0] for f in files)
print(json.dumps({"seconds": seconds, "same_mp4": same, "source": source,
                  "duration": float(traj.t[-1] - traj.t[0])}))
"""


def bench_video(quick: bool = False, workers: int | None = None) -> dict:
    """A 20 s video (fuzzyctl.outputs.render.render_video, default look) rendered in one process
    (workers=1) and split over ``workers`` processes (default: every CPU), interleaved;
    and, in its own process, with Mesa's llvmpipe held to one thread (LP_NUM_THREADS=1:
    the renderer on one core). Ratios of the best times."""
    workers = workers or os.cpu_count() or 1
    width, height = (320, 240) if quick else (640, 480)
    params = {"fps": 30, "width": width, "height": height, "repeats": 1 if quick else 2}

    def child(env: dict, counts: list[int]) -> dict:
        done = subprocess.run(
            [sys.executable, "-c", _VIDEO_CHILD, json.dumps({**params, "workers": counts})],
            env={**os.environ, "MUJOCO_GL": "egl", **env}, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"video benchmark failed:\n{done.stderr}")
        return json.loads(done.stdout.strip().splitlines()[-1])

    main_run = child({}, [1, workers])
    one_core = child({"LP_NUM_THREADS": "1"}, [1])
    best = {k: min(v) for k, v in main_run["seconds"].items()}
    one_core_s = min(one_core["seconds"]["1"])
    return {
        "what": "fuzzyctl.outputs.render.render_video of a cart-pole run (ghost, overlay, plot), "
                "H.264 encoded, wall time from call to file",
        "trajectory": main_run["source"], "video_seconds": main_run["duration"],
        **params, "frames_height": height + 2 * round(3 * height / 16), "workers": workers,
        "seconds": main_run["seconds"], "best_s": best,
        "one_process_llvmpipe_one_thread_s": one_core_s,
        "speedup": best["1"] / best[str(workers)],
        "speedup_over_one_thread": one_core_s / best[str(workers)],
        "same_mp4": main_run["same_mp4"], "goal_speedup_2_cores": 1.8,
        "note": "workers=1 is one process, but Mesa's llvmpipe rasterises on its own "
                "threads too (it uses more than one core); the workers run one llvmpipe "
                "thread each",
    }


def report_video(v: dict) -> None:
    w = v["workers"]
    rows = [["1 process", f"{v['best_s']['1']:.1f} s", ""],
            ["1 process, llvmpipe 1 thread", f"{v['one_process_llvmpipe_one_thread_s']:.1f} s",
             ""],
            [f"{w} processes", f"{v['best_s'][str(w)]:.1f} s",
             f"{v['speedup']:.2f}x ({v['speedup_over_one_thread']:.2f}x over 1 thread)"]]
    table(f"(e) {v['video_seconds']:.0f} s video at {v['fps']} fps, {v['width']} x "
          f"{v['frames_height']} ({v['trajectory'][:40]}): best of {v['repeats']}",
          ["render_video", "wall time", "speedup"], rows)
    print(f"  same MP4 bytes: {v['same_mp4']}")


# ------------------------------------------------------------------ report and main


def report(results: dict) -> None:
    m = results["machine"]
    print(f"\nfuzzyctl benchmarks, {results['date']}: {m['nproc']} CPUs ({m['cpu_model']}), "
          f"MuJoCo {m['mujoco']}, numba {m['numba']}, load average "
          f"{m['load_average_at_start'][0]:.2f} at start, {m['load_average_at_end'][0]:.2f} "
          f"at end, {results['total_s']:.0f} s in all")
    if "analytic" in results and "cases" in results["analytic"]:
        rows = [[r["case"], r["step"], us(r["seconds_per_step"]["simulate"]),
                 us(r["seconds_per_step"]["bare_mj_step_rk4"]),
                 f"{r['ratio_to_mj_step']:.2f}x", us(r["seconds_per_step"]["python_control"]),
                 f"{r['python_control']['horizon_s']:.1f} s",
                 f"{r['speedup_over_control']:.0f}x",
                 f"{r['python_control']['max_abs_dy_vs_simulate']:.1e}"]
                for r in results["analytic"]["cases"] if "error" not in r]
        table("analytic closed loop, per RK4 step (noise off), best of interleaved repeats",
              ["case", "h", "simulate", "bare mj_step", "ratio", "python-control",
               "(horizon)", "speed-up", "max |dy|"], rows)
    if "mujoco" in results and "cases" in results["mujoco"]:
        rows = [[r["case"], f"{r['timestep']} {r['integrator']}",
                 us(r["seconds_per_step"]["bare_mj_step"]),
                 us(r["seconds_per_step"]["compiled"]), f"{r['ratios']['compiled']:.2f}x",
                 f"{r['ratios']['compiled_marginal']:.2f}x",
                 us(r["seconds_per_step"]["callback"]), f"{r['ratios']['callback']:.1f}x",
                 r.get("bare_control", "zero")]
                for r in results["mujoco"]["cases"] if "error" not in r]
        table("MuJoCo closed loop per physics step vs bare mj_step (mujoco.rollout, C; its "
              "control: the closed loop's replayed, or zero): best CPU time of interleaved "
              "repeats",
              ["case", "h, integrator", "bare", "compiled", "ratio", "(marginal)", "callback",
               "ratio", "bare control"], rows)
    if "run" in results and "cases" in results["run"]:
        rows = [[r["case"], f"{r['best_s']['full']:.2f} s", f"{r['best_s']['empty']:.2f} s",
                 r["steps"], us(r["seconds_per_step"]["run"]),
                 us(r["seconds_per_step"]["bare"]), f"{r['ratio']:.2f}x"]
                for r in results["run"]["cases"]]
        table("whole `fuzzyctl run --no-video` (a process, every output written): 100 s "
              "minus 0.01 s, per step, vs bare mj_step; best of interleaved repeats",
              ["case", "100 s run", "0.01 s run", "steps", "per step", "bare", "ratio"],
              rows)
    s = results.get("sweep")
    if s and "best_s" in s:
        w = str(s["workers"])
        shown = [("threads", s), *([("processes", s["processes"])] if "processes" in s else [])]
        rows = [[f"fuzzyctl sweep, {k} {pool}", f"{p['best_s'][k]:.2f} s",
                 f"{p['steps_per_s'][k]:.0f}",
                 f"{s['open_loop']['steps_per_s'][k]:.0f}",
                 f"{p['steps_per_s'][k] / s['open_loop']['steps_per_s'][k]:.1%}"]
                for pool, p in shown for k in p["best_s"]]
        table(f"sweep {s['sweep_file']}: {s['runs']} runs, {s['physics_steps']} physics steps",
              ["", "wall time", "physics steps/s", "open loop (same threads)", "fraction"],
              rows)
        print(f"  1 -> {w} threads: {s['speedup']:.2f}x; time inside the runs (sum of "
              f"wall_time_s): {s['time_inside_runs_s'][w]:.2f} s")
        if "steady_state" in s:
            st = s["steady_state"]
            print(f"  steady state ({w} threads, less the fixed cost of a resumed sweep): "
                  f"{st['steps_per_s']:.0f} steps/s ({st['fraction_of_open_loop']:.1%} of "
                  f"open loop), fixed cost {st['fixed_cost_s']:.2f} s")
        if "processes" in s:
            print(f"  1 -> {w} processes: {s['processes']['speedup']:.2f}x; inside the runs "
                  f"{s['processes']['time_inside_runs_s'][w]:.2f} s")
        if s.get("note"):
            print(f"  note: {s['note']}")
    if "video" in results and "best_s" in results["video"]:
        report_video(results["video"])
    c = results.get("compile")
    if c and "cold" in c:
        print(f"\ncompile: cold {c['cold']['wall_s']:.1f} s (import {c['cold']['import_s']:.1f}"
              f" s, {len(c['cold']['done'])} short runs), warm start {c['warm']['wall_s']:.2f} s"
              f" (import {c['warm']['import_s']:.2f} s + rollout {c['warm']['rollout_s']:.2f} s)"
              f", every run from the warm cache {c['warm_everything']['wall_s']:.1f} s")
        for f in c["cold"]["failed"]:
            print(f"  not run: {' '.join(map(str, f))}")
    rows = [[g["benchmark"], g["measured"], g["target"], "yes" if g["met"] else "NO"]
            for g in results["summary"]]
    rows += [[f"{name}: FAILED", e.splitlines()[-1][:60], "", "-"]
             for name, e in results["errors"].items()]
    table("summary", ["benchmark", "measured", "target", "met"], rows)


def parse_only(text: str | None) -> list[str]:
    if not text:
        return list(SECTIONS)
    names = [n.strip() for n in text.replace(" ", ",").split(",") if n.strip()]
    bad = [n for n in names if n not in SECTIONS]
    if bad:
        raise SystemExit(f"unknown section(s) {bad}; choose from {', '.join(SECTIONS)}")
    return names


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", help=f"comma-separated sections ({', '.join(SECTIONS)})")
    parser.add_argument("--quick", action="store_true", help="fewer, shorter repeats")
    parser.add_argument("--repeats", type=int, default=None,
                        help="interleaved repeats per ratio (default 7, quick 3)")
    parser.add_argument("--workers", type=int, default=None,
                        help="processes for the sweep and the video (default: nproc)")
    parser.add_argument("--video-full", action="store_true",
                        help="the video at 640 x 480, best of 2 (about 15 min); default "
                             "320 x 240, one repeat")
    parser.add_argument("--out", type=Path, default=HERE / "latest.json",
                        help="JSON results (default benchmarks/latest.json)")
    args = parser.parse_args(argv)
    only = parse_only(args.only)
    repeats = args.repeats or (3 if args.quick else 7)
    os.environ.setdefault("MUJOCO_GL", "egl")
    started = time.perf_counter()
    results: dict = {"machine": machine(), "quick": args.quick, "sections": only,
                     "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                     "git_commit": git_commit(), "versions": versions(), "errors": {}}
    workers = args.workers or results["machine"]["nproc"] or 1

    def log(text: str) -> None:
        print(text, flush=True)

    plan = {  # compile first: its subprocess should have the machine to itself
        "compile": lambda: compile_bench(args.quick, log),
        "analytic": lambda: analytic(args.quick, repeats, log),
        "mujoco": lambda: mujoco_loop(args.quick, repeats, log),
        "run": lambda: whole_run(args.quick, 1 if args.quick else 3, log),
        "sweep": lambda: sweep_bench(args.quick, workers, 1 if args.quick else 2, log),
        "video": lambda: video_section(args.video_full, workers, log),
    }
    for name in plan:
        if name not in only:
            continue
        log(f"[{name}] ...")
        start = time.perf_counter()
        try:
            results[name] = plan[name]()
        except Exception:  # noqa: BLE001  (reported, the other sections go on)
            traceback.print_exc()
            results["errors"][name] = traceback.format_exc()
        log(f"[{name}] {time.perf_counter() - start:.0f} s")
    results["summary"] = [g for name in plan if isinstance(results.get(name), dict)
                          for g in results[name].get("summary", [])]
    results["machine"]["load_average_at_end"] = list(os.getloadavg())
    results["total_s"] = time.perf_counter() - started
    report(results)
    args.out.write_text(json.dumps(finite(results), indent=2, sort_keys=True) + "\n")
    print(f"\nwrote {args.out}")
    return 1 if results["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
