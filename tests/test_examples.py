"""The Python API (``fuzzyctl``'s lazy exports) and the scripts in ``examples/``, each run
as a user would run it (a subprocess, ``--quick``), checked on what it prints and writes."""

from __future__ import annotations

import importlib
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import fuzzyctl

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
#: The first run of an example may compile the laws (numba, cached on disk after).
TIMEOUT = 900


def _python(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT,
                          env=env, timeout=TIMEOUT)
    return done


def _example(name: str, *args: str) -> str:
    done = _python(str(EXAMPLES / name), *args)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    return done.stdout


def _number(pattern: str, text: str) -> float:
    found = re.search(pattern, text)
    assert found, f"{pattern!r} not in:\n{text}"
    return float(found.group(1))


# ------------------------------------------------------------------- the API


def test_import_is_light_and_sets_no_environment_variable():
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    code = ("import os, sys; before = dict(os.environ); import fuzzyctl; "
            "assert dict(os.environ) == before, 'environment changed'; "
            "print(sorted(m for m in ('mujoco', 'numba', 'numpy', 'matplotlib', "
            "'fuzzyctl.runner') if m in sys.modules)); print(fuzzyctl.__version__)")
    done = _python("-c", code, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["[]", fuzzyctl.__version__]


def test_every_export_is_the_object_of_its_module():
    assert "__version__" in fuzzyctl.__all__ and len(set(fuzzyctl.__all__)) == len(
        fuzzyctl.__all__)
    for name in fuzzyctl.__all__[1:]:
        module = importlib.import_module(fuzzyctl._EXPORTS[name])
        assert getattr(fuzzyctl, name) is getattr(module, name), name
    assert set(fuzzyctl.__all__) <= set(dir(fuzzyctl))
    # a submodule of the same name would replace the export once imported
    submodules = {p.stem for p in (ROOT / "fuzzyctl").rglob("*.py")} | {
        p.name for p in (ROOT / "fuzzyctl").iterdir() if p.is_dir()}
    assert sorted(set(fuzzyctl.__all__) & submodules) == []
    # what the CLI runs (fuzzyctl/cli.py's cmd_run, cmd_list, cmd_check)
    from fuzzyctl import runner
    from fuzzyctl.config import spec

    assert fuzzyctl.run_experiment is runner.run_experiment
    assert fuzzyctl.load_experiment is spec.load_experiment
    assert fuzzyctl.check_spec is spec.check_spec
    assert "ex1_pendulum" in fuzzyctl.available_experiments()
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        _ = fuzzyctl.no_such_name


# ------------------------------------------------------------------- examples/


def test_paper_ex1_example_runs_both_simulators(tmp_path):
    figure = tmp_path / "ex1.png"
    out = _example("paper_ex1.py", "--quick", "--out", str(figure))
    analytic = _number(r"analytic: IAE = ([0-9.e+-]+) rad s over 4 s", out)
    mujoco = _number(r"mujoco: IAE = ([0-9.e+-]+) rad s over 4 s", out)
    assert out.count("verdict: tracked") == 2
    # IAE integrates |e| >= 0, so 4 s give less than the README's 20 s value (0.182); the
    # error starts at |x_1(0) - y_m(0)| = pi/60, so at least the first 0.1 s add > 0.004.
    assert 0.004 < analytic < 0.182
    # MuJoCo's cart-pole is the same plant (tests/test_mujoco_rollout.py): within 2 %
    assert math.isclose(mujoco, analytic, rel_tol=0.02)
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_own_robot_example_derives_checks_and_tracks(tmp_path):
    out = _example("own_robot.py", "--quick", "--out", str(tmp_path))
    assert (tmp_path / "my_arm.xml").is_file() and (tmp_path / "my_arm.toml").is_file()
    assert "ok: run it with" in out  # what `fuzzyctl check` prints for a spec that passes
    assert "step 2: fuzzy" in out  # the derived controller
    assert "verdict: tracked" in out
    iae = _number(r"my_arm: IAE = ([0-9.e+-]+) rad s over 4 s", out)
    # Holding still would give the integral of |0.3 sin t| over 4 s: 0.3 (2 + (1 + cos 4))
    # (sin t < 0 after pi).
    assert 0 < iae < 0.2 * 0.3 * (3.0 + math.cos(4.0))
    # At the reference's peak (0.3 rad, t = pi/2) the motor holds the 1 kg link's weight
    # at its centre, 0.25 m out: m g (l/2) sin 0.3 = 0.725 N m, less I q'' = 0.03 N m; the
    # derived robust term can give up to twice 1.5 / 1.2 of the needed command (phi <= 2)
    max_u = _number(r"max\|u\| = ([0-9.e+-]+) N m", out)
    hold = 1.0 * 9.81 * 0.25 * math.sin(0.3)
    assert 0.8 * hold < max_u < 2 * 1.5 / 1.2 * hold * 1.1


def test_render_video_example_writes_the_frames(tmp_path):
    import imageio_ffmpeg

    video = tmp_path / "ex1.mp4"
    out = _example("render_video.py", "--quick", "--out", str(video))
    assert "verdict: tracked" in out and f"video: {video}" in out
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(video))
    assert frames == 61  # 4 s at 15 fps: t = 0, 1/15, ..., 4
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    reader.close()
    assert tuple(meta["size"]) == (320, 240 + 90)  # the view, then the strip: 3/8 of 240


def test_own_controller_example_compares_pd_and_lqr_with_afbc(tmp_path):
    out = _example("own_controller.py", "--quick", "--out", str(tmp_path))
    iae = {}
    for name in ("AFBC", "PD", "LQR"):
        for backend in ("analytic", "mujoco"):
            iae[name, backend] = _number(
                rf"{name} on {backend}: IAE = ([0-9.e+-]+) rad s over 4 s", out)
    # the same physics, but the ODE runs the law at every RK4 stage (Ex. 1's "rk4" mode)
    # where MuJoCo holds u over each 0.01 s step: within 2 % for AFBC and PD (measured
    # 0.3 %, 1.0 %), 5 % for LQR, the stiffest (measured 4.4 %)
    for name, tol in (("AFBC", 0.02), ("PD", 0.02), ("LQR", 0.05)):
        assert math.isclose(iae[name, "mujoco"], iae[name, "analytic"], rel_tol=tol), name
    # every law starts at |e(0)| = pi/60 (see the paper_ex1 test) and tracks
    assert all(0.004 < value < 0.182 for value in iae.values())
    assert out.count("verdict: tracked") == 6
    # PD has no feedforward and lags; LQR adds the linear model's feedforward of y_m'' and
    # tracks closer, on both simulators
    assert iae["LQR", "mujoco"] < iae["PD", "mujoco"]
    assert iae["LQR", "analytic"] < iae["PD", "analytic"]
    # the engines the README names: PD compiled, LQR (no kernel) in Python
    assert re.search(r"PD on mujoco: .* engine: compiled, verdict", out)
    assert re.search(r"LQR on mujoco: .* engine: callback, law in Python, verdict", out)
    assert re.search(r"LQR on analytic: .* engine: python, verdict", out)
    assert "| controller | backend | engine |" in out  # the comparison table
    folder = re.search(r"PD results folder: (\S+)", out).group(1)
    assert (Path(folder) / "metrics.json").is_file() and "mujoco-pd-seed0" in folder
