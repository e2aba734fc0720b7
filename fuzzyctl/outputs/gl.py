"""The one module that touches ``MUJOCO_GL``: choosing and checking MuJoCo's OpenGL backend.

MuJoCo's Python bindings pick their OpenGL backend once, when ``mujoco`` is first imported,
from the environment variable ``MUJOCO_GL``. Unset (or ``glfw``/``glx``), they use GLFW,
which needs a display: on a headless machine every ``mujoco.Renderer`` then fails with
"an OpenGL platform library has not been loaded into this process". ``egl`` renders with
no display and no GPU (Mesa's llvmpipe software rasteriser); ``osmesa`` is the older
software fallback.

Usage: call :func:`ensure_gl_backend` before anything imports ``mujoco``. It sets
``MUJOCO_GL=egl`` when the variable is unset and leaves an explicit choice alone::

    from fuzzyctl.outputs.gl import ensure_gl_backend
    ensure_gl_backend()
    import mujoco

``fuzzyctl.outputs.render`` does this itself at import, and ``tests/conftest.py`` does it for the
test process. If ``mujoco`` was already imported with a backend that cannot render here
(GLFW with no display, or rendering disabled), changing the variable has no effect any
more, so :func:`ensure_gl_backend` raises :class:`RenderingUnavailableError` saying so.
:func:`check_rendering` goes further: it opens a tiny offscreen renderer and raises the
same error, naming the fix, when no OpenGL context can be made.

What each backend needs (Debian/Ubuntu package names; PyOpenGL comes with ``mujoco``):

* ``egl``: ``libegl1`` (the GLVND ``libEGL.so.1``), ``libegl-mesa0`` (Mesa's EGL vendor
  library) and ``libgl1-mesa-dri`` (the llvmpipe/swrast driver), plus ``libopengl0``.
* ``osmesa``: ``libosmesa6``.
* ``glfw``/``glx``: a running X server or ``xvfb-run``, and ``libglx-mesa0``.

Environment variables read: ``MUJOCO_GL`` (set here when unset), ``PYOPENGL_PLATFORM``
(``mujoco.egl`` sets it to ``egl`` itself; any other value breaks EGL), ``DISPLAY`` and
``WAYLAND_DISPLAY`` (whether GLFW can work).
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from collections.abc import Mapping
from typing import TYPE_CHECKING

from fuzzyctl.errors import FuzzyctlError

if TYPE_CHECKING:
    import mujoco

ENV_VAR = "MUJOCO_GL"
DEFAULT_BACKEND = "egl"
HEADLESS_BACKENDS = ("egl", "osmesa")
_DISABLED = ("disable", "disabled", "off", "false", "0")
_DISPLAY_BACKENDS = ("", "enable", "enabled", "on", "true", "1", "glfw", "glx")
_VALID = HEADLESS_BACKENDS + _DISABLED + _DISPLAY_BACKENDS
_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}
_FIX = {
    "egl": "install libegl1, libegl-mesa0, libgl1-mesa-dri and libopengl0 "
           "(apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0)",
    "osmesa": "install libosmesa6 (apt-get install libosmesa6), or use MUJOCO_GL=egl",
}
_SET_EARLY = (
    "set MUJOCO_GL=egl in the environment (export MUJOCO_GL=egl), or call "
    "fuzzyctl.outputs.gl.ensure_gl_backend() before the first `import mujoco`"
)


class RenderingUnavailableError(FuzzyctlError, RuntimeError):
    """MuJoCo cannot render offscreen in this process; the message says how to fix it."""


def has_display(environ: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """True where a window can open: macOS and Windows always, elsewhere when ``DISPLAY``
    (X11) or ``WAYLAND_DISPLAY`` is set."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if platform == "darwin" or platform.startswith("win"):
        return True
    return bool(environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"))


def viewer_environment() -> dict[str, str]:
    """The environment for a process that opens MuJoCo's interactive viewer: GLFW (a
    window) instead of the headless backend this process chose, which the viewer's window
    context cannot share (MuJoCo's viewer crashes on a GLFW window under ``MUJOCO_GL=egl``)."""
    environ = dict(os.environ)
    environ[ENV_VAR] = "glfw"
    environ.pop("PYOPENGL_PLATFORM", None)
    return environ


def _requested() -> str:
    return os.environ.get(ENV_VAR, "").strip().lower()


def active_backend() -> str | None:
    """The backend the imported ``mujoco`` uses: ``egl``, ``osmesa``, ``glfw``, ``disabled``,
    ``missing`` (its import failed), or None when ``mujoco`` is not imported yet."""
    if "mujoco" not in sys.modules:
        return None
    gl_context = sys.modules.get("mujoco.rendering.classic.gl_context")
    context = getattr(gl_context, "GLContext", None) if gl_context else None
    if context is None:
        chosen = getattr(gl_context, "_MUJOCO_GL", _requested()) if gl_context else _requested()
        return "disabled" if chosen in _DISABLED else "missing"
    module = getattr(context, "__module__", "")
    if module.startswith("mujoco."):
        name = module.split(".")[1]
        if name in ("egl", "osmesa", "glfw", "cgl", "wgl"):
            return name
    return "missing"


def ensure_gl_backend(default: str = DEFAULT_BACKEND) -> str:
    """Make MuJoCo render headless: set ``MUJOCO_GL=default`` if unset, before ``mujoco`` loads.

    Call it before the first ``import mujoco`` of the process; later calls are harmless.

    Returns:
        The backend that ``mujoco`` uses (or will use once imported).

    Raises:
        RenderingUnavailableError: ``MUJOCO_GL`` has a value MuJoCo rejects; or its headless
            backend's system library is missing (so importing ``mujoco`` would fail); or
            ``mujoco`` was already imported with a backend that cannot render here (GLFW with
            no display, rendering disabled, a backend whose import failed).
    """
    if default not in HEADLESS_BACKENDS:
        raise ValueError(f"default backend must be one of {HEADLESS_BACKENDS}, got {default!r}")
    active = active_backend()
    if active is None:
        requested = _requested()
        if requested not in _VALID:
            raise RenderingUnavailableError(
                f"MUJOCO_GL={os.environ[ENV_VAR]!r} is not a MuJoCo backend; use one of "
                f"{HEADLESS_BACKENDS} (headless) or glfw (needs a display)"
            )
        if not requested:
            os.environ[ENV_VAR] = requested = default
        library = _LIBRARIES.get(requested)
        if library and ctypes.util.find_library(library) is None:
            raise RenderingUnavailableError(
                f"MUJOCO_GL={requested} needs the system library lib{library}, which is not "
                f"installed: {_FIX[requested]}"
            )
        return requested
    if active in HEADLESS_BACKENDS or active in ("cgl", "wgl"):
        return active
    if active == "glfw" and has_display():
        return active
    how = {
        "glfw": "so it uses GLFW, which needs a display, and DISPLAY is not set",
        "disabled": "with rendering disabled",
        "missing": "and its OpenGL backend failed to load",
    }[active]
    gl_context = sys.modules.get("mujoco.rendering.classic.gl_context")
    then = getattr(gl_context, "_MUJOCO_GL", None) or "<unset>"
    raise RenderingUnavailableError(
        f"mujoco was imported with MUJOCO_GL={then!r} "
        f"{how}; the backend cannot change after import: {_SET_EARLY}"
    )


def _explain(error: BaseException) -> RenderingUnavailableError:
    backend = active_backend() or _requested() or "glfw"
    if backend in HEADLESS_BACKENDS:
        fix = f"{_FIX[backend]}; or try MUJOCO_GL={'osmesa' if backend == 'egl' else 'egl'}"
    elif backend == "glfw" and not has_display():
        fix = f"there is no display for GLFW: {_SET_EARLY}"
    else:
        fix = f"{_SET_EARLY}; on Debian {_FIX['egl']}"
    return RenderingUnavailableError(
        f"MuJoCo cannot create an OpenGL context (backend {backend}): "
        f"{type(error).__name__}: {error}. Fix: {fix}"
    )


def make_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """``mujoco.Renderer(model, height, width)``, with GL failures made explicit.

    Raises:
        ValueError: the size exceeds the model's offscreen buffer (MuJoCo's message names
            the ``<visual><global offwidth=... offheight=...>`` line to add).
        RenderingUnavailableError: no OpenGL context; the message names the fix.
    """
    ensure_gl_backend()
    import mujoco

    try:
        return mujoco.Renderer(model, height, width)
    except ValueError:
        raise
    except Exception as error:  # FatalError, ImportError, OpenGL errors: no context
        raise _explain(error) from error


_PROBE = """
<mujoco>
  <visual><global offwidth="16" offheight="16"/></visual>
  <worldbody>
    <light pos="0 0 1"/>
    <geom type="sphere" size="0.5" rgba="1 0 0 1"/>
  </worldbody>
</mujoco>
"""


def check_rendering() -> str:
    """Render a 16x16 test scene; return the backend used.

    Raises:
        RenderingUnavailableError: rendering is impossible here; the message names the fix
            (set ``MUJOCO_GL=egl`` before importing mujoco; install the EGL/OSMesa packages).
    """
    backend = ensure_gl_backend()
    import mujoco

    model = mujoco.MjModel.from_xml_string(_PROBE)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with make_renderer(model, 16, 16) as renderer:
        try:
            renderer.update_scene(data)
            image = renderer.render()
        except Exception as error:
            raise _explain(error) from error
    if not image.any():
        raise _explain(RuntimeError("the test render came back all black"))
    return backend
