"""Select MuJoCo's headless EGL backend before any test module imports mujoco."""

from fuzzyctl.gl import ensure_gl_backend

ensure_gl_backend()
