"""Rendering: videos of saved trajectories, and the OpenGL backend choice.

What these protect:
* the frame-time rule: frame k shows t_0 + k / fps, k = 0..N-1, N = floor((t_end - t_0) fps)
  + 1 (1 s at 10 fps = 11 frames), each from the nearest sample; the MP4 holds exactly N;
* the picture: frames are not blank, the robot moves when x_1 moves (and not when the pose
  is the same), the reference ghost adds green pixels, the overlay and the plot are drawn,
  ``traj.qpos`` is used when present;
* the errors: wrong shapes, odd video sizes, sizes beyond the model's offscreen buffer;
* frames on several processes (``workers``): the same pixels (and MP4 bytes) as in-process,
  short videos stay in-process, a worker's error or death is raised here, and closing or
  interrupting the frames stops the workers;
* fuzzyctl.outputs.gl: EGL is chosen before mujoco loads, and a too-late or invalid choice is
  explained;
* multi-joint videos: the readout lists every joint's q, y_m, error and u; the default
  camera frames the whole arm (the JACO: every geom inside MuJoCo's own view frustum, above
  the text); a spec's camera is used, a wrong name lists the model's cameras, a free
  camera keeps what it is given.

Videos are read back with imageio-ffmpeg's reader: mediapy 1.2.7's ``read_video`` passes
``-vsync``, which the ffmpeg 9 bundled with imageio-ffmpeg 0.8.2 no longer accepts.
Sizes are 160 x 120 (the models' offscreen buffers allow 1280 x 720) to keep this file fast.
"""

from __future__ import annotations

from fuzzyctl.outputs.gl import check_rendering, ensure_gl_backend

ensure_gl_backend()  # before anything imports mujoco (tests/conftest.py does it too)

import multiprocessing  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import imageio_ffmpeg  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from fuzzyctl.errors import ConfigError, ModelError  # noqa: E402
from fuzzyctl.outputs import frames as frame_pool  # noqa: E402
from fuzzyctl.outputs import framing, render  # noqa: E402
from fuzzyctl.outputs import overlay as strip_overlay  # noqa: E402
from fuzzyctl.outputs.render import (  # noqa: E402
    frame_samples,
    plot_height,
    render_frames,
    render_video,
)
from fuzzyctl.plants.mujoco.models import load_model  # noqa: E402
from fuzzyctl.sim.trajectory import Trajectory  # noqa: E402

W, H, FPS = 160, 120, 10
N_FRAMES = 11  # 1 s at 10 fps: floor(1.0 * 10) + 1
VIEW_ONLY = dict(ghost=False, overlay=False, plot=False)


def trajectory(x1: np.ndarray, y_m: np.ndarray, *, qpos: np.ndarray | None = None,
               step: float = 0.01) -> Trajectory:
    t = np.arange(len(x1)) * step
    x = np.stack([x1, np.gradient(x1, step)], axis=1)
    return Trajectory(t=t, x=x, y=x1.copy(), y_m=y_m, u=np.zeros_like(t), z=x.copy(),
                      adaptive=np.zeros((len(t), 1)), qpos=qpos)


def swing(start: float, end: float, y_m: float = 0.0, samples: int = 101) -> Trajectory:
    """1 s at 0.01 s: x_1 goes linearly from start to end; y_m constant."""
    return trajectory(np.linspace(start, end, samples), np.full(samples, y_m))


def read_mp4(path: Path) -> tuple[np.ndarray, float]:
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    frames = [np.frombuffer(raw, np.uint8).reshape(height, width, 3) for raw in reader]
    return np.stack(frames), meta["fps"]


def mean_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(int) - b.astype(int)).mean())


def changed(a: np.ndarray, b: np.ndarray, level: int = 20) -> np.ndarray:
    """Mask of pixels where some channel differs by more than ``level``."""
    return np.abs(a.astype(int) - b.astype(int)).max(axis=-1) > level


ROBOT = (slice(0, int(0.7 * H)), slice(W // 4, 3 * W // 4))  # cart and pole, side camera


@pytest.fixture(scope="module")
def cartpole():
    return load_model("cartpole")


@pytest.fixture(scope="module")
def pole_swing():
    return swing(-0.3, 0.3)


@pytest.fixture(scope="module")
def cartpole_video(tmp_path_factory, cartpole, pole_swing):
    folder = tmp_path_factory.mktemp("video")
    path = render_video(pole_swing, cartpole, joint="pole_hinge", path=folder / "pole.mp4",
                        fps=FPS, width=W, height=H)
    return path


@pytest.fixture(scope="module")
def pole_frames(cartpole, pole_swing):
    return render_frames(pole_swing, cartpole, joint="pole_hinge", fps=FPS, width=W, height=H,
                         **VIEW_ONLY)


# The frame-time rule

def test_frame_count_and_nearest_sample():
    t = np.arange(101) * 0.01
    times, index = frame_samples(t, 10)
    assert len(times) == N_FRAMES
    np.testing.assert_allclose(times, np.arange(11) / 10)
    np.testing.assert_array_equal(index, np.arange(0, 101, 10))
    assert len(frame_samples(np.arange(1001) * 0.01, 30)[0]) == 301  # 10 s at 30 fps
    assert len(frame_samples(np.arange(96) * 0.01, 10)[0]) == 10  # 0.95 s: 0.0 .. 0.9
    assert len(frame_samples(np.array([2.0]), 30)[0]) == 1
    # Nearest sample, the earlier one on a tie: samples at 0, 0.4, 0.5; frames at 0.2 (tie), 0.4
    _, index = frame_samples(np.array([0.0, 0.4, 0.5]), 5)
    np.testing.assert_array_equal(index, [0, 0, 1])


@pytest.mark.parametrize("fps", [0, -1.0, float("nan"), float("inf")])
def test_bad_fps_is_refused(fps):
    with pytest.raises(ConfigError, match="fps must be a finite number > 0"):
        frame_samples(np.arange(3) * 0.1, fps)


def test_times_must_increase():
    with pytest.raises(ValueError, match="strictly increasing"):
        frame_samples(np.array([0.0, 0.2, 0.1]), 10)


# The MP4

def test_video_is_an_mp4_with_one_frame_per_frame_time(cartpole_video):
    assert cartpole_video.name == "pole.mp4" and cartpole_video.stat().st_size > 0
    assert [p.name for p in cartpole_video.parent.iterdir()] == ["pole.mp4"]  # no temp left
    frames, fps = read_mp4(cartpole_video)
    assert fps == FPS
    assert frames.shape == (N_FRAMES, H + plot_height(H), W, 3)


def test_video_frames_are_not_blank(cartpole_video):
    frames, _ = read_mp4(cartpole_video)
    assert min(frame.std() for frame in frames) > 20


def test_video_holds_the_rendered_frames(cartpole_video, cartpole, pole_swing):
    decoded, _ = read_mp4(cartpole_video)
    frames = render_frames(pole_swing, cartpole, joint="pole_hinge", fps=FPS, width=W,
                           height=H)
    assert frames.shape == decoded.shape
    assert mean_abs(frames, decoded) < 4  # H.264 loss only


# The picture

def test_pole_moves_when_x1_moves(pole_frames, cartpole, pole_swing):
    again = render_frames(pole_swing, cartpole, joint="pole_hinge", fps=FPS, width=W,
                          height=H, **VIEW_ONLY)
    same_pose = mean_abs(pole_frames[0][ROBOT], again[0][ROBOT])
    moved = mean_abs(pole_frames[0][ROBOT], pole_frames[-1][ROBOT])
    assert moved > 1  # measured 2.3: a 2-px pole swept through 0.6 rad
    assert moved > 10 * same_pose + 0.5  # rendering is deterministic: same_pose is 0
    assert changed(pole_frames[0], pole_frames[-1])[ROBOT].sum() > 80  # measured 195
    # The change is the pole, not the whole scene: the bottom rows (floor) stay put.
    assert mean_abs(pole_frames[0][-20:], pole_frames[-1][-20:]) < 1


def test_ghost_draws_the_reference_pose(pole_frames, cartpole, pole_swing):
    # Frame 0: x_1 = -0.3 rad, y_m = 0, so the ghost stands upright beside the pole.
    ghost = render_frames(pole_swing, cartpole, joint="pole_hinge", fps=FPS, width=W,
                          height=H, ghost=True, overlay=False, plot=False)
    mask = changed(pole_frames[0], ghost[0])
    assert mask.sum() > 30
    before, after = pole_frames[0][mask].astype(int), ghost[0][mask].astype(int)
    greener = (after[:, 1] - after[:, 0]).mean() - (before[:, 1] - before[:, 0]).mean()
    assert greener > 20


def test_overlay_and_plot_are_drawn(pole_frames, cartpole, pole_swing):
    full = render_frames(pole_swing, cartpole, joint="pole_hinge", fps=FPS, width=W,
                         height=H, ghost=False)
    assert full.shape == (N_FRAMES, H + plot_height(H), W, 3)
    view, strip = full[:, :H], full[:, H:]
    text = changed(pole_frames[0], view[0])
    assert text[H // 2:, : W // 2].sum() > 100  # the overlay box, bottom left
    assert strip[0].std() > 20  # axes, curves, labels
    assert changed(strip[0], strip[-1]).sum() > 50  # the time cursor moved


def test_antialiasing_smooths_edges_only_and_leaves_the_model_alone(pole_frames, cartpole,
                                                                   pole_swing):
    samples = cartpole.vis.quality.offsamples
    smooth = render_frames(pole_swing, cartpole, joint="pole_hinge", fps=FPS, width=W,
                           height=H, antialias=True, **VIEW_ONLY)
    assert cartpole.vis.quality.offsamples == samples
    edges = changed(pole_frames[0], smooth[0])
    assert 0 < edges.sum() < 0.05 * edges.size  # a few edge pixels, not the scene
    assert mean_abs(pole_frames[0], smooth[0]) < 1


def test_recorded_qpos_is_used(cartpole):
    # Same pole angle; the recorded cart position differs, and the side camera follows it.
    upright = trajectory(np.zeros(3), np.zeros(3), step=0.1)
    moved = trajectory(np.zeros(3), np.zeros(3), step=0.1,
                       qpos=np.array([[0.0, 0.0], [0.5, 0.0], [1.3, 0.0]]))
    plain = render_frames(upright, cartpole, joint="pole_hinge", fps=FPS, width=W, height=H,
                          **VIEW_ONLY)
    recorded = render_frames(moved, cartpole, joint="pole_hinge", fps=FPS, width=W,
                             height=H, **VIEW_ONLY)
    assert mean_abs(plain[0], recorded[0]) < 0.5
    assert mean_abs(plain[-1], recorded[-1]) > 2  # the floor slid under the tracking camera


def test_one_link_arm_video(tmp_path):
    model = load_model("one_link_arm")
    x1 = np.linspace(0.0, 1.2, 101)
    traj = trajectory(x1, np.full(101, 0.6), qpos=x1[:, None].copy())
    path = render_video(traj, model, joint="shoulder", path=tmp_path / "arm.mp4", fps=FPS,
                        width=W, height=H)
    frames, _ = read_mp4(path)
    assert frames.shape == (N_FRAMES, H + plot_height(H), W, 3)
    assert min(frame.std() for frame in frames) > 20
    view = render_frames(traj, model, joint="shoulder", fps=FPS, width=W, height=H,
                         **VIEW_ONLY)
    assert mean_abs(view[0], view[-1]) > 0.3  # the arm swung up by 1.2 rad (measured 0.78)
    assert changed(view[0], view[-1]).sum() > 80  # measured 232
    ghost = render_frames(traj, model, joint="shoulder", fps=FPS, width=W, height=H,
                          ghost=True, overlay=False, plot=False)
    assert changed(view[0], ghost[0]).sum() > 30


# Errors

def test_wrong_qpos_shape_is_refused(cartpole):
    traj = swing(0.0, 0.1)
    traj.qpos = np.zeros((101, 3))
    with pytest.raises(ValueError, match=r"qpos must have shape \(K, nq\) = \(101, 2\)"):
        render_frames(traj, cartpole, joint="pole_hinge", fps=FPS, width=W, height=H)


def test_unknown_joint_is_refused_and_no_file_appears(cartpole, tmp_path):
    with pytest.raises(ModelError, match="no joint named 'elbow'"):
        render_video(swing(0.0, 0.1), cartpole, joint="elbow", path=tmp_path / "x.mp4",
                     fps=FPS, width=W, height=H)
    assert list(tmp_path.iterdir()) == []


def test_odd_video_size_is_refused(cartpole, tmp_path):
    with pytest.raises(ConfigError, match="even dimensions"):
        render_video(swing(0.0, 0.1), cartpole, joint="pole_hinge", path=tmp_path / "x.mp4",
                     width=161, height=H)


def test_size_beyond_the_offscreen_buffer_names_the_xml(cartpole):
    with pytest.raises(ValueError, match="offwidth"):
        render_frames(swing(0.0, 0.1, samples=2), cartpole, joint="pole_hinge", width=1282,
                      height=H, **VIEW_ONLY)


# Frames on several processes

@pytest.fixture
def tiny_blocks(monkeypatch):
    """Split even an 11-frame video: a pool for any length, blocks of 3 frames (so blocks
    start mid-video, on a fresh renderer)."""
    monkeypatch.setattr(frame_pool, "MIN_FRAMES_PER_WORKER", 1)
    monkeypatch.setattr(frame_pool, "BLOCK_FRAMES", 3)


def full_frames(traj, model, **kw):
    return render_frames(traj, model, joint="pole_hinge", fps=FPS, width=W, height=H, **kw)


def no_children_left(timeout: float = 10.0):
    """No worker process alive, allowing the operating system ``timeout`` s to reap
    those the pool has just terminated."""
    deadline = time.monotonic() + timeout
    while any(p.is_alive() for p in multiprocessing.active_children()):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_workers_render_the_same_frames(tiny_blocks, cartpole, pole_swing):
    one = full_frames(pole_swing, cartpole, workers=1)  # ghost, overlay and plot on
    two = full_frames(pole_swing, cartpole, workers=2)
    assert two.shape == (N_FRAMES, H + plot_height(H), W, 3)
    np.testing.assert_array_equal(one, two)
    assert no_children_left()


def test_video_on_workers_is_the_same_mp4(tiny_blocks, cartpole_video, cartpole, pole_swing,
                                          tmp_path):
    # cartpole_video: workers=None, but 11 frames are short, so it was rendered in-process
    path = render_video(pole_swing, cartpole, joint="pole_hinge", path=tmp_path / "two.mp4",
                        fps=FPS, width=W, height=H, workers=2)
    assert path.read_bytes() == cartpole_video.read_bytes()


def test_worker_count():
    count = frame_pool._worker_count
    assert count(None, 10_000) == os.cpu_count()
    assert count(1, 10_000) == 1
    assert count(4, 10_000) == 4
    short = 2 * frame_pool.MIN_FRAMES_PER_WORKER - 1
    assert count(None, short) == count(8, short) == 1  # too short to pay for a process
    assert count(8, 3 * frame_pool.MIN_FRAMES_PER_WORKER) == 3
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ConfigError, match="workers must be an integer >= 1 or None"):
            count(bad, 100)


def test_worker_error_is_raised_here(tiny_blocks, cartpole, pole_swing):
    # A size beyond the offscreen buffer fails when the renderer opens, i.e. in the workers.
    with pytest.raises(ValueError, match="offwidth") as info:
        render_frames(pole_swing, cartpole, joint="pole_hinge", fps=FPS, width=1282,
                      height=H, workers=2)
    assert any("render worker process" in note for note in info.value.__notes__)
    assert no_children_left()


def test_dead_worker_and_interrupt_stop_the_pool(monkeypatch, cartpole, pole_swing):
    monkeypatch.setattr(frame_pool, "MIN_FRAMES_PER_WORKER", 1)
    monkeypatch.setattr(frame_pool, "BLOCK_FRAMES", 1)
    options = dict(joint="pole_hinge", fps=FPS, width=W, height=H, camera=None,
                   reflection=False, progress=False, workers=2, **VIEW_ONLY)
    # A worker killed (as by the OOM killer): a clear error, the other worker stopped.
    frames = render._iter_frames(pole_swing, cartpole, **options)
    next(frames)
    workers = multiprocessing.active_children()
    assert workers
    os.kill(workers[0].pid, signal.SIGKILL)
    with pytest.raises(RuntimeError, match="render worker process died"):
        list(frames)
    assert no_children_left()
    # Ctrl-C while frames are coming: the workers are terminated, the interrupt goes on.
    frames = render._iter_frames(pole_swing, cartpole, **options)
    next(frames)
    assert multiprocessing.active_children()
    with pytest.raises(KeyboardInterrupt):
        frames.throw(KeyboardInterrupt)
    assert no_children_left()


# The OpenGL backend (fuzzyctl.outputs.gl)

def test_backend_is_headless_and_renders():
    backend = ensure_gl_backend()
    assert os.environ["MUJOCO_GL"] == backend
    assert check_rendering() == backend


def _python(code: str, **env: str | None) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    environ.update({k: v for k, v in env.items() if v is not None})
    return subprocess.run([sys.executable, "-c", code], env=environ, capture_output=True,
                          text=True, timeout=120)


def test_backend_chosen_too_late_is_explained():
    done = _python("import mujoco\nfrom fuzzyctl.outputs.gl import ensure_gl_backend\n"
                   "ensure_gl_backend()")
    assert done.returncode != 0
    assert "RenderingUnavailableError" in done.stderr
    assert "set MUJOCO_GL=egl" in done.stderr
    assert "before the first `import mujoco`" in done.stderr


def test_unset_backend_becomes_egl_and_invalid_is_refused():
    code = ("import os\nfrom fuzzyctl.outputs.gl import ensure_gl_backend\n"
            "print(ensure_gl_backend())")
    unset = _python(code)
    assert unset.returncode == 0 and unset.stdout.strip() == "egl", unset.stderr
    bogus = _python(code, MUJOCO_GL="vulkan")
    assert bogus.returncode != 0
    assert "MUJOCO_GL='vulkan' is not a MuJoCo backend" in bogus.stderr


# Multi-joint videos: every joint's error in the readout, the whole arm in the frame


@pytest.fixture(scope="module")
def jaco_run():
    """0.2 s of the shipped JACO spec (6 joints) and its model."""
    from fuzzyctl.config.spec import load_experiment
    from fuzzyctl.plants.mujoco.plant import configured_model
    from fuzzyctl.runner import rollout

    config = load_experiment("robots/jaco_arm", ("simulation.duration=0.2",))
    return rollout(config, backend="mujoco"), configured_model(config.mujoco)


def test_the_readout_of_a_multi_joint_run_lists_every_joint_and_its_error():
    joints = (("shoulder", "rad", "N m"), ("elbow", "rad", "N m"), ("slider", "m", "N"))
    overlay = strip_overlay._Overlay(unit="rad", control_unit="N m", joints=(), width=640,
                              height=480, ghost=True, tracked=joints)
    q, y_m, u = [0.5, -1.25, 0.02], [0.25, -1.0, 0.05], [3.0, -4.0, 7.5]
    lines = overlay._table_lines(2.0, q, y_m, u, [])
    assert lines[0].split() == ["t", "=", "2.00", "s"]
    for (name, unit, control), qj, rj, uj, row in zip(joints, q, y_m, u, lines[2:],
                                                       strict=True):
        cells = row.split()
        assert cells[0] == name and float(cells[1]) == qj and float(cells[2]) == rj
        assert float(cells[3]) == pytest.approx(qj - rj, abs=5e-5) and cells[4] == unit
        assert row.endswith(f"{uj:+.3g} {control}")
    assert "+14.32\N{DEGREE SIGN}" in lines[2] and "\N{DEGREE SIGN}" not in lines[4]  # m
    # the error columns (not the rest of the row) are what is drawn in yellow
    a, b = overlay._error_span(lines[3])
    assert lines[3][a:b].split() == ["-0.2500", "rad", "-14.32\N{DEGREE SIGN}"]
    assert overlay._error_span(lines[1]) is None  # the header


def test_a_multi_joint_video_frames_the_whole_arm(jaco_run):
    """The fitted default camera: every corner of every arm geom, at every recorded and
    reference pose, lies inside MuJoCo's own view frustum of that camera (not a close-up
    of one link), and the arm fills a good part of the height above the text."""
    traj, model = jaco_run
    video = render._Video(traj, model, joint="joint_1", fps=FPS, width=320, height=240,
                          camera=None, ghost=True, overlay=True, plot=False,
                          reflection=False)
    camera = framing._camera_object(video._camera)
    assert isinstance(camera, mujoco.MjvCamera)
    data, scene = mujoco.MjData(model), mujoco.MjvScene(model, 2000)
    bodies = framing._arm_bodies(model, video._ghost_bodies)
    geoms = framing._visible_geoms(model, bodies)
    assert len({int(model.geom_bodyid[g]) for g in geoms}) >= 7  # base and six links
    window = video._text.top / 240
    tops = []
    for q in video._poses():
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, camera,
                               mujoco.mjtCatBit.mjCAT_ALL, scene)
        gl = scene.camera[0]
        eye, forward, up = (np.array(v) for v in (gl.pos, gl.forward, gl.up))
        right = np.cross(forward, up)
        half_h = (gl.frustum_top - gl.frustum_bottom) / 2 / gl.frustum_near
        for g in geoms:
            centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
            corners = centre + half * framing._CORNERS
            world = data.geom_xpos[g] + corners @ data.geom_xmat[g].reshape(3, 3).T
            rel = world - eye
            depth = rel @ forward
            y = rel @ up / (depth * half_h)  # normalised: -1 bottom, +1 top
            x = rel @ right / (depth * half_h * 320 / 240)
            assert np.all(np.abs(x) <= 1) and np.all(y <= 1), "an arm geom leaves the view"
            assert np.all(y >= 1 - 2 * window - 1e-6), "an arm geom is under the text"
            tops.append((y.min(), y.max()))
    low, high = min(t[0] for t in tops), max(t[1] for t in tops)
    assert (high - low) / (2 * window) > 0.6  # the arm fills the window, not a speck


def test_a_spec_camera_is_used_and_a_wrong_name_lists_the_models_cameras(cartpole):
    from fuzzyctl.config.camera import VideoConfig, model_cameras

    names = model_cameras(cartpole)
    assert names and framing.resolve_camera(cartpole, VideoConfig(camera=names[0])) == names[0]
    with pytest.raises(ConfigError, match=r"no camera 'nope' in the model \(the model's "
                       rf"cameras: {', '.join(names)}\)"):
        framing.resolve_camera(cartpole, VideoConfig(camera="nope"))
    with pytest.raises(ConfigError, match="not a camera id"):
        framing.resolve_camera(cartpole, cartpole.ncam)
    # a free camera: what is given is kept, the rest fitted
    lookat, distance, azimuth, elevation = framing.resolve_camera(
        cartpole, VideoConfig(azimuth=30.0, distance=4.0))
    assert (distance, azimuth) == (4.0, 30.0) and -90 <= elevation <= 0
    fixed = VideoConfig(lookat=(0.0, 0.0, 1.0), distance=2.0, azimuth=90.0, elevation=-10.0)
    assert framing.resolve_camera(cartpole, fixed) == ((0.0, 0.0, 1.0), 2.0, 90.0, -10.0)


def test_a_free_camera_renders_where_it_is_told(cartpole, pole_swing):
    from fuzzyctl.config.camera import VideoConfig

    near, far = (render_frames(pole_swing, cartpole, joint="pole_hinge", fps=FPS, width=W,
                               height=H, camera=VideoConfig(
                                   lookat=(0.0, 0.0, 1.0), distance=d, azimuth=90.0,
                                   elevation=-10.0), **VIEW_ONLY)[5] for d in (2.0, 8.0))
    assert mean_abs(near, far) > 5  # the distance changes the picture


@pytest.mark.parametrize(("table", "match"), [
    ({"camera": "side", "distance": 2.0}, "give one or the other"),
    ({"distance": 0.0}, r"video.distance must be finite and > 0"),
    ({"elevation": -100.0}, r"video.elevation must be in \[-90, 90\]"),
    ({"lookat": [0.0, float("nan"), 0.0]}, r"video.lookat\[1\] must be a finite number"),
    ({"fov": 45}, "unknown key video.fov"),
])
def test_bad_video_tables_are_refused(table, match):
    from fuzzyctl.config.camera import VideoConfig
    from fuzzyctl.core.data import from_data

    with pytest.raises(ConfigError, match=match):
        from_data(VideoConfig, table, where="video")


def test_a_specs_video_table_reaches_the_video_and_a_wrong_camera_is_refused_before_a_run(
        tmp_path):
    """[video] in a spec: typed into config.video, kept in config.json, checked against the
    model before the run (a wrong name lists the model's cameras), and used by the run."""
    from fuzzyctl.config.camera import VideoConfig
    from fuzzyctl.config.spec import check_run, load_experiment
    from fuzzyctl.outputs.results import load_run
    from fuzzyctl.plants.mujoco.plant import configured_model
    from fuzzyctl.runner import run_experiment

    spec = "robots/two_link_arm"
    free = load_experiment(spec, ("video.azimuth=45.0", "video.distance=3.0",
                                  "simulation.duration=0.1"))
    assert free.video == VideoConfig(azimuth=45.0, distance=3.0)
    wrong = load_experiment(spec, ('video.camera="nope"',))
    with pytest.raises(ConfigError, match=r"no camera 'nope' in the model \(the model"):
        check_run(wrong, "mujoco")
    record = run_experiment(free, backend="mujoco", out=tmp_path, fps=FPS, width=W,
                            height=H)
    assert (record.path / "video.mp4").exists()
    assert load_run(record.path).config.video == free.video  # config.json round trip
    video = render._Video(record.trajectory, configured_model(free.mujoco),
                          joint="shoulder", fps=FPS, width=W, height=H, camera=free.video,
                          **VIEW_ONLY, reflection=False)
    assert video._camera[1:3] == (3.0, 45.0)  # what the spec gave is kept
