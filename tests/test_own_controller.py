"""A controller of your own (fuzzyctl.laws.controllers, the law protocol): a PD law with a
compiled kernel and the same law without one, on both simulators and every engine, named
by a spec in an experiment, on the command line and in a sweep, with the verdict, a
results folder and a video; and every refusal a bad law gets.

The numbers are checked against a hand-written loop: RK4 of the reference cart-pole
(tests/reference/plants.py) with u = -kp e - kd e' held over each step."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fuzzyctl.analysis.metrics import compute_metrics
from fuzzyctl.config.spec import load_experiment
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws import controllers
from fuzzyctl.laws.kernel import CompiledLaw
from fuzzyctl.laws.protocol import LawOutput
from fuzzyctl.runner import rollout, run_experiment
from tests.reference.plants import reference_plant

ROOT = Path(__file__).resolve().parent.parent
LAWS = ROOT / "examples" / "own_controller_laws.py"
PD_SPEC = f"{LAWS}:pd"
PD = controllers.factory(f"{LAWS}:PD")  # the example's law, from the module specs load
KP, KD = 100.0, 20.0  # the example factory's defaults
DURATION = 4.0  # s: long enough to judge (0.5 s transient, then pi s)


class PythonPD(PD):
    """The same PD without a kernel: runs on the Python paths."""

    kernel = None


def ex1(*extra: str):
    return load_experiment("ex1_pendulum", (f"simulation.duration={DURATION}",
                                            'simulation.mode="zoh"', *extra))


def hand_loop(config, kp=KP, kd=KD) -> np.ndarray:
    """x_k of the cart-pole under PD held over each step: RK4 of the reference plant."""
    plant = reference_plant(config.build_plant())
    h = config.simulation.step
    amplitude = config.reference.amplitudes[0]  # y_m = a sin t
    x = np.array(config.x0, dtype=float)
    out = [x.copy()]
    for k in range(int(round(DURATION / h))):
        t = k * h
        u = -kp * (x[0] - amplitude * math.sin(t)) - kd * (x[1] - amplitude * math.cos(t))
        k1 = plant.dynamics(t, x, u)
        k2 = plant.dynamics(t + h / 2, x + h / 2 * k1, u)
        k3 = plant.dynamics(t + h / 2, x + h / 2 * k2, u)
        k4 = plant.dynamics(t + h, x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x.copy())
    return np.array(out)


@pytest.fixture(scope="module")
def config():
    return ex1()


@pytest.fixture(scope="module")
def expected(config):
    return hand_loop(config)


def test_a_spec_names_the_factory_and_its_options(config):
    law = config.build_controller(PD_SPEC)
    assert isinstance(law, PD) and law.params.tolist() == [KP, KD]
    options = ex1("controller_options.kp=50.0", f"controller={PD_SPEC!r}")
    assert options.build_controller().params.tolist() == [50.0, KD]
    assert controllers.label(PD_SPEC) == "pd" and controllers.label(law) == "PD"
    # a file.py spec in an experiment file is relative to that file
    assert controllers.absolute("laws.py:pd", Path("/a/b")) == "/a/b/laws.py:pd"
    assert controllers.absolute("my.module:pd", Path("/a/b")) == "my.module:pd"


@pytest.mark.parametrize("law, engine", [(PD(KP, KD), "compiled"),
                                         (PythonPD(KP, KD), "python")])
def test_analytic_runs_compiled_or_in_python_and_matches_the_hand_loop(config, expected,
                                                                        law, engine):
    traj = rollout(config, backend="analytic", controller=law)
    assert traj.success and traj.meta["engine"] == engine
    assert np.max(np.abs(traj.x - expected)) < 1e-12
    e = expected[:, 0] - config.reference.amplitudes[0] * np.sin(traj.t)
    de = expected[:, 1] - config.reference.amplitudes[0] * np.cos(traj.t)
    np.testing.assert_allclose(traj.u, -KP * e - KD * de, rtol=0, atol=1e-10)
    np.testing.assert_allclose(traj.z[:, 0], e, atol=1e-12)


@pytest.mark.parametrize("law, engine, law_engine", [
    (PD(KP, KD), None, "compiled"),          # the default: the compiled engine
    (PD(KP, KD), "callback", "compiled"),    # its kernel inside mjcb_control
    (PythonPD(KP, KD), None, "python"),      # no kernel: the callback engine
])
def test_mujoco_runs_every_engine_and_matches_the_hand_loop(config, expected, law, engine,
                                                             law_engine):
    traj = rollout(config, backend="mujoco", controller=law, engine=engine)
    assert traj.success
    assert traj.meta["engine"] == (engine or ("compiled" if law_engine == "compiled"
                                              else "callback"))
    assert traj.meta["law_engine"] == law_engine
    # MuJoCo's cart-pole is the analytic one (tests/test_mujoco_rollout.py): round-off
    assert np.max(np.abs(traj.x - expected)) < 1e-9
    assert compute_metrics(traj)["status"] == "tracked"


def test_the_python_law_cannot_run_on_the_compiled_engine(config):
    with pytest.raises(ConfigError, match="PythonPD is a Python law: run it on MuJoCo with "
                                          "engine='callback'"):
        rollout(config, backend="mujoco", controller=PythonPD(KP, KD), engine="compiled")


def test_run_experiment_writes_the_folder_and_a_video(tmp_path):
    spec = ex1(f"controller={PD_SPEC!r}")
    record = run_experiment(spec, backend="mujoco", out=tmp_path, video=True)
    assert record.metrics["success"] and record.metrics["n_adapted"] == 0
    assert {"response.png", "video.mp4", "metrics.json"} <= set(record.files)
    assert "mujoco-pd-seed0" in record.path.name
    manifest = (record.path / "manifest.json").read_text()
    assert PD_SPEC in manifest and '"engine": "compiled"' in manifest


def test_the_command_line_names_the_engine(tmp_path, capsys):
    from fuzzyctl.cli import main

    code = main(["run", "ex1_pendulum", "--controller", PD_SPEC, "--backend", "mujoco",
                 "--duration", "4", "--no-video", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert code == 0 and "engine: compiled (the compiled loop; the law its compiled kernel)" in out
    code = main(["-q", "run", "ex1_pendulum", "--controller", PD_SPEC, "--duration", "4",
                 "--out", str(tmp_path)])
    assert code == 0 and capsys.readouterr().out.strip().splitlines() == [
        "ex1_pendulum: tracked (completed)"]


def test_a_sweep_takes_specs_as_controllers(tmp_path):
    from fuzzyctl.sweep.run import run_sweep
    from fuzzyctl.sweep.spec import load_sweep

    sweep = load_sweep({"experiment": "ex1_pendulum", "backend": "analytic",
                        "controllers": ["afbc", PD_SPEC], "transient": 0.5,
                        "overrides": ["simulation.duration=4.0"],
                        "grid": {"controller_options.kp": [100.0, 150.0]}})
    assert [r.controller for r in sweep.runs] == ["afbc", "afbc", PD_SPEC, PD_SPEC]
    result = run_sweep(sweep, out=tmp_path, progress=False)
    rows = result.rows
    assert [r["status"] for r in rows] == ["ok"] * 4
    pd_iae = [r["iae"] for r in rows if r["controller"] == PD_SPEC]
    assert pd_iae[0] > pd_iae[1]  # a softer PD lags more (kp = 100 vs 150; at 60 it lags
    # 26 % of the reference's swing over 4 s: lost_tracking)
    # the AFBC runs ignore controller_options: the same IAE twice
    assert [r["iae"] for r in rows if r["controller"] == "afbc"][0] == pytest.approx(
        [r["iae"] for r in rows if r["controller"] == "afbc"][1], rel=0, abs=0)


# ------------------------------------------------------------------ refusals


class NoCall:
    order, n_adapted = 2, 0

    def initial_adaptive_state(self):
        return np.zeros(0)


class BadShapes(PythonPD):
    def __call__(self, t, x, adaptive, ref):
        return LawOutput(0.0, np.zeros(0), np.zeros(3))


class NotCompiled(PD):
    def kernel(self):
        return CompiledLaw(lambda *args: 0.0, self.params)


def test_bad_specs_and_laws_are_refused_saying_what_to_do(tmp_path, config):
    with pytest.raises(ConfigError, match="cannot import module 'no_such_module'"):
        config.build_controller("no_such_module:make")
    with pytest.raises(ConfigError, match=r"has no callable 'nope'; it has: .*lqr, .*pd"):
        config.build_controller(f"{LAWS}:nope")
    with pytest.raises(ConfigError, match="controller file .*missing.py does not exist"):
        config.build_controller(f"{tmp_path / 'missing.py'}:pd")
    with pytest.raises(ConfigError, match="unknown controller 'pid'; available: afbc"):
        load_experiment("ex1_pendulum", ("controller='pid'",))
    with pytest.raises(ConfigError, match=r"pd\(config, gain=\.\.\.\) failed: .*gain"):
        ex1("controller_options.gain=1.0").build_controller(PD_SPEC)
    with pytest.raises(ConfigError, match="NoCall, which lacks __call__"):
        rollout(config, backend="analytic", controller=NoCall())
    with pytest.raises(ConfigError, match=r"returned z of shape \(3,\), expected \(2,\)"):
        rollout(config, backend="analytic", controller=BadShapes(KP, KD))
    with pytest.raises(ConfigError, match="is not compiled: decorate it with numba's @njit"):
        rollout(config, backend="analytic", controller=NotCompiled(KP, KD))
