"""Every bad input of issue 10 gets one line naming it and what to do, exit status 2, no
traceback, and nothing half-written; Ctrl-C gets "interrupted", 130 and a folder marked
incomplete (README: Reliability)."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import mujoco
import pytest

from fuzzyctl.cli import main
from fuzzyctl.errors import ModelError, ResultsError
from fuzzyctl.outputs.results import INCOMPLETE
from fuzzyctl.plants.mujoco.plant import MujocoPlant
from fuzzyctl.sim.trajectory import Trajectory


def refused(capsys: pytest.CaptureFixture[str], argv: list[str], pattern: str) -> str:
    """Run the CLI; assert exit 2 and one ``fuzzyctl: error:`` line matching ``pattern``."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fuzzyctl: error: "), err
    assert re.search(pattern, lines[0]), lines[0]
    return lines[0]


def files_under(path: Path) -> list[Path]:
    return [p for p in path.rglob("*") if p.is_file()] if path.exists() else []


def run_refused(capsys, tmp_path: Path, args: list[str], pattern: str) -> str:
    """``fuzzyctl run ... --out tmp/out`` is refused and leaves no folder at all."""
    out = tmp_path / "out"
    line = refused(capsys, ["run", *args, "--out", str(out)], pattern)
    assert not out.exists(), files_under(out)
    return line


# ------------------------------------------------------------------ config values


@pytest.mark.parametrize(
    ("override", "key", "value"),
    [
        ("x0=[nan, 0.0]", r"x0\[0\]", "nan"),
        ("simulation.noise_variance=inf", r"simulation\.noise_variance", "inf"),
        ("reference.amplitudes=[nan]", r"reference\.amplitudes\[0\]", "nan"),
        ("plant_params.pole_mass=nan", r"plant_params\.pole_mass", "nan"),
        ("afbc.steps.1.bound.constant=inf", r"afbc\.steps\[1\]\.bound\.constant", "inf"),
        ("simulation.state_bound=[inf, 100.0]", r"simulation\.state_bound", "inf"),
    ],
    ids=["x0", "noise_variance", "reference", "plant_params", "bound_constant", "state_bound"],
)
def test_a_non_finite_number_is_named(capsys, tmp_path, override, key, value):
    run_refused(capsys, tmp_path, ["ex1_pendulum", "--set", override],
                rf"{key}.* must be a finite number, got {value}; give a finite one")


def test_a_negative_seed(capsys, tmp_path):
    run_refused(capsys, tmp_path, ["ex1_pendulum", "--seed", "-1"],
                r"simulation\.seed \(--seed\) must be >= 0.*got -1; give e\.g\. 1")


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_a_horizon_too_long_for_memory_is_refused_before_allocating(capsys, tmp_path,
                                                                    backend):
    started = time.perf_counter()
    run_refused(capsys, tmp_path, ["ex1_pendulum", "--backend", backend, "--duration", "1e9"],
                r"simulation\.duration 1e\+09 s at a step of 0\.01 s is 1e\+11 samples, whose "
                r"trajectory needs about [\d.]+ TiB of memory; [\d.]+ [GMT]iB is available: "
                r"shorten the duration \(--duration\) or lengthen the step \(--step\)")
    assert time.perf_counter() - started < 30  # nothing was allocated, let alone filled


def test_set_into_a_value(capsys, tmp_path):
    run_refused(capsys, tmp_path, ["ex1_pendulum", "--set", "simulation.duration.x=5"],
                r"--set simulation\.duration\.x: simulation\.duration is a value \(20\.0\), "
                r"not a table, so it has no key 'x'; set simulation\.duration=\.\.\. itself")


def test_x0_of_the_wrong_length(capsys, tmp_path):
    run_refused(capsys, tmp_path, ["ex1_pendulum", "--set", "x0=[0.1]"],
                r"x0 has 1 entry \[0\.1\], the cartpole plant has 2 states; give x0 = "
                r"\[pole_angle, pole_rate\]")


# ------------------------------------------------------------------ files


def test_a_toml_nested_5000_deep(capsys, tmp_path):
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    run_refused(capsys, tmp_path, [str(deep)],
                rf"{re.escape(str(deep))}: nested too deeply to read .*; flatten it")


def test_an_experiment_file_that_is_not_utf8(capsys, tmp_path):
    latin = tmp_path / "latin.toml"
    latin.write_bytes('name = "café"\n'.encode("latin-1"))
    run_refused(capsys, tmp_path, [str(latin)],
                rf"{re.escape(str(latin))}: not UTF-8 text \(byte 11: b'\\xe9'\); save it as "
                "UTF-8")


def test_out_on_a_file(capsys, tmp_path):
    target = tmp_path / "a-file"
    target.write_text("keep me")
    refused(capsys, ["run", "ex1_pendulum", "--duration", "0.1", "--out", str(target)],
            rf"--out {re.escape(str(target))} is a file, not a folder; give a folder")
    assert target.read_text() == "keep me" and files_under(tmp_path) == [target]


@pytest.fixture
def read_only_dir(tmp_path: Path) -> Path:
    """A folder this process cannot write to (chmod 555; as root, where that does not
    hold, a folder under /sys)."""
    folder = tmp_path / "read-only"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        (folder / "probe").mkdir()
    except OSError:
        yield folder
        folder.chmod(0o755)
        return
    (folder / "probe").rmdir()
    candidate = Path("/sys/fuzzyctl-read-only-test")
    try:
        candidate.mkdir()
    except OSError:
        yield candidate
    else:  # pragma: no cover - a writable /sys
        candidate.rmdir()
        pytest.skip("no read-only folder to test on")


def test_out_on_a_read_only_path(capsys, tmp_path, read_only_dir):
    out = read_only_dir / "results"
    refused(capsys, ["run", "ex1_pendulum", "--duration", "0.1", "--out", str(out)],
            rf"--out {re.escape(str(out))}: cannot write there \(.+\); give a folder you can "
            "write to")
    assert not out.exists()


# ------------------------------------------------------------------ sweeps


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("sweep") / "tiny.toml"
    path.write_text(textwrap.dedent("""\
        name = "tiny"
        experiment = "ex1_pendulum"
        backend = "analytic"
        controllers = ["afbc"]
        overrides = ["simulation.duration=4.0"]   # judged from 0.5 s over pi s: tracked
        [grid]
        "afbc.steps.1.k" = [2.0, 4.0]
    """))
    return path


@pytest.fixture(scope="module")
def finished_sweep(sweep_file, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("finished") / "sweep"
    assert main(["sweep", str(sweep_file), "--out", str(out), "--workers", "0"]) == 0
    return out


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_an_unreachable_dask_scheduler_fails_fast(capsys, tmp_path, sweep_file):
    out = tmp_path / "sweep"
    address = f"tcp://127.0.0.1:{_free_port()}"
    started = time.perf_counter()
    code = main(["sweep", str(sweep_file), "--out", str(out), "--scheduler", address])
    captured = capsys.readouterr()
    assert code == 2 and "Traceback" not in captured.err
    assert re.fullmatch(rf"fuzzyctl: error: cannot reach the Dask scheduler at "
                        rf"{re.escape(address)} within 5 s \(.*\); start it \(`dask "
                        r"scheduler`\) or fix --scheduler\n", captured.err), captured.err
    assert time.perf_counter() - started < 15
    assert not out.exists()


@pytest.mark.parametrize(("content", "kind"), [("[1, 2]", "array"), ("null", "null")])
def test_a_bad_sweep_record_is_run_again_and_reported(capsys, tmp_path, sweep_file,
                                                      finished_sweep, content, kind):
    out = tmp_path / "sweep"
    shutil.copytree(finished_sweep, out)
    bad = sorted((out / "runs").glob("*.json"))[0]
    bad.write_text(content)
    capsys.readouterr()
    assert main(["sweep", str(sweep_file), "--out", str(out), "--workers", "0"]) == 0
    printed = capsys.readouterr().out
    assert (f"bad record {bad.name} (not a record: a JSON {kind}, not an object): run again"
            in printed)
    assert "ran 1, skipped 1 already done: 2 tracked" in printed
    record = json.loads(bad.read_text())
    assert record["id"] == bad.stem and record["status"] == "ok"
    assert not (out / INCOMPLETE).exists()


def test_sweep_out_on_a_file(capsys, tmp_path, sweep_file):
    target = tmp_path / "a-file"
    target.write_text("keep me")
    refused(capsys, ["sweep", str(sweep_file), "--out", str(target), "--workers", "0"],
            rf"--out {re.escape(str(target))} is a file, not a folder")
    assert target.read_text() == "keep me" and files_under(tmp_path) == [target]


# ------------------------------------------------------------------ render


@pytest.fixture(scope="module")
def mujoco_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("mujoco-run")
    # 0.1 s is too short to judge (exit 1: not a success), its folder is complete all the same
    assert main(["run", "ex1_pendulum", "--backend", "mujoco", "--duration", "0.1",
                 "--no-video", "--out", str(out)]) == 1
    (run_dir,) = (out / "ex1_pendulum").iterdir()
    return run_dir


def _damaged_copy(run_dir: Path, tmp_path: Path, name: str, data: bytes) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    (copy / name).write_bytes(data)
    return copy


def _render_refused(capsys, run_dir: Path, pattern: str) -> None:
    before = sorted(p.name for p in run_dir.iterdir())
    refused(capsys, ["render", str(run_dir)], pattern)
    assert sorted(p.name for p in run_dir.iterdir()) == before  # no video, no temp file


@pytest.mark.parametrize(
    ("kind", "data", "why"),
    [
        ("truncated", None, "BadZipFile"),
        ("empty", b"", "EOFError: No data left in file"),
        ("garbage", bytes(range(256)) * 8, "ValueError"),
    ],
)
def test_render_on_a_damaged_trajectory(capsys, tmp_path, mujoco_run, kind, data, why):
    if data is None:
        data = (mujoco_run / "trajectory.npz").read_bytes()[:300]
    copy = _damaged_copy(mujoco_run, tmp_path, "trajectory.npz", data)
    _render_refused(capsys, copy,
                    rf"{re.escape(str(copy / 'trajectory.npz'))} is not a readable trajectory "
                    rf"\(empty, truncated or not one: {why}.*\); run the experiment again")


def test_render_on_a_corrupt_config(capsys, tmp_path, mujoco_run):
    copy = _damaged_copy(mujoco_run, tmp_path, "config.json", b'{"name": "ex1')
    _render_refused(capsys, copy,
                    rf"{re.escape(str(copy / 'config.json'))} is not valid JSON \(.*line 1 "
                    r"column \d+\); the file is damaged: run the experiment again")


def test_render_refuses_an_incomplete_run(capsys, tmp_path, mujoco_run):
    copy = tmp_path / "run"
    shutil.copytree(mujoco_run, copy)
    (copy / INCOMPLETE).write_text("this run did not finish: interrupted (Ctrl-C)\n")
    _render_refused(capsys, copy, rf"{re.escape(str(copy))} is incomplete \(this run did not "
                                  r"finish: interrupted \(Ctrl-C\)\); run the experiment again")
    (copy / INCOMPLETE).unlink()
    (copy / "manifest.json").unlink()  # killed before the manifest: no marker text either
    _render_refused(capsys, copy, r"is incomplete \(no manifest\.json")


# ------------------------------------------------------------------ Ctrl-C, --debug


def test_ctrl_c_says_interrupted_exits_130_and_leaves_the_folder_marked(tmp_path):
    out = tmp_path / "out"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    process = subprocess.Popen(
        [sys.executable, "-m", "fuzzyctl", "run", "ex1_pendulum", "--backend", "mujoco",
         "--engine", "callback", "--duration", "3000", "--no-video", "--out", str(out)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env,
        start_new_session=True,
        # Ctrl-C's default action, even when this test runs where SIGINT is ignored (a
        # background job of a shell without job control): Python then never raises
        # KeyboardInterrupt, and the run would go on
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(process.stderr), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 300
        # the rollout is running once its progress line is out (a SIGINT while numba
        # compiles can land in a ctypes callback of LLVM's, which swallows exceptions)
        while not any(line.startswith("mujoco:") for line in list(lines)):
            assert process.poll() is None and time.monotonic() < deadline, "".join(lines)
            time.sleep(0.2)
        os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C sends: the whole group
        process.wait(timeout=60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    reader.join(timeout=10)
    err = "".join(lines)
    assert process.returncode == 130 and err.endswith("fuzzyctl: interrupted\n"), err
    assert "Traceback" not in err, err
    (run_dir,) = (out / "ex1_pendulum").iterdir()
    marker = (run_dir / INCOMPLETE).read_text()
    assert marker.startswith("this run did not finish: interrupted (Ctrl-C) at ")
    assert not (run_dir / "manifest.json").exists()


def test_ctrl_c_in_a_sweep_leaves_its_folder_marked(capsys, tmp_path, sweep_file,
                                                    monkeypatch):
    import fuzzyctl.sweep.run

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(fuzzyctl.sweep.run, "execute", interrupted)
    out = tmp_path / "sweep"
    assert main(["sweep", str(sweep_file), "--out", str(out), "--workers", "0"]) == 130
    assert capsys.readouterr().err == "fuzzyctl: interrupted\n"
    assert (out / INCOMPLETE).read_text().startswith("this run did not finish: interrupted")
    assert not (out / "manifest.json").exists()


def test_debug_adds_the_traceback(capsys, tmp_path):
    code = main(["run", "ex1_pendulum", "--seed", "-1", "--debug", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback (most recent call last)" in err
    assert err.strip().splitlines()[-1].startswith("fuzzyctl: error: simulation.seed")


# ------------------------------------------------------------------ MuJoCo names


UNNAMED = """
<mujoco>
  <worldbody>
    <body name="cart">
      <joint name="slider" type="slide" axis="1 0 0"/>
      <geom type="box" size="0.1 0.1 0.1" mass="1"/>
      <body name="pole">
        <joint type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="0.1"/>
      </body>
    </body>
    <body name="other">
      <joint name="free_slide" type="slide" axis="0 1 0"/>
      <geom type="box" size="0.1 0.1 0.1" mass="1" pos="1 1 0"/>
      <site name="tip" pos="1 1 0"/>
    </body>
  </worldbody>
  <tendon>
    <fixed name="tendon"><joint joint="slider" coef="1"/></fixed>
  </tendon>
  <actuator>
    <motor joint="slider"/>
    <motor name="on_other" joint="free_slide"/>
    <motor name="pull" tendon="tendon"/>
  </actuator>
</mujoco>
"""


@pytest.fixture(scope="module")
def unnamed_model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(UNNAMED)


def test_unnamed_joints_and_actuators_are_addressable_by_index(unnamed_model):
    plant = MujocoPlant(unnamed_model, joint="#1", actuator="#0")
    assert plant.indices == (1, 1, 0)
    with pytest.raises(ModelError, match=r"no actuator named 'nope'; its actuators are "
                                         r"\['#0', 'on_other', 'pull'\] \(name one, or give "
                                         r"'#k' for the k-th\)"):
        MujocoPlant(unnamed_model, joint="#1", actuator="nope")
    with pytest.raises(ModelError, match=r"no joint '#7': it has 3 joints, #0\.\.#2"):
        MujocoPlant(unnamed_model, joint="#7", actuator="#0")


def test_an_actuator_on_the_wrong_joint_is_named_as_an_actuator(unnamed_model):
    with pytest.raises(ModelError, match=r"actuator 'on_other' drives joint 'free_slide'; the "
                                         r"actuator must drive joint '#1' or a joint of one of "
                                         r"its parent bodies; the actuators that do: \['#0'\]"):
        MujocoPlant(unnamed_model, joint="#1", actuator="on_other")


def test_a_tendon_actuator_is_said_to_be_unsupported(unnamed_model):
    with pytest.raises(ModelError, match=r"actuator 'pull' acts through a tendon \(tendon=\.\.\.\)"
                                         r", which fuzzyctl does not support: use an actuator "
                                         r"on a joint"):
        MujocoPlant(unnamed_model, joint="#1", actuator="pull")


def test_trajectory_load_names_a_missing_array(tmp_path):
    import numpy as np

    path = tmp_path / "t.npz"
    np.savez(path, header=np.array("{}"), t=np.zeros(2))
    with pytest.raises(ResultsError, match=r"not a readable trajectory .*no x, y, y_m"):
        Trajectory.load(path)


@pytest.mark.parametrize("name", ["..", ".", "../escape", ".hidden"])
def test_an_experiment_name_never_writes_outside_out(tmp_path, name):
    """Issue 21: a name of dots wrote the run folder outside --out (or dropped a level)."""
    from fuzzyctl.outputs.results import new_run_dir

    out = tmp_path / "out"
    run_dir = new_run_dir(out, name, "label")
    assert run_dir.parent.parent == out and not run_dir.parent.name.startswith(".")


def test_an_empty_out_is_refused(capsys):
    refused(capsys, ["run", "ex1_pendulum", "--out", ""], r"--out is empty; give a folder")
