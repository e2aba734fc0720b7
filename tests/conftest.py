"""Select MuJoCo's headless EGL backend before any test module imports mujoco; check that
no test leaves a MuJoCo control callback installed."""

from collections.abc import Iterator

import pytest

from fuzzyctl.outputs.gl import ensure_gl_backend

ensure_gl_backend()

import mujoco  # noqa: E402  (after the backend is chosen)


@pytest.fixture(autouse=True)
def no_leaked_control_callback() -> Iterator[None]:
    """mjcb_control is process-global: a callback left installed by one test (or by the
    library) would run inside every later mj_step. Fail the test that leaks it, and
    remove it so the tests after it start clean."""
    before = mujoco.get_mjcb_control()
    yield
    leaked = mujoco.get_mjcb_control()
    mujoco.set_mjcb_control(None)
    assert before is None, f"a control callback was installed before the test: {before!r}"
    assert leaked is None, f"the test left mjcb_control installed: {leaked!r}"
