"""A one-joint design derived from the compiled model: what a robot spec leaves out.

A robot spec (:mod:`fuzzyctl.config.robot_spec`) that leaves out parts of its
``[afbc]`` table gets them from here.

What is derived (every default is a module constant below):

* the order: n = 2, x = (q, q') of ``mujoco.joint``, u = the actuator's ``ctrl``; or n = 3
  with ``mujoco.motor``, x_3 = the motor torque written to ``ctrl`` and u a voltage.
* step 1 is the known-model step alpha_1 = y_m' - k_1 z_1 (``fuzzy = false``): q' = x_2 is
  exact kinematics for any joint, so f_1 = 0, g_1 = 1 (as in the paper's Ex. 1 and 3); k_1
  from the control period (:func:`outer_gain`), at least the paper's 8.
* the gains of every step: the paper's Ex. 1 (n = 2, :data:`EX1_STEPS`) or Ex. 3 (n = 3,
  :data:`EX3_STEPS`), with ``gamma_power = 1`` as the paper prints it, no known disturbance
  bound (varphi_i = 0), the theory's coupling 1 in u (Ex. 3 prints 4 there: open point 2),
  and the y_m' feedforward in alpha_1 (:data:`FEEDFORWARD`). The step that drives the
  joint's acceleration (u; with a motor, the torque alpha_2) is carried over from the
  paper's unit input gain to the robot's (:func:`scaled_step`): the reference's demand
  (:mod:`fuzzyctl.config.demand`: MuJoCo's dynamics along the reference, the coupling included)
  gives G, the largest d q''/d u on it, and U, the largest command it needs; every term of
  that step is divided by G, thetahat^0 lets the robust term give U from the start with a
  margin, and lambda keeps the sampled loop gain of one control period at
  :data:`DESIGN_LOOP_GAIN`. So a joint with gear 100 on 0.01 kg m^2 (G = 10^4) is not
  driven with gains made for G = 1.4 (the paper's pendulum), which at 1 kHz is a bang-bang
  switch.
* the memberships of each fuzzy step: :data:`MEMBERSHIP_COUNT` Gaussians per input, centres
  evenly over that state's range, neighbours crossing at exp(-1/2) (width = half the
  spacing), as the paper presets read Fig. 2. The ranges (:func:`state_ranges`):

  ======  ===============================================================================
  state   range
  ======  ===============================================================================
  x_1     the span the reference visits, widened by :data:`REGION_MARGIN` of it on each
          side (at least :data:`MIN_POSITION_MARGIN`), inside the joint's ``range`` if it
          is limited
  x_2     +- the reference's largest speed times 1 + :data:`REGION_MARGIN`, at least
          :data:`MIN_SPEED_FRACTION` of :data:`HINGE_SPEED` rad/s (hinge) or
          :data:`SLIDE_SPEED` m/s (slide)
  x_3     the actuator's ``ctrlrange`` if limited, and ``forcerange / gain`` if limited
          (both: their overlap); else the largest torque that holds the joint still against
          gravity and springs over the x_1 range (``qfrc_bias - qfrc_passive`` at zero
          velocity, other joints at ``qpos0``), divided by ``|gear|``, at least
          :data:`MIN_TORQUE_RANGE`. For the paper's arm that is N = 10, Ex. 3's own choice.
  ======  ===============================================================================
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from fuzzyctl.config.demand import JointDemand, reference_demand
from fuzzyctl.config.experiment import AFBCConfig, MujocoConfig
from fuzzyctl.core.data import from_data
from fuzzyctl.core.reference import SineSum
from fuzzyctl.errors import ModelError
from fuzzyctl.plants.mujoco.bounds import actuator_ctrl_limits
from fuzzyctl.plants.mujoco.callback import callbacks_suspended
from fuzzyctl.plants.mujoco.models import actuator_id, joint_id
from fuzzyctl.plants.mujoco.plant import JointsPlant, MujocoPlant

HINGE_RANGE = math.pi / 2
"""Half-range (rad) of x_1's memberships for an unlimited hinge (:func:`state_ranges`
without a reference)."""
SLIDE_RANGE = 1.0
"""Half-range (m) of x_1's memberships for an unlimited slide (without a reference)."""
HINGE_SPEED = 2.0
"""Half-range (rad/s) of x_2's memberships on a hinge (Ex. 3's velocity range)."""
SLIDE_SPEED = 1.0
"""Half-range (m/s) of x_2's memberships on a slide."""
MIN_TORQUE_RANGE = 1.0
"""Smallest half-range of x_3's memberships (ctrl units: N m, or N on a slide)."""
MEMBERSHIP_COUNT = 5
"""Gaussians per fuzzy input (the paper presets' reading of Fig. 2)."""
HOLD_SAMPLES = 21
"""Joint positions over the x_1 range at which the holding torque is evaluated."""
REFERENCE_SAMPLES = 401
"""Samples of the reference (over the horizon) for the region its memberships cover."""
REGION_MARGIN = 0.25
"""The memberships of x_1 cover the reference's span widened by this share of it on each
side (at least :data:`MIN_POSITION_MARGIN`), those of x_2 its largest speed times 1 + this."""
MIN_POSITION_MARGIN = {"hinge": 0.1, "slide": 0.05}
"""The least margin (rad, m) around the reference's span: a reference at rest still gets
memberships around it."""
MIN_SPEED_FRACTION = 0.25
"""The memberships of x_2 reach at least this share of :data:`HINGE_SPEED` /
:data:`SLIDE_SPEED`."""
DESIGN_LOOP_GAIN = 0.5
"""The loop gain of one control period the derived lambda allows with thetahat at its start
and phi at its largest, 2 (:func:`scaled_step`): at a typical phi of 1.5 about 0.3, and
thetahat can grow by sqrt(2) before a period overshoots (:data:`CHATTER_LOOP_GAIN`)."""
ACTUATING_STEP = 1
"""The step whose output drives the joint's acceleration (u without a motor, the torque
alpha_2 with one): the one carried over to the joint's input gain."""
LOOP_SEPARATION = 5.0
"""The inner (z_2) loop's rate over the outer (z_1) loop's, k_1 (:func:`outer_gain`)."""
MAX_OUTER_GAIN = 40.0
"""The largest derived k_1 (1/s): a stiffer outer loop turns measurement noise on q into
command noise k_1 times larger."""
ROBUST_MARGIN = 1.5
"""thetahat^0 makes the robust term's bound this many times the command the reference
needs (:func:`scaled_step`)."""
FEEDFORWARD = True
"""Derived designs add y_m' to alpha_1 = -k_1 z_1 (x_2 = q' is exact kinematics, so the
reference's speed is known; the paper drops it, open point 8): without it a joint lags a
moving reference by about y_m' / k_1, a quarter of a minimum-jerk move's swing."""

CHATTER_LOOP_GAIN = 1.0
"""``fuzzyctl check`` warns when the loop gain of one control period
(:func:`~fuzzyctl.config.robot_check.loop_gain`) exceeds this: an error in x_n is then more than
corrected in one period, so u changes sign every period (chatter); above 2 the error grows each
period."""

GAMMA_POWER = 1
"""p in psi/(4 gamma^p): 1, as every example of the paper prints it (open point 1)."""

EX1_STEPS: tuple[dict[str, Any], ...] = (
    {"k": 8.0, "fuzzy": False},  # alpha_1 = -8 z_1 (Ex. 1)
    {"k": 4.0, "coupling": 1.0, "gamma": 0.8, "lam": 0.5, "rate_psi": 70.0,
     "rate_theta": 8.0, "sigma_psi": 0.03, "sigma_theta": 0.03, "psi_nominal": 0.2,
     "theta_nominal": 0.2, "bound": {"constant": 0.0}},  # u of Ex. 1, varphi_2 = 0
)
"""Gains for n = 2: the paper's Example 1 (Sec. 6) with no known disturbance bound."""

EX3_STEPS: tuple[dict[str, Any], ...] = (
    {"k": 8.0, "fuzzy": False},  # alpha_1 = -8 z_1 (Ex. 3)
    {"k": 4.0, "coupling": 1.0, "gamma": 0.8, "lam": 0.4, "rate_psi": 75.0,
     "rate_theta": 5.0, "sigma_psi": 0.05, "sigma_theta": 0.05, "psi_nominal": 0.5,
     "theta_nominal": 0.5, "bound": {"constant": 0.0}},  # alpha_2 of Ex. 3
    {"k": 4.0, "coupling": 1.0, "gamma": 0.8, "lam": 0.4, "rate_psi": 60.0,
     "rate_theta": 4.0, "sigma_psi": 0.05, "sigma_theta": 0.05, "psi_nominal": 0.1,
     "theta_nominal": 0.1, "bound": {"constant": 0.0}},  # u of Ex. 3, coupling 1 (theory)
)
"""Gains for n = 3 (with a motor): the paper's Example 3, with the theory's coupling 1."""


@dataclass(frozen=True)
class StateRange:
    """The interval one state's memberships spread over, and where it came from."""

    low: float
    high: float
    unit: str
    source: str

    def describe(self) -> str:
        return f"[{self.low:.4g}, {self.high:.4g}] {self.unit} ({self.source})"


def joint_kind(model: mujoco.MjModel, joint: str) -> str:
    kind = int(model.jnt_type[joint_id(model, joint)])
    return "hinge" if kind == int(mujoco.mjtJoint.mjJNT_HINGE) else "slide"


def kind_units(kind: str) -> tuple[str, str]:
    return ("rad", "rad/s") if kind == "hinge" else ("m", "m/s")


def actuator_units(model: mujoco.MjModel, actuator: int) -> str:
    target = int(model.actuator_trnid[actuator, 0])
    hinge = int(model.jnt_type[target]) == int(mujoco.mjtJoint.mjJNT_HINGE)
    return "N m" if hinge else "N"


def gear_of(model: mujoco.MjModel, actuator: int) -> float:
    return float(model.actuator_gear[actuator, 0])


def actuator_limits(model: mujoco.MjModel, actuator: str) -> dict[str, tuple[float, float]]:
    """The actuator's limits, in ctrl units
    (:func:`fuzzyctl.plants.mujoco.bounds.actuator_ctrl_limits`)."""
    return actuator_ctrl_limits(
        model, actuator_id(model, actuator))


def _holding_torque(plant: MujocoPlant, low: float, high: float) -> float:
    """max |qfrc_bias - qfrc_passive| at the joint over [low, high], at rest, in ctrl units."""
    model = plant.model
    data = mujoco.MjData(model)
    jid = joint_id(model, plant.joint)
    qadr, dof = int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid])
    aid = plant.actuator_id
    worst = 0.0
    with callbacks_suspended():
        for q in np.linspace(low, high, HOLD_SAMPLES):
            mujoco.mj_resetData(model, data)
            data.qpos[qadr] = q
            mujoco.mj_forward(model, data)
            worst = max(worst, abs(float(data.qfrc_bias[dof] - data.qfrc_passive[dof])))
    return worst / abs(gear_of(model, aid))


def state_ranges(plant: MujocoPlant, reference: Any | None = None, duration: float = 0.0, *,
                 centre: float = 0.0) -> tuple[StateRange, ...]:
    """The ranges the memberships of x_1..x_n spread over (module docstring's table).

    Args:
        plant: the validated MuJoCo plant (its model as configured).
        reference: the joint's y_m (``derivatives(t, 2)``), sampled over ``duration``: x_1
            and x_2 cover what it visits and a margin; None: the joint's range (or the
            default half-range around ``centre``) and the default speed.
        centre: where an unlimited joint's default range is centred (no reference).
    """
    model = plant.model
    jid = joint_id(model, plant.joint)
    kind = joint_kind(model, plant.joint)
    pos_unit, vel_unit = kind_units(kind)
    speed = HINGE_SPEED if kind == "hinge" else SLIDE_SPEED
    if reference is not None:
        t = np.linspace(0.0, max(float(duration), 0.0), REFERENCE_SAMPLES)
        ys = np.array([reference.derivatives(float(v), 1) for v in t], dtype=float)
        lo, hi = float(ys[:, 0].min()), float(ys[:, 0].max())
        floor = MIN_POSITION_MARGIN[kind]
        margin = max(REGION_MARGIN * (hi - lo), floor)
        lo, hi = lo - margin, hi + margin
        source = (f"the reference's [{lo + margin:.4g}, {hi - margin:.4g}] +- {margin:.3g}")
        if model.jnt_limited[jid]:
            r_lo, r_hi = (float(v) for v in model.jnt_range[jid])
            if r_lo < r_hi and max(lo, r_lo) < min(hi, r_hi):
                lo, hi = max(lo, r_lo), min(hi, r_hi)
                source += f", inside the {kind}'s range"
        position = StateRange(lo, hi, pos_unit, source)
        fastest = float(np.max(np.abs(ys[:, 1])))
        half = max((1 + REGION_MARGIN) * fastest, MIN_SPEED_FRACTION * speed)
        velocity = StateRange(-half, half, vel_unit,
                              f"the reference's speed up to {fastest:.3g}, + {REGION_MARGIN:g} "
                              f"of it, at least {MIN_SPEED_FRACTION * speed:g}")
    elif model.jnt_limited[jid]:
        lo, hi = (float(v) for v in model.jnt_range[jid])
        position = StateRange(lo, hi, pos_unit, f"the {kind}'s range")
        velocity = StateRange(-speed, speed, vel_unit, f"default +-{speed:g}")
    else:
        half = HINGE_RANGE if kind == "hinge" else SLIDE_RANGE
        around = f" around the reference offset {centre:g}" if centre else ""
        position = StateRange(centre - half, centre + half, pos_unit,
                              f"unlimited {kind}: default +-{half:.4g}{around}")
        velocity = StateRange(-speed, speed, vel_unit, f"default +-{speed:g}")
    ranges = [position, velocity]
    if plant.motor is not None:
        aid = plant.actuator_id
        unit = actuator_units(model, aid)
        limits = actuator_limits(model, plant.actuator)
        if limits:
            lo = max(v[0] for v in limits.values())
            hi = min(v[1] for v in limits.values())
            if not lo < hi:
                raise ModelError(f"actuator {plant.actuator!r}: its limits {limits} leave no "
                                 "torque range; widen ctrlrange or forcerange")
            ranges.append(StateRange(lo, hi, unit, "the actuator's " + " and ".join(limits)))
        else:
            hold = _holding_torque(plant, position.low, position.high)
            half = max(hold, MIN_TORQUE_RANGE)
            ranges.append(StateRange(
                -half, half, unit, f"unlimited actuator: largest holding torque over the x_1 "
                f"range {hold:.4g}, at least {MIN_TORQUE_RANGE:g}"))
    return tuple(ranges)


def memberships_data(span: StateRange) -> dict[str, list[float]]:
    """:data:`MEMBERSHIP_COUNT` Gaussians evenly over the range, crossing at exp(-1/2)."""
    centres = np.linspace(span.low, span.high, MEMBERSHIP_COUNT)
    width = float(centres[1] - centres[0]) / 2 if MEMBERSHIP_COUNT > 1 else (
        (span.high - span.low) / 2)
    return {"centres": [float(c) for c in centres], "widths": [width] * MEMBERSHIP_COUNT}


@dataclass(frozen=True)
class Scaling:
    """How the paper's gains are carried over to one joint (:func:`scaled_step`).

    ``gain``: G, the largest input gain d q''/d u along the reference; ``needed``: U, the
    largest command the reference needs (ctrl units); ``period``: T, the control period;
    ``authority``: the smallest magnitude of the actuator's command limits (None: none).
    """

    gain: float
    needed: float
    period: float
    authority: float | None = None

    @classmethod
    def of(cls, demand: JointDemand | None, period: float) -> Scaling:
        if demand is None:
            return cls(1.0, 0.0, period)
        gain = max(abs(demand.gain_low), abs(demand.gain_high))
        limits = [abs(v) for lim in demand.limits.values() for v in lim if v != 0]
        return cls(gain if gain > 0 else 1.0, demand.needed or 0.0, period,
                   min(limits) if limits else None)  # a one-sided range: its open side


def scaled_step(step: Mapping[str, Any], scaling: Scaling) -> dict[str, Any]:
    """The paper's step written for unit input gain, carried over to input gain G: every
    term of alpha_i divided by G exactly (k, the coupling, psi and thetahat with their
    nominal values and lambda by G; Gamma by G and delta times G, so the adaptive states'
    time constants stay the paper's), then from the robot

    * thetahat^0 (and its start) = :data:`ROBUST_MARGIN` U / phi_min, at most the
      actuator's authority / phi_min: the robust term thetahat phi tanh(.) is bounded by
      thetahat phi, and phi_i = 1 + ||xi_i|| >= 1 + 1/sqrt(rules), so from t = 0 it can
      give the U the reference needs, with a margin, and no more than the actuator has;
    * lambda so that one control period's loop gain T G |du/dx_n| stays at most
      :data:`DESIGN_LOOP_GAIN` with thetahat at that start and phi at its largest, 2 (at
      least the paper's lambda / G): the tanh's slope (thetahat phi)^2 / lambda is what
      makes a sampled loop switch.
    """
    g, out = scaling.gain, copy.deepcopy(dict(step))
    if not out.get("fuzzy", True):
        return out
    k, psi0 = float(out["k"]), float(out["psi_nominal"])
    phi_min = 1 + 1 / math.sqrt(MEMBERSHIP_COUNT ** (ACTUATING_STEP + 1))
    wanted = ROBUST_MARGIN * scaling.needed
    if scaling.authority is not None:
        wanted = min(wanted, scaling.authority)  # no bound past what the actuator gives
    theta0 = max(float(out["theta_nominal"]) / g, wanted / phi_min)
    linear = scaling.period * (k + psi0 / (4 * float(out["gamma"]) ** GAMMA_POWER))
    lam = float(out["lam"]) / g
    if scaling.needed > 0 and linear < DESIGN_LOOP_GAIN:
        lam = max(lam, scaling.period * g * (2 * theta0) ** 2 / (DESIGN_LOOP_GAIN - linear))
    out |= {"k": k / g, "coupling": float(out["coupling"]) / g, "lam": lam,
            "rate_psi": float(out["rate_psi"]) / g, "rate_theta": float(out["rate_theta"]) / g,
            "sigma_psi": float(out["sigma_psi"]) * g,
            "sigma_theta": float(out["sigma_theta"]) * g, "psi_nominal": psi0 / g,
            "theta_nominal": theta0}
    return {key: _round(v) if isinstance(v, float) else v for key, v in out.items()}


def outer_gain(paper: float, period: float) -> float:
    """k_1 of alpha_1 = y_m' - k_1 z_1: the error follows the inner loop's z_2 by z_1 =
    z_2 / k_1, so k_1 is as high as the sampled inner loop leaves room for, a
    :data:`LOOP_SEPARATION`-th of its rate (DESIGN_LOOP_GAIN (3/4)^2 / T at a typical phi
    of 1.5), never below the paper's k_1 nor above :data:`MAX_OUTER_GAIN`. Not with a
    motor: there the torque loop (Ex. 3's, unscaled) lies between the two."""
    inner = DESIGN_LOOP_GAIN * 0.75**2 / period
    return _round(min(max(paper, inner / LOOP_SEPARATION), max(paper, MAX_OUTER_GAIN)))


def _round(value: float) -> float:
    return float(f"{value:.6g}")


def derived_table(plant: MujocoPlant, reference: Any | None, duration: float, *,
             demand: JointDemand | None, period: float, centre: float = 0.0
             ) -> tuple[dict[str, Any], list[dict]]:
    """The derived [afbc] table (plain data) and the memberships of each state."""
    inputs = [memberships_data(r) for r in state_ranges(plant, reference, duration,
                                                        centre=centre)]
    table = EX1_STEPS if plant.motor is None else EX3_STEPS
    scaling = Scaling.of(demand, period)
    steps = []
    for i, entry in enumerate(table):
        step = scaled_step(entry, scaling) if i == ACTUATING_STEP else copy.deepcopy(dict(entry))
        if i == 0 and demand is not None and plant.motor is None:
            step["k"] = outer_gain(float(step["k"]), period)
        if step.get("fuzzy", True):
            step["memberships"] = copy.deepcopy(inputs[: i + 1])
        steps.append(step)
    return {"gamma_power": GAMMA_POWER, "feedforward": FEEDFORWARD, "steps": steps}, inputs


def design_demand(plant: MujocoPlant | JointsPlant, references: Any, duration: float
                  ) -> list[JointDemand]:
    """:func:`fuzzyctl.config.demand.reference_demand` of a one- or multi-joint plant."""
    plants = plant.plants if isinstance(plant, JointsPlant) else (plant,)
    return reference_demand(plant.model, plants, references, duration)


def control_period(mujoco_config: MujocoConfig, model: mujoco.MjModel) -> float:
    """T: the period at which the law's command changes (the control period, else the
    physics step)."""
    period = mujoco_config.control_period
    return float(period) if period is not None else float(model.opt.timestep)


def default_afbc(model: mujoco.MjModel, mujoco_config: MujocoConfig, *,
                 centre: float = 0.0, reference: Any | None = None,
                 duration: float = 0.0) -> AFBCConfig:
    """The paper's controller designed for ``model`` (compiled, with the config's overrides)
    as ``mujoco_config`` uses it: order, gains and memberships as the module docstring says,
    for ``reference`` over ``duration`` (default: holding still at ``centre``).

    Raises:
        ModelError: the joint or actuator does not exist or does not fit (see
            :class:`~fuzzyctl.plants.mujoco.plant.MujocoPlant`).
    """
    plant = MujocoPlant.from_config(mujoco_config, model)
    path = reference if reference is not None else SineSum(offset=centre)
    demand = design_demand(plant, (path,), duration)[0]
    table, _ = derived_table(plant, reference, duration, demand=demand,
                        period=control_period(mujoco_config, model), centre=centre)
    return from_data(AFBCConfig, table, where="afbc")
