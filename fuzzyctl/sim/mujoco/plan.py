"""A run's parts before it starts: its settings, one plant, law, reference and settings
per joint, each joint's plan and bounds, and the run's metadata of its joints."""

from __future__ import annotations

import copy
import dataclasses
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import NamedTuple

import mujoco
import numpy as np

from fuzzyctl.core.reference import SineSum, Waypoints
from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.decentralised import DecentralisedAFBC
from fuzzyctl.laws.kernel import compiled_kernel
from fuzzyctl.laws.protocol import ControlLaw
from fuzzyctl.plants.mujoco.bounds import actuator_ctrl_limits, model_bounds
from fuzzyctl.plants.mujoco.plant import JointsPlant, MujocoPlant
from fuzzyctl.sim import loop
from fuzzyctl.sim.disturbance import Disturbance, body_resolver, pack
from fuzzyctl.sim.mujoco.native import _NATIVE_LOCK
from fuzzyctl.sim.settings import Settings, whole_steps


class Joints(NamedTuple):
    """The controlled joints of a run, each with its own loop (one entry per joint): the
    single-joint plant, compiled law, plan, state and log, and the joint's qpos / qvel /
    ctrl / actuator indices as arrays the compiled loop indexes by joint."""

    plants: tuple[MujocoPlant, ...]
    kernels: tuple
    plans: tuple[loop.LoopPlan, ...]
    sts: tuple[loop.LoopState, ...]
    logs: tuple[loop.Log, ...]
    jq: np.ndarray
    jv: np.ndarray
    ic: np.ndarray
    actuators: np.ndarray


def legacy_input(disturbance: SineSum) -> tuple[Disturbance, ...]:
    """``mujoco.input_disturbance`` (a sine sum) as a periodic input disturbance."""
    if not disturbance.amplitudes:
        return ()
    return (Disturbance(kind="periodic", entry="input", amplitudes=disturbance.amplitudes,
                        frequencies=disturbance.frequencies, phases=disturbance.phases,
                        offset=disturbance.offset),)


@dataclass(frozen=True, kw_only=True)
class MujocoSettings(Settings):
    """How a closed loop runs on MuJoCo: :class:`fuzzyctl.sim.settings.Settings` (the
    step h and the integrator are the model's; ``control_period`` and ``noise_period``
    whole numbers of its steps) and

    Attributes:
        input_disturbance: added to u in the actuator: to the force without a motor, to
            the armature voltage with one (Ex. 1: 0.01 sin 5t N on the cart); a periodic
            input disturbance.
        bounds: the joints' bounds (:func:`fuzzyctl.plants.mujoco.bounds.model_bounds`
            data); the run stops when a joint leaves them. None: derived from the model.
    """

    input_disturbance: SineSum = field(default_factory=SineSum)
    bounds: dict | None = None


def actuator_torque_range(model: mujoco.MjModel, actuator: int) -> tuple[float, float]:
    """The motor torque (the ctrl of its torque actuator) that MuJoCo applies unclamped:
    the intersection of the actuator's ctrl limits
    (:func:`fuzzyctl.plants.mujoco.bounds.actuator_ctrl_limits`). The motor state is kept
    inside it, so what the law measures (x_3) is what MuJoCo applies."""
    low, high = -np.inf, np.inf
    for lo, hi in actuator_ctrl_limits(model, actuator).values():
        low, high = max(low, lo), min(high, hi)
    return low, high


def _plan(plant: MujocoPlant, law: ControlLaw, reference: SineSum | Waypoints,
          settings: MujocoSettings, seed: int) -> loop.LoopPlan:
    """Check the law fits the plant, turn the periods into whole step counts.

    Raises:
        ConfigError: a law of the wrong order, or a control or noise period that is
            not a whole number of physics steps.
    """
    if law.order != plant.order:
        raise ConfigError(
            f"the law is designed for order {law.order}, the MuJoCo plant has order "
            f"{plant.order} ({'with' if plant.motor else 'without'} mujoco.motor)")
    h = plant.timestep
    substeps = 1 if settings.control_period is None else whole_steps(
        settings.control_period, h, "mujoco.control_period")
    if settings.law_at == "stages" and substeps != 1:
        raise ConfigError(
            f"simulation.law_at = 'stages' runs the law at every RK4 stage of every physics "
            f"step: mujoco.control_period must be unset (or the step {h}), got "
            f"{settings.control_period}; a control period is law_at = 'steps'")
    noise_steps = substeps if settings.noise_period is None else whole_steps(
        settings.noise_period, h, "simulation.noise_period")
    steps = int(round(settings.duration / h))
    bound = np.broadcast_to(np.asarray(settings.state_bound, dtype=float), (plant.order,))
    return loop.LoopPlan(
        h=h, steps=steps, substeps=substeps, noise_steps=noise_steps,
        control_bound=float(settings.control_bound), state_bound=np.array(bound, dtype=float),
        reference=reference.reference_kernel(),
        disturbances=pack(settings.disturbances, h=h, steps=steps, seed=seed,
                          order=plant.order, body_id=body_resolver(plant.model),
                          noise_variance=settings.noise_variance, noise_steps=noise_steps,
                          extra=legacy_input(settings.input_disturbance)),
        motor=(plant.motor.kernel(h, actuator_torque_range(plant.model, plant.actuator_id))
               if plant.motor is not None else np.zeros(0)),
        control_limit=settings.limit)


def _joint_parts(plant, law, reference, settings) -> tuple[tuple, tuple, tuple, tuple, tuple]:
    """(plants, laws, kernels, references, settings), one entry per joint.

    Raises:
        ConfigError: a JointsPlant without a DecentralisedAFBC of as many joints, or
            references / settings that are not one per joint, or of unequal durations.
    """
    if not isinstance(plant, JointsPlant):
        if isinstance(law, DecentralisedAFBC):
            raise ConfigError("a DecentralisedAFBC runs on a JointsPlant (one law per joint), "
                              "not on a single-joint MujocoPlant")
        return (plant,), (law,), (compiled_kernel(law),), (reference,), (settings,)
    n = plant.n_joints
    joint_laws = getattr(law, "laws", None)
    if not isinstance(joint_laws, tuple) or len(joint_laws) != n:
        raise ConfigError(f"a plant of {n} joints ({', '.join(plant.joints)}) needs a "
                          f"law of {n} joints (a DecentralisedAFBC, or a Python law with "
                          f"one JointShape per joint), got {type(law).__name__}"
                          + (f" of {len(joint_laws)}" if isinstance(joint_laws, tuple)
                             else ""))
    for j, (p, lw) in enumerate(zip(plant.plants, joint_laws, strict=True)):
        if lw.order != p.order:
            raise ConfigError(f"joint {j + 1} ({p.joint!r}) has order {p.order} "
                              f"({'with' if p.motor else 'without'} a motor), its law "
                              f"{lw.order}")
    references = ((reference,) * n if isinstance(reference, SineSum | Waypoints)
                  else tuple(reference))
    if len(references) != n:
        raise ConfigError(f"{len(references)} references for {n} joints: give one per joint")
    if isinstance(settings, MujocoSettings):
        bound = np.asarray(settings.state_bound, dtype=float)
        split = plant.split(bound) if bound.shape == (plant.order,) else [bound] * n
        per_joint = tuple(dataclasses.replace(
            settings, seed=int(settings.seed) + j,
            state_bound=tuple(float(v) for v in np.atleast_1d(split[j])))
            for j in range(n))
    else:
        per_joint = tuple(settings)
        if len(per_joint) != n:
            raise ConfigError(f"{len(per_joint)} settings for {n} joints: give one for all "
                              "or one per joint")
        durations = {s.duration for s in per_joint}
        if len(durations) > 1:
            raise ConfigError(f"the joints' settings have different durations {durations}: "
                              "one run has one horizon")
    kernels = law.kernels() if isinstance(law, DecentralisedAFBC) else (None,) * n
    return plant.plants, joint_laws, kernels, references, per_joint


def _joint_bounds(plant: MujocoPlant, settings: MujocoSettings, plan: loop.LoopPlan,
                  held: tuple[int, ...] = ()) -> dict:
    """The verdict's bounds of one joint's run, with where its motor saturates; ``held``:
    the joints of a multi-joint run (bounded by their ranges, no tip bound)."""
    bounds = settings.bounds if settings.bounds is not None else _model_bounds(plant, held)
    if plant.motor is not None:  # where the motor saturates (verdict: saturation fraction)
        volts, t_low, t_high = (float(v) for v in plan.motor[3:6])
        bounds = bounds | {"motor": {
            "voltage_limit": volts if np.isfinite(volts) else None,
            "torque_range": [v if np.isfinite(v) else None for v in (t_low, t_high)]}}
    return bounds


def _joints_meta(plants, laws, per_joint, plans, bounds) -> dict:
    """meta["joints"]: each joint's names, columns (states: of x and z, adaptive) and
    bounds, for :meth:`fuzzyctl.sim.trajectory.Trajectory.joint`."""
    out, x_at, a_at = [], 0, 0
    for p, lw, s, pl, b in zip(plants, laws, per_joint, plans, bounds, strict=True):
        size = lw.initial_adaptive_state().shape[0]
        out.append({
            "joint": p.joint, "actuator": p.actuator, "motor": p.motor is not None,
            "states": [x_at, x_at + p.order], "adaptive": [a_at, a_at + size],
            "control_period": pl.substeps * pl.h, "noise_period": pl.noise_steps * pl.h,
            "control_limit": s.control_limit, "seed": int(s.seed), "bounds": b})
        x_at, a_at = x_at + p.order, a_at + size
    return {"joints": out, "joint": [p.joint for p in plants],
            "actuator": [p.actuator for p in plants]}


_BOUNDS: OrderedDict[tuple, tuple[mujoco.MjModel, dict]] = OrderedDict()
_BOUNDS_KEPT = 32


def _model_bounds(plant: MujocoPlant, held: tuple[int, ...] = ()) -> dict:
    """:func:`fuzzyctl.plants.mujoco.bounds.model_bounds` of the plant, once per model (a
    sweep reuses the per-process model; ~120 mj_forward calls otherwise at every run). A
    copy: callers may add to it."""
    key = (plant.model._address, plant.joint_id, plant.actuator_id, plant.motor is not None,
           held)
    with _NATIVE_LOCK:
        hit = _BOUNDS.get(key)
        if hit is not None and hit[0] is plant.model:  # the same, still living model
            _BOUNDS.move_to_end(key)
            return copy.deepcopy(hit[1])
    bounds = model_bounds(plant.model, plant.joint_id, plant.actuator_id,
                          motor=plant.motor is not None, held=held)
    with _NATIVE_LOCK:
        _BOUNDS[key] = (plant.model, bounds)  # the model kept alive: its address stays its
        while len(_BOUNDS) > _BOUNDS_KEPT:
            _BOUNDS.popitem(last=False)
    return copy.deepcopy(bounds)
