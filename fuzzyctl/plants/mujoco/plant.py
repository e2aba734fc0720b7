"""A MuJoCo model seen as the paper's strict-feedback plant: state vector in, control out.

One joint gives the output and its rate, one actuator takes the control: an actuator on
that joint, or on a joint of a parent body (the cart-pole's force acts on the cart's slide
and reaches the pole's hinge through the cart). With a motor it must be on the joint
itself, whose velocity is the motor's back-EMF velocity. Names are resolved once, at
construction (:func:`fuzzyctl.plants.mujoco.models.joint_id`, ``actuator_id``), and every access
goes through them: nothing here writes ``qpos[1]``.

=====  ================================  =========================================
state  without a motor (Ex. 1 cart-pole)  with ``motor`` (Ex. 3 arm)
=====  ================================  =========================================
x_1    ``qpos`` of ``joint`` (rad or m)   ``qpos`` of ``joint`` (rad)
x_2    ``qvel`` of ``joint``              ``qvel`` of ``joint`` (rad/s)
x_3    --                                motor torque tau (N m), kept by the caller
u      ``ctrl`` of ``actuator``           armature voltage (V); ``ctrl`` = tau
=====  ================================  =========================================

With a motor, the torque x_3 is a Python state (:class:`fuzzyctl.plants.motor.DCMotor`), not a
MuJoCo one: the caller keeps it, advances it with :meth:`MujocoPlant.motor_step` once per
physics step and writes it to the actuator with :meth:`MujocoPlant.apply`. The actuator
then has to be a plain force actuator (no activation dynamics), or the motor would be
modelled twice.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from fuzzyctl.errors import ConfigError, ModelError
from fuzzyctl.plants.motor import DCMotor
from fuzzyctl.plants.mujoco.callback import callbacks_suspended
from fuzzyctl.plants.mujoco.models import (
    actuator_id,
    element_label,
    element_labels,
    joint_id,
    load_spec,
    model_path,
)
from fuzzyctl.plants.mujoco.variants import ModelOverrides, apply_overrides, compile_spec

if TYPE_CHECKING:  # the config module builds plants from this one: no import at run time
    from fuzzyctl.config.experiment import MujocoConfig

INTEGRATORS: dict[str, mujoco.mjtIntegrator] = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}

_JOINT_TYPES = {
    mujoco.mjtJoint.mjJNT_HINGE: "hinge",
    mujoco.mjtJoint.mjJNT_SLIDE: "slide",
    mujoco.mjtJoint.mjJNT_BALL: "ball",
    mujoco.mjtJoint.mjJNT_FREE: "free",
}
_SINGLE_DOF = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
_JOINT_TRANSMISSIONS = (mujoco.mjtTrn.mjTRN_JOINT, mujoco.mjtTrn.mjTRN_JOINTINPARENT)
#: The transmissions fuzzyctl does not support, in the MJCF's words.
_OTHER_TRANSMISSIONS = {
    mujoco.mjtTrn.mjTRN_TENDON: "a tendon (tendon=...)",
    mujoco.mjtTrn.mjTRN_SITE: "a site (site=...)",
    mujoco.mjtTrn.mjTRN_SLIDERCRANK: "a slider-crank (cranksite=...)",
    mujoco.mjtTrn.mjTRN_BODY: "a body (body=..., adhesion)",
}


def configured_model(config: MujocoConfig, model: mujoco.MjModel | None = None, *,
                     userdata: int = 0) -> mujoco.MjModel:
    """``config.model`` with ``config.overrides`` applied, the actuators a multi-joint spec
    adds and ``userdata`` more userdata slots, compiled (or a copy of ``model``), with the
    config's physics step and integrator.

    A given ``model`` is copied, not changed, and gets no overrides (it is taken as built).
    Compilation runs with the control callback suspended, so this works even inside another
    rollout's callback context.

    Raises:
        ConfigError: unknown integrator name.
        ModelError: the model cannot be found or compiled, or an override names an element
            the model does not have (the message lists those it has).
    """
    if config.integrator not in INTEGRATORS:
        raise ConfigError(
            f"unknown mujoco.integrator {config.integrator!r}; use one of {list(INTEGRATORS)}"
        )
    if model is None:
        with callbacks_suspended():
            spec = add_joint_actuators(apply_overrides(load_spec(config.model),
                                                       config.overrides), config)
            spec.nuserdata = spec.nuserdata + int(userdata)
            try:
                model = compile_spec(spec)
            except ModelError as error:  # name the file (and the overrides) it came from
                cause = error.__cause__ if error.__cause__ is not None else error
                changed = ("" if config.overrides.empty else
                           f" with mujoco.overrides ({config.overrides.summary()})")
                raise ModelError(f"MuJoCo cannot compile {model_path(config.model)}{changed}: "
                                 f"{cause}") from error
    else:
        model = copy.copy(model)
    model.opt.timestep = config.physics_step
    model.opt.integrator = INTEGRATORS[config.integrator]
    return model


def add_joint_actuators(spec: mujoco.MjSpec, config: MujocoConfig) -> mujoco.MjSpec:
    """Add a ``<motor>`` for every joint of a multi-joint spec that names no actuator
    (:class:`~fuzzyctl.config.experiment.JointConfig`): on the joint itself, named
    ``<joint>_fuzzyctl``, with the joint's gear (default 1) and ctrlrange (default none).
    Returns ``spec``, changed in place (a one-joint config leaves it as it is).

    Raises:
        ModelError: the joint does not exist (the model's joints listed), or an actuator
            of the added name already does.
    """
    added = [j for j in config.joints if j.added]
    if not added:
        return spec
    names = {j.name for j in spec.joints}
    actuators = {a.name for a in spec.actuators}
    for joint in added:
        if joint.name not in names:
            raise ModelError(f"mujoco.joints: no joint {joint.name!r} in {config.model}; its "
                             f"joints: {sorted(n for n in names if n)}")
        if joint.actuator_name in actuators:
            raise ModelError(f"joint {joint.name!r} names no actuator, but the model already "
                             f"has one called {joint.actuator_name!r}; name it (actuator = "
                             f"\"{joint.actuator_name}\") or rename it")
        act = spec.add_actuator()
        act.name, act.target = joint.actuator_name, joint.name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gear = [1.0 if joint.gear is None else float(joint.gear), 0, 0, 0, 0, 0]
        if joint.ctrlrange is not None:
            act.ctrlrange = [float(v) for v in joint.ctrlrange]
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        else:
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    return spec


def variant_config(config: MujocoConfig, overrides: ModelOverrides) -> MujocoConfig:
    """``config`` whose model is changed by ``overrides`` (they replace any it had)."""
    return dataclasses.replace(config, overrides=overrides)


def build_variant_model(config: MujocoConfig, overrides: ModelOverrides) -> mujoco.MjModel:
    """``config.model`` with ``overrides`` applied, compiled and configured: ready for
    ``rollout_mujoco(..., model=...)`` (or run ``variant_config(config, overrides)``)."""
    return configured_model(variant_config(config, overrides))


def single_dof_joint(model: mujoco.MjModel, joint: str) -> int:
    """The id of ``joint``, which must be a hinge or a slide.

    Raises:
        ModelError: no such joint (the model's listed), or a ball or free joint (the
            model's hinges and slides listed).
    """
    jid = joint_id(model, joint)
    kind = mujoco.mjtJoint(int(model.jnt_type[jid]))
    if kind not in _SINGLE_DOF:
        usable = [
            label
            for i, label in enumerate(element_labels(model, mujoco.mjtObj.mjOBJ_JOINT,
                                                     model.njnt))
            if mujoco.mjtJoint(int(model.jnt_type[i])) in _SINGLE_DOF
        ]
        raise ModelError(
            f"joint {joint!r} is a {_JOINT_TYPES.get(kind, kind)} joint; x_1 needs a "
            f"single-degree-of-freedom hinge or slide joint; the model's are {usable}"
        )
    return jid


class MujocoPlant:
    """One hinge/slide joint and the actuator driving it, optionally behind a DC motor.

    Attributes:
        model: the MjModel (its step and integrator are the caller's business; see
            :meth:`from_config`).
        joint, actuator: the names, as given.
        motor: the Python motor layer, or None.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        joint: str,
        actuator: str,
        motor: DCMotor | None = None,
    ) -> None:
        self.model = model
        self.joint, self.actuator, self.motor = joint, actuator, motor
        self._joint = single_dof_joint(model, joint)
        self._actuator = actuator_id(model, actuator)
        transmission = mujoco.mjtTrn(int(model.actuator_trntype[self._actuator]))
        target = int(model.actuator_trnid[self._actuator, 0])
        if not self._reaches(transmission, target, direct=motor is not None):
            need = (
                f"joint {joint!r} itself (the motor's back-EMF is that joint's velocity)"
                if motor is not None
                else f"joint {joint!r} or a joint of one of its parent bodies"
            )
            usable = [
                label
                for i, label in enumerate(element_labels(model, mujoco.mjtObj.mjOBJ_ACTUATOR,
                                                         model.nu))
                if self._reaches(
                    mujoco.mjtTrn(int(model.actuator_trntype[i])),
                    int(model.actuator_trnid[i, 0]),
                    direct=motor is not None,
                )
            ]
            choose = (f"the actuators that do: {usable}" if usable else
                      "no actuator of this model does; add one (<motor joint=...>)")
            if transmission not in _JOINT_TRANSMISSIONS:
                raise ModelError(
                    f"actuator {actuator!r} acts through "
                    f"{_OTHER_TRANSMISSIONS.get(transmission, transmission.name)}, which "
                    "fuzzyctl does not support: use an actuator on a joint (joint=... in the "
                    f"MJCF) that drives {need}; {choose}"
                )
            target_name = element_label(model, mujoco.mjtObj.mjOBJ_JOINT, target)
            raise ModelError(
                f"actuator {actuator!r} drives joint {target_name!r}; the actuator must drive "
                f"{need}; {choose}"
            )
        dyntype = mujoco.mjtDyn(int(model.actuator_dyntype[self._actuator]))
        if motor is not None and dyntype != mujoco.mjtDyn.mjDYN_NONE:
            raise ModelError(
                f"actuator {actuator!r} has its own dynamics ({dyntype.name}); the Python motor "
                'layer needs a plain force actuator (<motor joint=... gear="1"/>), or drop '
                "mujoco.motor to use the model's actuator as it is"
            )
        self._qpos = int(model.jnt_qposadr[self._joint])
        self._qvel = int(model.jnt_dofadr[self._joint])
        self._ctrl = int(model.actuator_ctrladr[self._actuator])

    def _reaches(self, transmission: mujoco.mjtTrn, target: int, *, direct: bool) -> bool:
        """Whether a joint transmission on joint ``target`` drives our joint: it is the joint
        itself, or (``direct`` False) a joint of its body or of a parent body, as the cart's
        slide drives the pole's hinge in the cart-pole."""
        if transmission not in _JOINT_TRANSMISSIONS:
            return False
        if target == self._joint:
            return True
        if direct:
            return False
        body = int(self.model.jnt_bodyid[self._joint])
        actuated = int(self.model.jnt_bodyid[target])
        while body > 0:  # up the tree to the world body

            if body == actuated:
                return True
            body = int(self.model.body_parentid[body])
        return False

    @classmethod
    def from_config(cls, config: MujocoConfig, model: mujoco.MjModel | None = None
                    ) -> MujocoPlant | JointsPlant:
        """The plant of a ``[mujoco]`` table, on :func:`configured_model` (``model`` copied):
        a :class:`JointsPlant` for a multi-joint spec."""
        if config.multi:
            return JointsPlant(configured_model(config, model),
                               joints=[j.name for j in config.joints],
                               actuators=[j.actuator_name for j in config.joints],
                               motors=[j.motor for j in config.joints])
        return cls(
            configured_model(config, model),
            joint=config.joint,
            actuator=config.actuator,
            motor=config.motor,
        )

    @property
    def order(self) -> int:
        """n: 2 (position, velocity), or 3 with the motor torque."""
        return 2 if self.motor is None else 3

    @property
    def indices(self) -> tuple[int, int, int]:
        """(qpos address, qvel address, ctrl index) of the joint and the actuator."""
        return self._qpos, self._qvel, self._ctrl

    @property
    def joint_id(self) -> int:
        """The controlled joint's id."""
        return self._joint

    @property
    def actuator_id(self) -> int:
        """The actuator's id (its row of ``data.actuator_force``)."""
        return self._actuator

    @property
    def timestep(self) -> float:
        """The model's physics step h (s)."""
        return float(self.model.opt.timestep)

    def joint_position(self, data: mujoco.MjData) -> float:
        return float(data.qpos[self._qpos])

    def joint_velocity(self, data: mujoco.MjData) -> float:
        return float(data.qvel[self._qvel])

    def command(self, data: mujoco.MjData) -> float:
        """The actuator's current ``ctrl`` (u, or the motor torque)."""
        return float(data.ctrl[self._ctrl])

    def state(self, data: mujoco.MjData, motor_torque: float | None = None) -> np.ndarray:
        """x = (x_1, x_2) or, with a motor, (x_1, x_2, motor_torque).

        Raises:
            ConfigError: a motor plant without ``motor_torque``.
        """
        if self.motor is None:
            return np.array([self.joint_position(data), self.joint_velocity(data)])
        if motor_torque is None:
            raise ConfigError("this plant has a motor: state() needs motor_torque (x_3, N m)")
        return np.array([self.joint_position(data), self.joint_velocity(data), motor_torque])

    def set_state(self, data: mujoco.MjData, x0: np.ndarray) -> None:
        """Reset ``data`` (``mj_resetData``: every other joint at ``qpos0``, zero velocities,
        activations and controls, time 0), set the joint to x0[0], x0[1] and, with a motor,
        the actuator to the torque x0[2]; then ``mj_forward``.

        The forward pass runs with the control callback suspended, so no callback (ours or
        anybody's) sees this half-set state. The caller keeps x0[2] as its motor state.

        Raises:
            ConfigError: x0 does not have :attr:`order` finite entries.
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.order,) or not np.all(np.isfinite(x0)):
            names = "(x_1, x_2)" if self.motor is None else "(x_1, x_2, motor torque)"
            raise ConfigError(
                f"x0 must be {self.order} finite numbers {names} for this plant, got {x0}"
            )
        mujoco.mj_resetData(self.model, data)
        data.qpos[self._qpos] = x0[0]
        data.qvel[self._qvel] = x0[1]
        if self.motor is not None:
            data.ctrl[self._ctrl] = x0[2]
        with callbacks_suspended():
            mujoco.mj_forward(self.model, data)

    def apply(self, data: mujoco.MjData, command: float) -> None:
        """Write the actuator command: u (force / torque), or the motor torque x_3."""
        data.ctrl[self._ctrl] = command

    def motor_step(self, data: mujoco.MjData, *, torque: float, voltage: float) -> float:
        """The motor torque one physics step later (exact for the voltage and the joint
        velocity held at their values now; :meth:`DCMotor.step`).

        MuJoCo's own dcmotor is ``actearly``: the torque to apply during the step is this
        end-of-step value (see :mod:`fuzzyctl.plants.motor`).

        Raises:
            ConfigError: the plant has no motor.
        """
        if self.motor is None:
            raise ConfigError("this plant has no motor (mujoco.motor is not set)")
        return self.motor.step(
            torque=torque, voltage=voltage, velocity=self.joint_velocity(data), dt=self.timestep
        )


class JointsPlant:
    """N hinge/slide joints of one model, each with the actuator that drives it directly:
    the plant of a decentralised controller (:mod:`fuzzyctl.laws.decentralised`).

    Joint j is a :class:`MujocoPlant` of its own (state x^j = (q_j, q_j'[, tau_j]), its
    optional motor); the stacked state is x = (x^1, ..., x^N) and u = (u_1, ..., u_N).
    Every joint not in the list is passive: the run leaves the ctrl of its actuators at 0.

    Raises:
        ConfigError: a joint or an actuator named twice, lists of different lengths.
        ModelError: a joint that is not a hinge or slide (ball, free), an actuator that
            does not drive its joint itself (one driving a joint outside the list, or
            another joint of the list), or one acting through a tendon or site.
    """

    def __init__(self, model: mujoco.MjModel, *, joints: Sequence[str],
                 actuators: Sequence[str],
                 motors: Sequence[DCMotor | None] | None = None) -> None:
        motors = tuple(motors) if motors is not None else (None,) * len(joints)
        if not len(joints) == len(actuators) == len(motors):
            raise ConfigError(f"{len(joints)} joints, {len(actuators)} actuators and "
                              f"{len(motors)} motors: give one actuator (and motor) per joint")
        if not joints:
            raise ConfigError("the joint list is empty: name at least one hinge or slide")
        for kind, names in (("joint", joints), ("actuator", actuators)):
            seen: dict[str, int] = {}
            for i, name in enumerate(names):
                if name in seen:
                    raise ConfigError(f"{kind} {name!r} is named twice in the joint list "
                                      f"(entries {seen[name] + 1} and {i + 1}); each joint "
                                      "is one chain with its own actuator")
                seen[name] = i
        ids = {single_dof_joint(model, name): name for name in joints}  # else ModelError
        for joint, actuator in zip(joints, actuators, strict=True):
            aid = actuator_id(model, actuator)
            transmission = mujoco.mjtTrn(int(model.actuator_trntype[aid]))
            target = int(model.actuator_trnid[aid, 0])
            if transmission in _JOINT_TRANSMISSIONS and target != joint_id(model, joint):
                target_name = element_label(model, mujoco.mjtObj.mjOBJ_JOINT, target)
                where = (f"joint {ids[target]!r}, listed with another actuator"
                         if target in ids else
                         f"joint {target_name!r}, which is not in the joint list "
                         f"{list(joints)}")
                raise ModelError(
                    f"actuator {actuator!r} (listed for joint {joint!r}) drives {where}; in a "
                    "decentralised controller each joint's actuator drives that joint itself")
        self.model = model
        self.plants = tuple(MujocoPlant(model, joint=j, actuator=a, motor=m)
                            for j, a, m in zip(joints, actuators, motors, strict=True))
        self.joints, self.actuators, self.motors = tuple(joints), tuple(actuators), motors

    @property
    def n_joints(self) -> int:
        return len(self.plants)

    @property
    def orders(self) -> tuple[int, ...]:
        return tuple(p.order for p in self.plants)

    @property
    def order(self) -> int:
        """The stacked state's length, sum of n_j."""
        return sum(self.orders)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def split(self, x: np.ndarray) -> list[np.ndarray]:
        """The stacked x as each joint's x^j."""
        ends = np.cumsum([0, *self.orders])
        return [np.asarray(x, dtype=float)[lo:hi] for lo, hi in zip(ends[:-1], ends[1:],
                                                                    strict=True)]

    def set_state(self, data: mujoco.MjData, x0: np.ndarray) -> None:
        """``mj_resetData``, every listed joint at its x^j (the others at ``qpos0``, at
        rest), the motors' torques into their ctrl; then ``mj_forward`` with no callback.

        Raises:
            ConfigError: x0 does not have :attr:`order` finite entries.
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.order,) or not np.all(np.isfinite(x0)):
            raise ConfigError(
                f"x0 must be {self.order} finite numbers, each joint's (q, q'[, motor "
                f"torque]) in turn (orders {self.orders} for {list(self.joints)}), got {x0}")
        mujoco.mj_resetData(self.model, data)
        for plant, xj in zip(self.plants, self.split(x0), strict=True):
            qpos, qvel, ctrl = plant.indices
            data.qpos[qpos], data.qvel[qvel] = xj[0], xj[1]
            if plant.motor is not None:
                data.ctrl[ctrl] = xj[2]
        with callbacks_suspended():
            mujoco.mj_forward(self.model, data)

    def state(self, data: mujoco.MjData, torques: Sequence[float]) -> np.ndarray:
        """The stacked x; ``torques``: each joint's motor torque (ignored without a motor)."""
        return np.concatenate([p.state(data, tau if p.motor is not None else None)
                               for p, tau in zip(self.plants, torques, strict=True)])
