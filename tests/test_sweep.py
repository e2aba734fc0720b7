"""Sweeps: spec validation, deterministic expansion, the table, failures, resuming after a
kill, a dying worker, and the Dask path giving the process pool's table."""

import contextlib
import csv
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import warnings

import pytest

from fuzzyctl.cli import main as cli_main
from fuzzyctl.config.toml import parse_override
from fuzzyctl.errors import ConfigError
from fuzzyctl.sweep.execute import _CallbackGuard, _run_pool, _run_warnings, execute, execute_run
from fuzzyctl.sweep.run import run_sweep
from fuzzyctl.sweep.spec import load_sweep, sweeps_dir, toml_value

SEED_AXIS = {"keys": ["simulation.seed", "iafc.seed"], "values": [0, 1]}


def small_spec(**changes) -> dict:
    """2 x 2 gains x 2 noise seeds of Ex. 1, AFBC, 4 s (long enough to judge): 8 runs."""
    spec = {
        "name": "small", "experiment": "ex1_pendulum", "backend": "analytic",
        "controllers": ["afbc"], "transient": 0.5,
        "overrides": ["simulation.duration=4.0", "simulation.noise_variance=1e-8"],
        "grid": {"afbc.steps.1.k": [3.0, 5.0], "afbc.steps.1.rate_theta": [4.0, 8.0],
                 "seed": dict(SEED_AXIS)},
    }
    spec.update(changes)
    return spec


def read_table(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def records(out):
    return {p.stem: p for p in (out / "runs").glob("*.json")}


@pytest.fixture(scope="module")
def pool_sweep(tmp_path_factory):
    """The small sweep on a 2-process pool (shared by the table, thread and Dask tests)."""
    out = tmp_path_factory.mktemp("pool")
    sweep = load_sweep(small_spec())
    result = run_sweep(sweep, out, workers=2, progress=False, argv=["test"], pool="processes")
    return sweep, out, result


def strip_times(rows):
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]


# ---------------------------------------------------------------- spec and expansion


@pytest.mark.parametrize(("change", "message"), [
    ({"contollers": ["afbc"]}, r"unknown key contollers; allowed keys here: .*controllers"),
    ({"grid": {"afbc.steps.1.kk": [1.0]}},
     r"grid\.afbc\.steps\.1\.kk: unknown config key afbc\.steps\.1\.kk .*allowed keys "
     r"here: .*rate_theta"),
    ({"grid": {"afbc": {"steps": {"1": {"kk": [1.0]}}}}},  # TOML dotted keys, unquoted
     r"unknown config key afbc\.steps\.1\.kk"),
    ({"grid": {"plant_params.mass": [1.0]}},
     r"unknown config key plant_params\.mass .*pole_mass"),
    ({"grid": {"afbc.steps.5.k": [1.0]}}, r"afbc\.steps\.5: index 5 outside 0\.\.1"),
    ({"grid": {"simulation.step.x": [1.0]}}, r"simulation\.step is a single value"),
    ({"grid": {"controller": ["iafc"]}}, r"reserved .*controllers = \[\.\.\.\]"),
    ({"grid": {"afbc.steps.1.k": []}}, r"grid\.afbc\.steps\.1\.k has no values"),
    ({"heatmap": ["afbc.steps.1.k", "nope"]}, r"heatmap: 'nope' is not a grid axis"),
    ({"controllers": ["afbc", "pid"]}, r"unknown controller 'pid'"),
    ({"pool": "fibers"}, r"pool must be one of \['threads', 'processes'\], got 'fibers'"),
    ({"experiment": "ex2_tracking", "controllers": ["iafc"], "grid": {}},
     r"experiment 'ex2_tracking' has no \[iafc\] table"),
    ({"random": {"seed": 1, "plant_params.pole_mass": {"low": 0.1, "high": 1.0}}},
     r"missing required key random\.n"),
    ({"random": {"n": 2, "plant_params.pole_mass": {"low": 0.1}}},
     r"random\.plant_params\.pole_mass needs low and high"),
    ({"random": {"n": 2, "plant_params.pole_mass": {"lo": 0.1, "high": 1.0}}},
     r"unknown key random\.plant_params\.pole_mass\.lo"),
    ({"overrides": ["simulation.stepp=0.1"]}, r"unknown key simulation\.stepp"),
])
def test_spec_errors_name_the_bad_key(change, message):
    with pytest.raises(ConfigError, match=message):
        load_sweep(small_spec(**change))


def test_expansion_is_deterministic_and_ids_follow_the_overrides():
    spec = small_spec(controllers=["afbc", "iafc"], random={
        "n": 3, "seed": 7, "plant_params.pole_mass": {"low": 0.05, "high": 0.5},
        "simulation.mode": {"choices": ["rk4", "zoh"]},
        "afbc.steps.1.gamma": {"low": 0.1, "high": 10.0, "log": True}})
    a, b = load_sweep(spec), load_sweep(spec)
    assert [(r.id, r.overrides) for r in a.runs] == [(r.id, r.overrides) for r in b.runs]
    afbc = [r for r in a.runs if r.controller == "afbc"]
    iafc = [r for r in a.runs if r.controller == "iafc"]
    assert len(afbc) == 2 * 2 * 2 * 3
    # the AFBC axes do not apply to IAFC runs: seeds x samples only, duplicates collapsed
    assert len(iafc) == 2 * 3 and all("afbc.steps.1.k" not in r.axes for r in iafc)
    assert not any(o.startswith("afbc.") for r in iafc for o in r.overrides)
    assert len({r.id for r in a.runs}) == len(a.runs)
    masses = {r.axes["plant_params.pole_mass"] for r in a.runs}
    assert len(masses) == 3 and all(0.05 <= m <= 0.5 for m in masses)
    assert {r.axes["simulation.mode"] for r in a.runs} <= {"rk4", "zoh"}
    first = a.runs[0]
    assert first.overrides[:2] == ("simulation.duration=4.0", "simulation.noise_variance=1e-8")
    assert "afbc.steps.1.k=3.0" in first.overrides and "simulation.seed=0" in first.overrides
    moved = load_sweep(small_spec(overrides=["simulation.duration=2.0"]))
    assert not {r.id for r in moved.runs} & {r.id for r in a.runs}


@pytest.mark.parametrize("value", [3, 2.5, 1e-05, True, "rk4", [0.1, 0.0], [[1, 2], [3]],
                                   {"half_range": 0.5}, float("inf")])
def test_axis_values_survive_as_override_strings(value):
    assert parse_override(f"k={toml_value(value)}")[1] == value


def test_shipped_sweeps_load():
    names = sorted(p.stem for p in sweeps_dir().glob("*.toml"))
    assert {"ex1_gains", "ex1_pole_mass"} <= set(names)
    for name in names:
        sweep = load_sweep(name)
        assert sweep.runs and sweep.spec.heatmap_axes is not None


# -------------------------------------------------------------------------- running


def test_sweep_writes_one_row_per_run_with_the_axis_values(pool_sweep):
    sweep, out, result = pool_sweep
    rows = read_table(out / "sweep.csv")
    assert len(rows) == 8 == len(records(out))
    assert [r["id"] for r in rows] == [run.id for run in sweep.runs]
    assert {(r["afbc.steps.1.k"], r["afbc.steps.1.rate_theta"], r["seed"]) for r in rows} == {
        (k, g, s) for k in ("3.0", "5.0") for g in ("4.0", "8.0") for s in ("0", "1")}
    assert all(r["status"] == "ok" and r["controller"] == "afbc" for r in rows)
    assert all(0 < float(r["iae"]) < 1 and float(r["t_end"]) == 4.0 for r in rows)
    assert all(float(r["max_error_after_transient"]) > 0 for r in rows)
    # the seed is the noise seed: same gains, other seed -> another IAE
    by_seed = {(r["afbc.steps.1.k"], r["afbc.steps.1.rate_theta"], r["seed"]): r["iae"]
               for r in rows}
    assert by_seed[("3.0", "4.0", "0")] != by_seed[("3.0", "4.0", "1")]
    assert result.counts == {"ok": 8, "untracked": 0, "diverged": 0, "failed": 0,
                             "pending": 0}
    for name in ("iae_boxplot.png", "heatmap.png", "manifest.json"):
        assert (out / name).stat().st_size > 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["executor"]["kind"] == "process-pool" and manifest["runs"] == 8
    assert manifest["heatmap"] == ["afbc.steps.1.k", "afbc.steps.1.rate_theta"]
    assert "packages" in manifest["metadata"]


def test_a_run_that_raises_is_recorded_and_the_others_complete(tmp_path):
    sweep = load_sweep(small_spec(overrides=["simulation.duration=4.0"], grid={
        "afbc.steps.1.k": [-1.0, 4.0]}))
    result = run_sweep(sweep, tmp_path, workers=2, progress=False)
    bad, good = read_table(tmp_path / "sweep.csv")
    assert bad["status"] == "failed" and bad["iae"] == ""
    assert "ConfigError" in bad["error"] and "k must be finite and > 0, got -1.0" in bad["error"]
    assert good["status"] == "ok" and float(good["iae"]) > 0
    record = json.loads((tmp_path / "runs" / f"{bad['id']}.json").read_text())
    assert "Traceback" in record["traceback"]
    assert result.counts["failed"] == 1
    # a rerun keeps the failed record unless asked to retry it
    assert run_sweep(sweep, tmp_path, workers=0, progress=False).executed == 0
    again = run_sweep(sweep, tmp_path, workers=0, progress=False, retry_failed=True)
    assert again.executed == 1 and again.counts["failed"] == 1


def test_a_diverging_run_is_recorded_with_its_message(tmp_path):
    # IAFC seed 1 of Ex. 1 loses the pole (the paper's point about IAFC, Figs. 3-4)
    # IAFC is judged from its own derived transient (4 s: s^2 + 2 s + 1), so 8 s
    spec = small_spec(controllers=["iafc"], grid={"iafc.seed": [0, 1]},
                      overrides=["simulation.duration=8.0"])
    del spec["transient"]
    sweep = load_sweep(spec)
    run_sweep(sweep, tmp_path, workers=0, progress=False)
    ok, diverged = read_table(tmp_path / "sweep.csv")
    assert ok["status"] == "ok"
    assert diverged["status"] == "diverged" and "pole_angle" in diverged["error"]
    assert float(diverged["t_end"]) < 1.0 and float(diverged["iae"]) > 0
    assert (tmp_path / "heatmap.png").exists() is False  # one grid axis, one controller


def test_limit_then_rerun_completes_without_redoing(tmp_path):
    sweep = load_sweep(small_spec(grid={"afbc.steps.1.k": [3.0, 4.0, 5.0, 6.0]},
                                  overrides=["simulation.duration=4.0"]))
    first = run_sweep(sweep, tmp_path, workers=0, limit=3, progress=False)
    assert first.executed == 3 and first.counts["pending"] == 1
    assert [r["status"] for r in read_table(tmp_path / "sweep.csv")] == ["ok"] * 3 + ["pending"]
    second = run_sweep(sweep, tmp_path, workers=0, progress=False)
    assert (second.executed, second.skipped, second.counts["ok"]) == (1, 3, 4)


def test_killed_sweep_resumes_without_redoing_finished_runs(tmp_path):
    spec_file = tmp_path / "kill.toml"
    spec_file.write_text(
        'experiment = "ex1_pendulum"\ncontrollers = ["afbc"]\nengine = "callback"\n'
        'overrides = ["simulation.duration=60.0"]\n'  # ~0.3 s a run: time to kill it
        '[grid]\n"afbc.steps.1.k" = [2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "fuzzyctl", "sweep", str(spec_file),
                             "--out", str(out), "--workers", "1"],
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while len(records(out)) < 2:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "no records appeared"
            time.sleep(0.02)
    finally:
        with contextlib.suppress(ProcessLookupError):  # it may have died on its own
            os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its worker: a hard kill
        proc.wait()
    before = {name: (p.stat().st_mtime_ns, p.read_bytes()) for name, p in
              records(out).items()}
    assert 2 <= len(before) < 8, "the sweep finished before it could be killed"
    assert not (out / "sweep.csv").exists()
    assert cli_main(["sweep", str(spec_file), "--out", str(out), "--workers", "2"]) == 0
    after = records(out)
    assert len(after) == 8 and len(read_table(out / "sweep.csv")) == 8
    for name, (mtime, content) in before.items():
        assert (after[name].stat().st_mtime_ns, after[name].read_bytes()) == (mtime, content)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["executed_now"] == 8 - len(before)


def _dies_on_crash(payload):
    """A stand-in run function: ``crash`` kills its worker process outright."""
    if payload["id"] == "crash":
        os._exit(3)
    time.sleep(0.1)
    return {"id": payload["id"], "status": "ok"}


def test_a_run_that_kills_its_worker_is_found_and_the_rest_complete(tmp_path):
    payloads = [{"id": name, "controller": "afbc", "backend": "analytic", "overrides": []}
                for name in ("a", "b", "crash", "c", "d")]
    seen = []
    executor = _run_pool(payloads, seen.append, 2, tmp_path, fn=_dies_on_crash)
    by_id = {r["id"]: r for r in seen}
    assert len(seen) == 5 and set(by_id) == {"a", "b", "crash", "c", "d"}
    assert by_id["crash"]["status"] == "failed"
    assert "worker process died" in by_id["crash"]["error"]
    assert all(by_id[k]["status"] == "ok" for k in "abcd")
    assert executor["pool_breaks"] >= 1


def test_mujoco_runs_in_worker_processes_match_this_process(tmp_path):
    sweep = load_sweep(small_spec(backend="mujoco", overrides=["simulation.duration=4.0"],
                                  grid={"mujoco.timestep": [0.01, 0.005]}, pool="processes"))
    run_sweep(sweep, tmp_path, workers=2, progress=False)  # the pool the file names
    rows = read_table(tmp_path / "sweep.csv")
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert json.loads((tmp_path / "manifest.json").read_text())["executor"]["kind"] == (
        "process-pool")
    run = sweep.runs[1]
    here = execute_run({"id": run.id, "experiment_data": sweep.experiment_data,
                        "backend": "mujoco", "controller": "afbc",
                        "overrides": list(run.overrides), "transient": 0.5})
    assert repr(here["metrics"]["iae"]) == rows[1]["iae"]


def test_dask_cluster_gives_the_process_pool_table(pool_sweep, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    sweep, pool_out, _ = pool_sweep
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        result = run_sweep(sweep, tmp_path, scheduler=cluster.scheduler_address,
                           progress=False)
    assert result.counts["ok"] == 8

    assert strip_times(read_table(tmp_path / "sweep.csv")) == strip_times(
        read_table(pool_out / "sweep.csv"))
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["executor"]["kind"] == "dask" and len(manifest["executor"]["workers"]) == 2
    assert manifest["metadata"]["packages"]["distributed"]
    assert not math.isnan(float(read_table(tmp_path / "sweep.csv")[0]["iae"]))


# ------------------------------------------------------------------------ threads


def test_threads_give_the_process_pool_table(pool_sweep, tmp_path):
    sweep, pool_out, _ = pool_sweep
    result = run_sweep(sweep, tmp_path, workers=2, progress=False)  # the default pool
    assert result.counts["ok"] == 8
    assert strip_times(read_table(tmp_path / "sweep.csv")) == strip_times(
        read_table(pool_out / "sweep.csv"))
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["executor"] == {"kind": "thread-pool", "workers": 2}


@pytest.mark.parametrize("engine", ["compiled", "callback"])
def test_mujoco_runs_on_threads_match_one_at_a_time_whatever_their_callback(tmp_path, engine):
    # with and without Ex. 1's input disturbance: the compiled engine installs its staged
    # callback for the runs with one; the callback engine installs one for every run
    spec = small_spec(backend="mujoco", engine=engine, overrides=[
        "simulation.duration=4.0", "simulation.noise_variance=1e-8"], grid={
        "mujoco.input_disturbance": [{"amplitudes": [], "frequencies": []},
                                     {"amplitudes": [0.01], "frequencies": [5.0]}],
        "seed": dict(SEED_AXIS)})
    sweep = load_sweep(spec)
    threaded = run_sweep(sweep, tmp_path / "threads", workers=2, progress=False)
    alone = run_sweep(sweep, tmp_path / "inline", workers=0, progress=False)
    assert threaded.counts["ok"] == 4, [r["error"] for r in threaded.rows]
    assert strip_times(threaded.rows) == strip_times(alone.rows)
    iae = {(r["mujoco.input_disturbance"]["amplitudes"] == [], r["seed"]): r["iae"]
           for r in threaded.rows}
    assert len(set(iae.values())) == 4  # every run its own numbers


def _raises_on_b(payload):
    """A stand-in run function with a bug for run ``b`` (outside any run's own try)."""
    if payload["id"] == "b":
        raise ZeroDivisionError("a bug")
    return {"id": payload["id"], "status": "ok"}


def test_a_run_function_that_raises_on_a_thread_is_recorded_and_the_rest_complete():
    payloads = [{"id": name, "controller": "afbc", "backend": "analytic", "overrides": []}
                for name in "abc"]
    seen = []
    executor = execute(payloads, seen.append, workers=2, fn=_raises_on_b)
    by_id = {r["id"]: r for r in seen}
    assert executor == {"kind": "thread-pool", "workers": 2} and set(by_id) == set("abc")
    assert by_id["b"]["status"] == "failed" and by_id["b"]["error"] == "ZeroDivisionError: a bug"
    assert by_id["a"]["status"] == by_id["c"]["status"] == "ok"


def _warns(payload):
    """A stand-in run function that warns twice, naming its run, while others run too."""
    with _run_warnings() as caught:
        warnings.warn(f"first {payload['id']}", UserWarning, stacklevel=1)
        time.sleep(0.05)
        warnings.warn(f"second {payload['id']}", UserWarning, stacklevel=1)
    return {"id": payload["id"], "status": "ok",
            "warnings": sorted(str(w.message) for w in caught)}


def test_runs_on_threads_record_their_own_warnings_and_leave_the_filters_as_they_were():
    payloads = [{"id": name, "controller": "afbc", "backend": "analytic", "overrides": []}
                for name in "abcd"]
    filters, shown = list(warnings.filters), warnings.showwarning
    seen = []
    execute(payloads, seen.append, workers=2, fn=_warns)
    assert {r["id"]: r["warnings"] for r in seen} == {
        name: [f"first {name}", f"second {name}"] for name in "abcd"}
    assert warnings.filters == filters and warnings.showwarning is shown


def test_the_callback_guard_keeps_exclusive_runs_alone_and_lets_shared_ones_overlap():
    guard = _CallbackGuard()
    inside: list[str] = []
    seen: list[tuple[str, ...]] = []
    release = {name: threading.Event() for name in ("a", "b", "x", "y")}

    def hold(name, side):
        with getattr(guard, side)():
            inside.append(name)
            seen.append(tuple(inside))
            release[name].wait(5)
            inside.remove(name)

    def start(name, side):
        thread = threading.Thread(target=hold, args=(name, side))
        thread.start()
        return thread

    def settle():
        time.sleep(0.05)

    threads = [start("a", "shared"), start("b", "shared")]
    settle()
    assert sorted(inside) == ["a", "b"]  # shared runs overlap
    threads.append(start("x", "exclusive"))
    settle()
    threads.append(start("y", "shared"))  # arrives while x waits: x goes first
    settle()
    assert sorted(inside) == ["a", "b"]
    release["a"].set()
    release["b"].set()
    settle()
    assert inside == ["x"]  # alone
    release["x"].set()
    settle()
    assert inside == ["y"]
    release["y"].set()
    for thread in threads:
        thread.join(5)
    assert ("x",) in seen and all(len(s) == 1 for s in seen if "x" in s)


def test_a_run_that_completes_without_tracking_is_untracked_not_ok(monkeypatch):
    """The verdict decides: a run that reached its horizon but failed a criterion is
    'untracked', with the verdict's summary as its error."""
    import fuzzyctl.analysis.metrics
    from fuzzyctl.config.experiment import read_experiment_data
    from fuzzyctl.sweep.execute import execute_run

    real = fuzzyctl.analysis.metrics.compute_metrics

    def failing(traj, **kwargs):
        return real(traj, **kwargs) | {"success": False,
                                       "summary": "failed: on_limit at t = 0.40 s"}

    payload = {"id": "x", "experiment_data": read_experiment_data("ex1_pendulum"),
               "backend": "analytic", "controller": "afbc", "transient": 0.5,
               "overrides": ["simulation.duration=4.0"]}
    assert execute_run(payload)["status"] == "ok"
    monkeypatch.setattr(fuzzyctl.analysis.metrics, "compute_metrics", failing)
    record = execute_run(payload)
    assert record["status"] == "untracked"
    assert record["error"] == "failed: on_limit at t = 0.40 s"


def test_the_cli_pool_flag_reaches_the_executor(tmp_path):
    """`--pool processes` runs the sweep's runs in processes; the manifest says so."""
    import json

    from fuzzyctl.cli import main

    out = tmp_path / "s"
    code = main(["sweep", "ex1_gains", "--out", str(out), "--limit", "1", "--workers", "1",
                 "--pool", "processes"])
    assert code in (0, 1)  # the limit leaves runs pending
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["executor"]["kind"] == "process-pool"


def test_sweep_set_adds_base_overrides_and_changes_the_run_ids(tmp_path, capsys):
    from fuzzyctl.cli import main

    path = tmp_path / "tiny.toml"
    path.write_text('name = "tiny"\nexperiment = "ex1_pendulum"\nbackend = "analytic"\n'
                    'controllers = ["afbc"]\noverrides = ["simulation.duration=4.0"]\n'
                    '[grid]\n"afbc.steps.1.k" = [3.0, 5.0]\n')
    plain = load_sweep(path)
    shorter = load_sweep(path, overrides=("simulation.duration=0.5",))
    assert shorter.spec.overrides[-1] == "simulation.duration=0.5"
    assert {r.id for r in plain.runs}.isdisjoint(r.id for r in shorter.runs)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "--workers", "0",
                 "--set", "simulation.duration=0.5"]) == 0
    rows = read_table(tmp_path / "out" / "sweep.csv")
    assert [float(r["t_end"]) for r in rows] == [0.5, 0.5]
    assert all(r["status"] == "untracked" for r in rows)  # 0.5 s: too short to judge
    assert [r["verdict"] for r in rows] == ["not judged"] * 2  # the verdict's own status
    assert "not judged" in rows[0]["error"]
