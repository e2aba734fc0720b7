"""fuzzyctl's benchmarks (issue 6): what the closed loop costs, measured side by side.

    python benchmarks/bench.py            # the full run (a few minutes)
    python benchmarks/bench.py --quick    # a smoke run (about a minute): rough numbers

Sections (benchmarks/README.md says what each compares and why):

  (a) one closed-loop physics step with the paper's controller (compiled path, and the
      reference Python-callback path) against a bare ``mj_step``: cart-pole (Ex. 1, 25
      rules) and one-link arm with motor (Ex. 3, 25 + 125 rules);
  (b) a 20 s analytic rollout (fuzzyctl.simulate) against python-control's
      ``input_output_response`` of the same closed loop;
  (c) the fuzzy basis against scikit-fuzzy's and simpful's evaluation of the same 25 rules;
  (d) sweep throughput: N independent rollouts on one process against all cores;
  (e) a 20 s video (fuzzyctl.render) rendered in one process against all cores.

Every ratio is measured in one run, with the repeats of its two sides interleaved; (a)
takes the ratio of the best times (and shows the median of the per-repeat ratios), (b)
and (c) medians. The table goes to stdout, everything (with the machine and package
versions) to benchmarks/latest.json.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import contextlib
import dataclasses
import importlib.util
import io
import json
import multiprocessing
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import mujoco
import mujoco.rollout
import numpy as np

from fuzzyctl import fast
from fuzzyctl.experiment import ExperimentConfig, load_experiment
from fuzzyctl.fuzzy import FuzzyBasis
from fuzzyctl.io import write_json
from fuzzyctl.mujoco_plant import MujocoPlant
from fuzzyctl.mujoco_rollout import rollout_mujoco
from fuzzyctl.provenance import DEFAULT_PACKAGES, run_metadata
from fuzzyctl.simulate import measure, reference_order, simulate

HERE = Path(__file__).resolve().parent
PACKAGES = (*DEFAULT_PACKAGES, "numba", "llvmlite", "scipy", "control", "scikit-fuzzy",
            "simpful")
ROBOTS = (("cart-pole", "ex1_pendulum", 2.5), ("arm + motor", "ex3_arm_tracking", 3.0))


# ------------------------------------------------------------------ helpers


def timed(fn: Callable[[], object]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def median(values) -> float:
    return float(statistics.median(values))


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def machine() -> dict:
    return {
        "nproc": os.cpu_count(),
        "usable_cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
        else os.cpu_count(),
        "cpu_model": cpu_model(),
        "python": sys.version.split()[0],
        "load_average_at_start": list(os.getloadavg()),
    }


def us(seconds: float) -> str:
    return f"{seconds * 1e6:9.2f} us"


def table(title: str, header: list[str], rows: list[list[str]]) -> None:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    print(f"\n{title}")
    print("  " + "  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    for row in rows:
        print("  " + "  ".join(str(c).ljust(w) for c, w in zip(row, widths, strict=True)))


# ------------------------------------------------------------------ compile time


def compile_times(quick: bool) -> dict:
    """Cold compile (empty numba cache, in a subprocess) and warm load (cache filled)."""
    code = ("import json, time; t = time.perf_counter(); from fuzzyctl import fast; "
            "t1 = time.perf_counter(); s = fast.compile_all(); "
            "print(json.dumps({'import_s': t1 - t, 'compile_all_s': s}))")
    out: dict = {"in_process_compile_all_s": fast.compile_all()}
    if quick:
        out["note"] = "--quick: cold compile not measured"
        return out
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for key in ("cold", "warm"):
            done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                  text=True, check=True)
            out[key] = json.loads(done.stdout.strip().splitlines()[-1])
    return out


# ------------------------------------------------------------------ (a) closed loop


def closed_loop(quick: bool, repeats: int) -> list[dict]:
    return [closed_loop_one(robot, name, goal, quick, repeats) for robot, name, goal in ROBOTS]


def closed_loop_one(robot: str, name: str, goal: float, quick: bool, repeats: int) -> dict:
    cfg = load_experiment(name)
    law = cfg.build_controller("afbc")
    model = fast.fast_model(cfg)
    h = cfg.mujoco.timestep
    steps = 2_000 if quick else 5_000
    ref_steps = (100 if quick else 200) if h >= 0.01 else (200 if quick else 500)
    plant = MujocoPlant.from_config(cfg.mujoco, model)
    data = mujoco.MjData(plant.model)
    plant.set_state(data, np.asarray(cfg.x0, dtype=float))
    state = np.empty(mujoco.mj_stateSize(plant.model, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(plant.model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)

    def bare_c():
        mujoco.rollout.rollout(plant.model, data, state, nstep=steps)

    def bare_python():
        mujoco.mj_setState(plant.model, data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        for _ in range(steps):
            mujoco.mj_step(plant.model, data)

    def fast_run(duration):
        traj = fast.fast_rollout_mujoco(cfg, law, duration=duration, model=model)
        assert traj.success, traj.message

    def ref_run():
        traj = rollout_mujoco(cfg, law, duration=ref_steps * h, model=model)
        assert traj.success, traj.message

    bare_c()
    fast_run(h)
    samples: dict[str, list[float]] = {k: [] for k in (
        "bare_c", "bare_python", "fast", "fast_one_step", "reference")}
    for _ in range(repeats):
        samples["bare_c"].append(timed(bare_c) / steps)
        samples["fast"].append(timed(lambda: fast_run(steps * h)) / steps)
        samples["fast_one_step"].append(timed(lambda: fast_run(h)))
        samples["bare_python"].append(timed(bare_python) / steps)
        samples["reference"].append(timed(ref_run) / ref_steps)
    # the fixed cost of a call (MjData, set_state, noise draws, packing the law) spread
    # over the run's steps, removed for the marginal per-step cost
    marginal = [(f * steps - one) / (steps - 1) for f, one in
                zip(samples["fast"], samples["fast_one_step"], strict=True)]
    ratios = {
        # primary: the ratio of the best times (what each costs when nothing else runs on
        # its core); the median of per-repeat ratios beside it
        "fast_over_bare": min(marginal) / min(samples["bare_c"]),
        "fast_over_bare_median_of_pairs": median(
            m / b for m, b in zip(marginal, samples["bare_c"], strict=True)),
        "fast_with_setup_over_bare": min(samples["fast"]) / min(samples["bare_c"]),
        "reference_over_bare": min(samples["reference"]) / min(samples["bare_c"]),
        "bare_python_over_bare": min(samples["bare_python"]) / min(samples["bare_c"]),
    }
    ratios["reference_over_fast"] = ratios["reference_over_bare"] / ratios["fast_over_bare"]
    return {
        "robot": robot, "experiment": name, "timestep": h, "integrator":
        cfg.mujoco.integrator, "rules": [b.n_rules for b in law.bases if b is not None],
        "noise_variance": cfg.simulation.noise_variance,
        "input_disturbance": bool(cfg.mujoco.input_disturbance.amplitudes),
        "steps": steps, "reference_steps": ref_steps, "repeats": repeats,
        "seconds_per_step": {
            "bare_mj_step_c": min(samples["bare_c"]),
            "bare_mj_step_python_loop": min(samples["bare_python"]),
            "fast_marginal": min(marginal), "fast_with_setup": min(samples["fast"]),
            "fast_setup_per_call": min(samples["fast_one_step"]),
            "reference": min(samples["reference"]),
        },
        "seconds_per_step_median": {
            "bare_mj_step_c": median(samples["bare_c"]),
            "fast_marginal": median(marginal), "reference": median(samples["reference"]),
        },
        "ratios": ratios, "goal_fast_over_bare": goal,
        "goal_met": ratios["fast_over_bare"] <= goal,
    }


# ------------------------------------------------------------------ (b) analytic


def _no_noise(cfg: ExperimentConfig) -> ExperimentConfig:
    return dataclasses.replace(cfg, simulation=dataclasses.replace(
        cfg.simulation, noise_variance=0.0))


def analytic(quick: bool, repeats: int) -> list[dict]:
    names = ("ex1_pendulum",) if quick else ("ex1_pendulum", "ex3_arm_tracking")
    return [analytic_one(name, quick, repeats) for name in names]


def analytic_one(name: str, quick: bool, repeats: int) -> dict:
    import control

    cfg = _no_noise(load_experiment(name))  # a continuous solver cannot take sampled noise
    # Ex. 3 at its file's step 0.01 diverges in the analytic simulator (t = 3.4 s without
    # noise; 0.005 at 14 s): 0.002 is the largest step that completes 20 s
    step = 0.002 if name.startswith("ex3") else cfg.simulation.step
    settings = dataclasses.replace(cfg.simulation, duration=20.0, step=step)
    plant, law = cfg.build_plant(), cfg.build_controller("afbc")
    compiled = fast.CompiledAFBC(law)
    x0 = np.asarray(cfg.x0, dtype=float)
    a0 = law.initial_adaptive_state()
    n, order = plant.order, reference_order(law)

    def field(t, s, u, params):
        x, a = s[:n], s[n:]
        out = law(t, measure(x, 0.0), a, cfg.reference.derivatives(t, order))
        return np.concatenate([plant.dynamics(t, x, out.u), out.adaptive_rate])

    system = control.NonlinearIOSystem(field, None, inputs=0, states=n + a0.size,
                                       name="afbc_closed_loop")
    runs: dict[str, list[float]] = {"simulate": [], "simulate_compiled_law": [],
                                    "control_default": []}
    got: dict = {}
    for _ in range(repeats):
        runs["simulate"].append(timed(lambda: got.__setitem__("sim", simulate(
            plant, law, cfg.reference, x0, settings))))
        runs["simulate_compiled_law"].append(timed(lambda: got.__setitem__(
            "sim_fast", simulate(plant, compiled, cfg.reference, x0, settings))))
        runs["control_default"].append(timed(lambda: got.__setitem__(
            "ct", control.input_output_response(
                system, got["sim"].t, initial_state=np.concatenate([x0, a0])))))
    tight = {"rtol": 1e-9, "atol": 1e-11}
    if not quick:
        runs["control_tight"] = [timed(lambda: got.__setitem__(
            "ct_tight", control.input_output_response(
                system, got["sim"].t, initial_state=np.concatenate([x0, a0]),
                solve_ivp_kwargs=tight)))]
    sim = got["sim"]

    def gap(resp) -> dict:
        return {"max_abs_y": float(np.max(np.abs(resp.states[0] - sim.x[:, 0]))),
                "max_abs_x": [float(v) for v in np.max(np.abs(resp.states[:n].T - sim.x),
                                                       axis=0)],
                "max_abs_adaptive": float(np.max(np.abs(resp.states[n:].T - sim.adaptive))),
                "success": bool(resp.success)}

    agreement = {"control_default": gap(got["ct"]),
                 "simulate_compiled_law_bitwise": bool(all(
                     np.array_equal(getattr(got["sim_fast"], k), getattr(sim, k))
                     for k in ("x", "u", "adaptive")))}
    if "ct_tight" in got:
        agreement["control_tight"] = gap(got["ct_tight"])
    return {
        "experiment": name, "duration": 20.0, "step": settings.step, "mode": settings.mode,
        "rules": [b.n_rules for b in law.bases if b is not None], "repeats": repeats,
        "seconds": {k: median(v) for k, v in runs.items()},
        "ratios": {
            "control_default_over_simulate": median(
                c / s for c, s in zip(runs["control_default"], runs["simulate"], strict=True)),
            "simulate_over_simulate_compiled_law": median(
                s / f for s, f in zip(runs["simulate"], runs["simulate_compiled_law"],
                                      strict=True)),
            **({"control_tight_over_simulate": runs["control_tight"][0]
                / median(runs["simulate"])} if "control_tight" in runs else {}),
        },
        "control_solver": {"default": "solve_ivp RK45, rtol 1e-3, atol 1e-6",
                           "tight": f"solve_ivp RK45, rtol {tight['rtol']}, "
                                    f"atol {tight['atol']}"},
        "agreement": agreement,
    }


# ------------------------------------------------------------------ (c) fuzzy basis


def simpful_system(simpful, basis, centres, sigmas, half, theta):
    """A simpful Sugeno system of the same rules: Gaussian sets, product AND, constant
    consequents theta_l, so its output is sum_l xi_l theta_l."""
    fs = simpful.FuzzySystem(show_banner=False, operators=["AND_PRODUCT"], verbose=False)
    for j, name in enumerate(("x1", "x2")):
        sets = [simpful.FuzzySet(function=simpful.Gaussian_MF(float(c), float(s)),
                                 term=f"m{k}")
                for k, (c, s) in enumerate(zip(centres[j], sigmas[j], strict=True))]
        fs.add_linguistic_variable(name, simpful.LinguisticVariable(
            sets, universe_of_discourse=[-10 * half[j], 10 * half[j]]))
    rules = []
    for rule, (k0, k1) in enumerate(basis.rule_index):
        fs.set_crisp_output_value(f"f{rule}", float(theta[rule]))
        rules.append(f"IF (x1 IS m{k0}) AND (x2 IS m{k1}) THEN (y IS f{rule})")
    fs.add_rules(rules)
    return fs


def basis_bench(quick: bool, repeats: int) -> dict:
    import simpful
    import skfuzzy

    cfg = load_experiment("ex1_pendulum")
    inputs = cfg.afbc.steps[1].memberships
    basis = FuzzyBasis(inputs)
    rng = np.random.default_rng(0)
    half = np.array([max(m.centres) for m in inputs])
    batch = 1_000 if quick else 10_000
    states = rng.uniform(-1.0, 1.0, size=(batch, 2)) * half
    theta = rng.normal(size=basis.n_rules)
    centres = [np.asarray(m.centres) for m in inputs]
    sigmas = [np.asarray(m.widths) for m in inputs]

    def skf_one(x):
        grades = [skfuzzy.membership.gaussmf(x[j], centres[j], sigmas[j]) for j in range(2)]
        w = np.multiply.outer(grades[0], grades[1]).ravel()
        return w / w.sum()

    def skf_batch(xs):
        g0 = skfuzzy.membership.gaussmf(xs[:, :1], centres[0], sigmas[0])
        g1 = skfuzzy.membership.gaussmf(xs[:, 1:], centres[1], sigmas[1])
        w = (g0[:, :, None] * g1[:, None, :]).reshape(len(xs), -1)
        return w / w.sum(axis=1, keepdims=True)

    quiet = contextlib.redirect_stdout(io.StringIO())  # simpful prints what it detects
    with quiet:
        fs = simpful_system(simpful, basis, centres, sigmas, half, theta)

    def simpful_one(x):
        fs.set_variable("x1", float(x[0]))
        fs.set_variable("x2", float(x[1]))
        with contextlib.redirect_stdout(io.StringIO()):
            return fs.Sugeno_inference(["y"])["y"]

    singles = 100 if quick else 500
    simpful_count = 50 if quick else 300
    one = states[:singles]
    compiled_basis = fast.CompiledBasis(basis)
    compiled_basis(one[:1])
    single: dict[str, list[float]] = {k: [] for k in (
        "fuzzyctl_numpy", "fuzzyctl_compiled", "skfuzzy", "simpful")}
    batched: dict[str, list[float]] = {k: [] for k in (
        "fuzzyctl_numpy", "fuzzyctl_compiled", "skfuzzy")}
    for _ in range(repeats):
        single["fuzzyctl_numpy"].append(timed(lambda: [basis(x) for x in one]) / singles)
        single["fuzzyctl_compiled"].append(
            timed(lambda: [compiled_basis(x) for x in one]) / singles)
        single["skfuzzy"].append(timed(lambda: [skf_one(x) for x in one]) / singles)
        single["simpful"].append(
            timed(lambda: [simpful_one(x) for x in states[:simpful_count]]) / simpful_count)
        batched["fuzzyctl_numpy"].append(timed(lambda: basis(states)) / batch)
        batched["fuzzyctl_compiled"].append(timed(lambda: compiled_basis(states)) / batch)
        batched["skfuzzy"].append(timed(lambda: skf_batch(states)) / batch)
    ours = basis(states)
    compiled = compiled_basis(states)
    sk = skf_batch(states)
    sk_one = np.array([skf_one(x) for x in one])
    simp = np.array([simpful_one(x) for x in states[:simpful_count]])
    single_s = {k: median(v) for k, v in single.items()}
    batched_s = {k: median(v) for k, v in batched.items()}
    return {
        "rules": basis.n_rules, "memberships": "5 Gaussians on +-pi/6 per input (Ex. 1)",
        "batch": batch, "repeats": repeats, "seconds_per_state_single_call": single_s,
        "seconds_per_state_batched": batched_s,
        "ratios_single_call_over_fuzzyctl_numpy": {
            k: v / single_s["fuzzyctl_numpy"] for k, v in single_s.items()},
        "ratios_batched_over_fuzzyctl_numpy": {
            k: v / batched_s["fuzzyctl_numpy"] for k, v in batched_s.items()},
        "agreement": {
            "compiled_vs_fuzzyctl_numpy_max_abs_xi": float(np.max(np.abs(compiled - ours))),
            "skfuzzy_vs_fuzzyctl_max_abs_xi": float(np.max(np.abs(sk - ours))),
            "skfuzzy_single_vs_fuzzyctl_max_abs_xi": float(np.max(np.abs(sk_one - ours[
                :singles]))),
            "simpful_sugeno_vs_xi_theta_max_abs": float(np.max(np.abs(
                simp - ours[:simpful_count] @ theta))),
        },
    }


# ------------------------------------------------------------------ (d) sweep


_WORKER: dict = {}


def _init_worker(name: str, duration: float) -> None:
    cfg = load_experiment(name)
    _WORKER.update(cfg=cfg, law=cfg.build_controller("afbc"), model=fast.fast_model(cfg),
                   duration=duration)
    fast.compile_all()


def _run_seed(seed: int) -> float:
    w = _WORKER
    traj = fast.fast_rollout_mujoco(w["cfg"], w["law"], duration=w["duration"], seed=seed,
                                    model=w["model"])
    return float(np.sum(np.abs(traj.error)))


def sweep(quick: bool, workers: int) -> dict:
    out = {"fast_pool": fast_pool(quick, workers)}
    if importlib.util.find_spec("fuzzyctl.sweep") is not None:
        out["fuzzyctl_sweep"] = sweep_engine(quick, workers)
    return out


def fast_pool(quick: bool, workers: int) -> dict:
    """The compiled rollout over seeds: one process, then a warm pool of ``workers``."""
    name, duration = "ex3_arm_tracking", (5.0 if quick else 10.0)
    count = (2 if quick else 8) * workers
    seeds = list(range(count))
    _init_worker(name, duration)
    serial_start = time.perf_counter()
    serial = [_run_seed(s) for s in seeds]
    serial_s = time.perf_counter() - serial_start
    context = multiprocessing.get_context("spawn")
    start = time.perf_counter()
    with concurrent.futures.ProcessPoolExecutor(
            max_workers=workers, mp_context=context, initializer=_init_worker,
            initargs=(name, duration)) as pool:
        list(pool.map(_run_seed, range(workers)))  # start and warm every worker
        warm = time.perf_counter()
        parallel = list(pool.map(_run_seed, seeds))
        parallel_s = time.perf_counter() - warm
    steps = int(round(duration / load_experiment(name).mujoco.timestep)) * count
    return {
        "what": "fuzzyctl.fast.fast_rollout_mujoco over noise seeds (AFBC, motor, noise on)",
        "engine": "concurrent.futures.ProcessPoolExecutor (spawn), warmed before timing "
                  "(fuzzyctl.sweep runs the reference paths only)",
        "experiment": name, "rollouts": count, "duration_each": duration,
        "physics_steps_total": steps, "workers": workers,
        "serial_s": serial_s, "parallel_s": parallel_s, "pool_startup_s": warm - start,
        "rollouts_per_s": {"one_process": count / serial_s, "all_cores": count / parallel_s},
        "steps_per_s": {"one_process": steps / serial_s, "all_cores": steps / parallel_s},
        "speedup": serial_s / parallel_s, "efficiency": serial_s / parallel_s / workers,
        "same_results": serial == parallel,
    }


def sweep_engine(quick: bool, workers: int) -> dict:
    """fuzzyctl.sweep (the lead's engine) on a gain grid: in this process, then a pool.

    Its runs use the reference paths (here MuJoCo with the Python callback), and each
    ``run_sweep`` starts its own pool and writes its table and plots: all counted."""
    from fuzzyctl.sweep import load_sweep, run_sweep

    duration = 3.0 if quick else 10.0
    count = (2 if quick else 6) * workers
    spec = {"experiment": "ex1_pendulum", "name": "bench", "backend": "mujoco",
            "overrides": [f"simulation.duration={duration}"],
            "grid": {"afbc.steps.1.k": [float(k) for k in np.linspace(3.0, 6.0, count)]}}
    sweep_ = load_sweep(spec)
    seconds, rows = {}, {}
    for label, n in (("one_process", 0), ("all_cores", workers)):
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            result = run_sweep(sweep_, out, workers=n, progress=False)
            seconds[label] = time.perf_counter() - start
            rows[label] = [{k: v for k, v in r.items() if k != "wall_time_s"}
                           for r in result.rows]
            if result.counts.get("ok") != count:
                raise RuntimeError(f"sweep runs not all ok: {result.counts}")
    steps = int(round(duration / load_experiment("ex1_pendulum").mujoco.timestep)) * count
    return {
        "what": "fuzzyctl.sweep.run_sweep: ex1_pendulum on MuJoCo (reference path), grid "
                f"afbc.steps.1.k x {count}", "runs": count, "duration_each": duration,
        "physics_steps_total": steps, "workers": workers, "serial_s": seconds["one_process"],
        "parallel_s": seconds["all_cores"],
        "runs_per_s": {k: count / v for k, v in seconds.items()},
        "speedup": seconds["one_process"] / seconds["all_cores"],
        "efficiency": seconds["one_process"] / seconds["all_cores"] / workers,
        "same_results": rows["one_process"] == rows["all_cores"],
        "note": "workers=0 runs in this process; the pool's start (spawn) and the table "
                "and plots are inside the times",
    }


# ------------------------------------------------------------------ report


def report(results: dict) -> None:
    m = results["machine"]
    print(f"fuzzyctl benchmarks: {m['nproc']} CPUs ({m['cpu_model']}), Python {m['python']}, "
          f"load average {m['load_average_at_start'][0]:.2f} at start, "
          f"{m['load_average_at_end'][0]:.2f} at end")
    c = results.get("compile")
    if c:
        cold = c.get("cold", {}).get("compile_all_s")
        warm = c.get("warm", {}).get("compile_all_s")
        parts = ([f"{cold:.1f} s cold (empty cache)"] if cold else []) + (
            [f"{warm:.2f} s from the cache"] if warm else [])
        parts.append(f"{c['in_process_compile_all_s']:.2f} s in this process")
        print("numba compile_all: " + ", ".join(parts))
    if "closed_loop" in results:
        rows = []
        for r in results["closed_loop"]:
            s, q = r["seconds_per_step"], r["ratios"]
            rows.append([r["robot"], "+".join(map(str, r["rules"])), us(s["bare_mj_step_c"]),
                         us(s["fast_marginal"]), f"{q['fast_over_bare']:.2f}x",
                         f"{q['fast_over_bare_median_of_pairs']:.2f}x",
                         f"<= {r['goal_fast_over_bare']}x {'met' if r['goal_met'] else 'MISSED'}",
                         f"{q['fast_with_setup_over_bare']:.2f}x", us(s["reference"]),
                         f"{q['reference_over_bare']:.1f}x", f"{q['reference_over_fast']:.1f}x"])
        table("(a) closed-loop physics step vs bare mj_step (C, mujoco.rollout): best of "
              f"{results['closed_loop'][0]['repeats']} interleaved repeats (and the median "
              "of the per-repeat ratios)",
              ["robot", "rules", "bare mj_step", "fast step", "fast/bare", "(median)", "goal",
               "w/ setup", "reference step", "ref/bare", "ref/fast"], rows)
    if "analytic" in results:
        rows = []
        for r in results["analytic"]:
            s, q, a = r["seconds"], r["ratios"], r["agreement"]
            rows.append([r["experiment"], f"{r['step']}", f"{s['simulate']:.2f} s",
                         f"{s['simulate_compiled_law']:.2f} s", f"{s['control_default']:.2f} s",
                         f"{q['control_default_over_simulate']:.2f}x",
                         f"{a['control_default']['max_abs_y']:.1e}",
                         f"{s['control_tight']:.2f} s" if "control_tight" in s else "-",
                         f"{a['control_tight']['max_abs_y']:.1e}" if "control_tight" in a
                         else "-"])
        table("(b) 20 s analytic rollout (simulate: fixed-step RK4, law at every stage) vs "
              "python-control input_output_response (solve_ivp RK45), same time grid",
              ["experiment", "h", "simulate", "w/ compiled law", "control (default tol)",
               "control/simulate", "max |dy|", "control (rtol 1e-9)", "max |dy|"], rows)
    if "basis" in results:
        b = results["basis"]
        s1, sb = b["seconds_per_state_single_call"], b["seconds_per_state_batched"]
        rows = [[k, us(s1[k]), f"{b['ratios_single_call_over_fuzzyctl_numpy'][k]:.2f}x",
                 us(sb[k]) if k in sb else "-",
                 f"{b['ratios_batched_over_fuzzyctl_numpy'][k]:.2f}x" if k in sb else "-"]
                for k in s1]
        table(f"(c) fuzzy basis, {b['rules']} rules: time per state (one call per state, and "
              f"a batch of {b['batch']})",
              ["implementation", "single call", "vs numpy", "batched", "vs numpy"], rows)
        print("  agreement: " + ", ".join(f"{k} {v:.1e}" for k, v in b["agreement"].items()))
    if "sweep" in results:
        f = results["sweep"]["fast_pool"]
        rows = [["fast path, 1 process", f"{f['rollouts']} x {f['duration_each']} s",
                 f"{f['serial_s']:.2f} s", f"{f['rollouts_per_s']['one_process']:.1f}",
                 f"{f['steps_per_s']['one_process']:.0f}", "", ""],
                [f"fast path, {f['workers']} processes", "", f"{f['parallel_s']:.2f} s",
                 f"{f['rollouts_per_s']['all_cores']:.1f}",
                 f"{f['steps_per_s']['all_cores']:.0f}", f"{f['speedup']:.2f}x",
                 f"{f['efficiency']:.0%}"]]
        e = results["sweep"].get("fuzzyctl_sweep")
        if e:
            rows += [["fuzzyctl.sweep, workers=0", f"{e['runs']} x {e['duration_each']} s",
                      f"{e['serial_s']:.2f} s", f"{e['runs_per_s']['one_process']:.2f}",
                      f"{e['physics_steps_total'] / e['serial_s']:.0f}", "", ""],
                     [f"fuzzyctl.sweep, workers={e['workers']}", "", f"{e['parallel_s']:.2f} s",
                      f"{e['runs_per_s']['all_cores']:.2f}",
                      f"{e['physics_steps_total'] / e['parallel_s']:.0f}",
                      f"{e['speedup']:.2f}x", f"{e['efficiency']:.0%}"]]
        table("(d) sweep throughput: one process vs all cores",
              ["engine", "runs", "wall time", "runs/s", "physics steps/s", "speedup",
               "efficiency"], rows)
        print(f"  fast path: {f['experiment']} over noise seeds, warm pool (start "
              f"{f['pool_startup_s']:.1f} s not counted), same results: {f['same_results']}")
        if e:
            print(f"  fuzzyctl.sweep: {e['what']}; pool start, table and plots counted; "
                  f"same results: {e['same_results']}")
    if "video" in results:
        report_video(results["video"])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Results: a table on stdout and a JSON file (default benchmarks/latest.json).",
    )
    parser.add_argument("--quick", action="store_true",
                        help="shorter runs, fewer repeats, no cold compile: a smoke run")
    parser.add_argument("--repeats", type=int, default=None,
                        help="interleaved repeats of (a) (default 9, quick 2); (b) runs 3, "
                             "(c) at most 5")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="processes for the sweep (default: every CPU)")
    parser.add_argument("--only", nargs="+", choices=("compile", "a", "b", "c", "d", "e"),
                        help="run only these sections")
    parser.add_argument("--out", type=Path, default=HERE / "latest.json",
                        help="where to write the JSON results")
    args = parser.parse_args(argv)
    repeats = args.repeats or (2 if args.quick else 9)
    only = set(args.only or ("compile", "a", "b", "c", "d", "e"))
    results: dict = {"machine": machine(), "quick": args.quick}
    if "compile" in only:
        results["compile"] = compile_times(args.quick)
    else:
        fast.compile_all()
    if "a" in only:
        results["closed_loop"] = closed_loop(args.quick, repeats)
    if "b" in only:
        results["analytic"] = analytic(args.quick, 1 if args.quick else 3)
    if "c" in only:
        results["basis"] = basis_bench(args.quick, min(repeats, 5))
    if "d" in only:
        results["sweep"] = sweep(args.quick, args.workers)
    if "e" in only:
        results["video"] = bench_video(args.quick, args.workers)
    results["machine"]["load_average_at_end"] = list(os.getloadavg())
    results["metadata"] = run_metadata(packages=PACKAGES)
    report(results)
    write_json(args.out, results)
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())


# ------------------------------------------------------------------ (e) video

# Run in a fresh interpreter (``python -c``): MUJOCO_GL=egl before mujoco loads, and the
# render workers ('spawn') then re-import no benchmark script.
_VIDEO_CHILD = r"""
import json, os, sys, tempfile, time
from pathlib import Path
os.environ.setdefault("MUJOCO_GL", "egl")
import numpy as np
from fuzzyctl.render import render_video
p = json.loads(sys.argv[1])
try:  # a real 20 s cart-pole run (Ex. 1 on MuJoCo)
    from fuzzyctl.experiment import load_experiment
    from fuzzyctl.mujoco_plant import configured_model
    from fuzzyctl.runner import rollout
    cfg = load_experiment("ex1_pendulum")
    traj = rollout(cfg, backend="mujoco")  # the default engine
    model, joint, source = configured_model(cfg.mujoco), cfg.mujoco.joint, "ex1_pendulum"
except Exception as error:  # the API moved: a synthetic swing of the same length
    from fuzzyctl.models import load_model
    from fuzzyctl.trajectory import Trajectory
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
    """A 20 s video (fuzzyctl.render.render_video, default look) rendered in one process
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
        "what": "fuzzyctl.render.render_video of a cart-pole run (ghost, overlay, plot), "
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
