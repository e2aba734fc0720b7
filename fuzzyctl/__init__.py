"""fuzzyctl: adaptive fuzzy backstepping control (Ho, Wong & Rad 2008) with a MuJoCo testbed.

Importing fuzzyctl selects MuJoCo's off-screen EGL backend (``MUJOCO_GL=egl``) unless the
caller chose one, because MuJoCo reads that variable once, at its first import
(:mod:`fuzzyctl.gl` is the only module that touches it).
"""

import contextlib

from fuzzyctl.gl import RenderingUnavailableError, ensure_gl_backend

with contextlib.suppress(RenderingUnavailableError):
    ensure_gl_backend()

__version__ = "0.1.0"
