"""Closed-loop rollouts on MuJoCo: two engines, one compiled sample step.

Both engines run the same compiled step (:mod:`fuzzyctl.sim.loop`: measurement, law,
adaptive update, motor, actuation) at every physics step, so their trajectories are equal
bit for bit (tests/test_mujoco_engines.py):

* ``engine="compiled"`` (the default): a numba loop that calls MuJoCo's C ``mj_step``
  directly (linked from the ``libmujoco`` beside the Python bindings): no Python per
  physics step; it releases the GIL.
* ``engine="callback"``: a Python loop, with the controller inside
  ``mjcb_control`` (installed through :func:`fuzzyctl.plants.mujoco.callback.control_callback`), the
  testbed's reference design; it also runs laws written in Python.

Equivalence with :func:`fuzzyctl.sim.analytic.simulate` in mode "zoh" with the same step: with
u held, MuJoCo's RK4 integrates the same ODE as the analytic RK4, the motor included, so
the cart-pole and the arm agree to round-off (tests/test_mujoco_rollout.py measures it).

The modules, each importing only those above it:

* :mod:`~fuzzyctl.sim.mujoco.stages`: what happens in one physics step: the sample step,
  the step's context (``_UD_*`` slots) and the kernels of MuJoCo's later calls in it
  (``law_at = "stages"`` included);
* :mod:`~fuzzyctl.sim.mujoco.native`: libmujoco's functions for compiled code, and the
  compiled engine's ``mjcb_control``;
* :mod:`~fuzzyctl.sim.mujoco.physics`: the physics log, MuJoCo's warnings, the model's
  bounds on qpos;
* :mod:`~fuzzyctl.sim.mujoco.plan`: :class:`MujocoSettings`, each joint's parts and plan;
* :mod:`~fuzzyctl.sim.mujoco.callback_engine`: the callback engine;
* :mod:`~fuzzyctl.sim.mujoco.compiled`: the joint tables and the compiled engine's loop;
* :mod:`~fuzzyctl.sim.mujoco.run`: :class:`MujocoRun` and :func:`simulate_mujoco`.
"""

from fuzzyctl.sim.mujoco.native import CompiledEngineUnavailableError
from fuzzyctl.sim.mujoco.physics import PhysicsLog
from fuzzyctl.sim.mujoco.plan import Joints, MujocoSettings, actuator_torque_range
from fuzzyctl.sim.mujoco.run import (
    ENGINES,
    CallbackNotCalledError,
    MujocoRun,
    StepObserver,
    simulate_mujoco,
)
from fuzzyctl.sim.mujoco.stages import userdata_needed

__all__ = [
    "ENGINES",
    "CallbackNotCalledError",
    "CompiledEngineUnavailableError",
    "Joints",
    "MujocoRun",
    "MujocoSettings",
    "PhysicsLog",
    "StepObserver",
    "actuator_torque_range",
    "simulate_mujoco",
    "userdata_needed",
]
