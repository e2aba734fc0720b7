"""fuzzyctl: adaptive fuzzy backstepping control (Ho, Wong & Rad 2008) with a MuJoCo testbed.

Importing fuzzyctl changes no environment variable. To render videos from your own
script, select MuJoCo's off-screen backend before anything imports ``mujoco``
(``MUJOCO_GL=egl`` in the environment, or :func:`fuzzyctl.gl.ensure_gl_backend` first);
the ``fuzzyctl`` command and :mod:`fuzzyctl.render` do it themselves.
"""

__version__ = "0.1.0"
