"""Bring your own robot: the paper's controller derived from an MJCF model, and checked.

A *plant spec* is an experiment file for a MuJoCo model that has no analytic plant: name,
x0, reference, simulation and a ``[mujoco]`` table (model, joint, actuator, optionally a
motor, overrides). Everything the controller needs that the file leaves out is derived
here from the compiled model at the design step (:func:`complete_experiment_data`, called
by :func:`fuzzyctl.config.spec.design`), and :func:`check_spec` reports on the whole spec without
running it (``fuzzyctl check``, through :func:`fuzzyctl.config.spec.check_spec`).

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

An ``[afbc]`` table in the spec may give any part of this: its keys replace the derived
ones; ``steps`` is a list of n tables, or a table keyed by the 0-based step index
(``[afbc.steps.1]``), each holding only the keys it changes. A step made fuzzy without
memberships gets the derived ones (its other constants are :class:`StepDesign`'s defaults
unless given). A table that already gives every step's ``k`` (and the fuzzy steps'
memberships) is used as it is and nothing is derived.

When: :func:`fuzzyctl.config.spec.load_experiment` designs after the ``--set`` overrides (a
changed joint, motor or actuator limit shapes the design); a sweep designs its base file as
written (:func:`fuzzyctl.config.spec.designed_data`), so every run of it keeps that one design
while its axes change the robot.

What :func:`check_spec` refuses, each with what to change: a model file that is missing or
does not compile (MuJoCo's message kept); a joint or actuator that does not exist (the
model's names listed); a joint that is not one hinge or slide; an actuator that does not
drive that joint (or, without a motor, one of its parent joints); a physics step <= 0, a
control or noise period that is not a whole number of physics steps, a horizon shorter
than one step; an x0 or an ``[afbc]`` of the wrong order; and an actuator that pushes the
joint the negative way at x0 (d q''/d u <= 0: the paper's Assumption 4.2 needs g > 0; the
message gives the gear override that flips it).

What :func:`check_spec` reports beside (warnings, not refusals): every degree of freedom
outside the controller's state (driven by its actuator, like a cart, or passive), what
drives it and what bounds it (its range, contacts, or nothing); the verdict's bounds of
x_1 (:func:`fuzzyctl.plants.mujoco.bounds.model_bounds`); an x0, a reference or another joint's
start
outside a joint's range, with the unit the model file used (MJCF ranges are degrees unless
``<compiler angle="radian">``; the compiled model is radians); the loop gain of one
control period (:func:`loop_gain`), warned about when it is large enough to chatter; and,
with output noise, how far one noise sample moves u (:func:`law_slope`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from fuzzyctl.analysis.verdict import CHATTER_AMPLITUDE, CHATTER_AUTHORITY_FLOOR, TRACKING_FRACTION
from fuzzyctl.config.demand import AUTHORITY_MARGIN, JointDemand, reference_demand
from fuzzyctl.config.experiment import AFBCConfig, ExperimentConfig, MujocoConfig
from fuzzyctl.config.model_cache import model_for, plant_on
from fuzzyctl.core.data import from_data
from fuzzyctl.core.reference import SineSum
from fuzzyctl.errors import ConfigError, ModelError
from fuzzyctl.laws.afbc import StepDesign
from fuzzyctl.plants.mujoco.bounds import actuator_ctrl_limits, model_bounds
from fuzzyctl.plants.mujoco.callback import callbacks_suspended
from fuzzyctl.plants.mujoco.models import actuator_id, joint_id, load_spec, model_path
from fuzzyctl.plants.mujoco.plant import JointsPlant, MujocoPlant
from fuzzyctl.sim.analytic import SimulationSettings, reference_order, whole_steps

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
"""``fuzzyctl check`` warns when the loop gain of one control period (:func:`loop_gain`)
exceeds this: an error in x_n is then more than corrected in one period, so u changes
sign every period (chatter); above 2 the error grows each period."""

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


def _joint_kind(model: mujoco.MjModel, joint: str) -> str:
    kind = int(model.jnt_type[joint_id(model, joint)])
    return "hinge" if kind == int(mujoco.mjtJoint.mjJNT_HINGE) else "slide"


def _units(kind: str) -> tuple[str, str]:
    return ("rad", "rad/s") if kind == "hinge" else ("m", "m/s")


def _actuator_units(model: mujoco.MjModel, actuator: int) -> str:
    target = int(model.actuator_trnid[actuator, 0])
    hinge = int(model.jnt_type[target]) == int(mujoco.mjtJoint.mjJNT_HINGE)
    return "N m" if hinge else "N"


def _gear(model: mujoco.MjModel, actuator: int) -> float:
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
    return worst / abs(_gear(model, aid))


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
    kind = _joint_kind(model, plant.joint)
    pos_unit, vel_unit = _units(kind)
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
        unit = _actuator_units(model, aid)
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


def _derived(plant: MujocoPlant, reference: Any | None, duration: float, *,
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
    table, _ = _derived(plant, reference, duration, demand=demand,
                        period=control_period(mujoco_config, model), centre=centre)
    return from_data(AFBCConfig, table, where="afbc")


# --------------------------------------------------------------------------- the loader


def afbc_is_complete(table: Any) -> bool:
    """Whether an ``[afbc]`` table gives every step's ``k`` and every fuzzy step's
    memberships (then it is used as it is)."""
    if not isinstance(table, Mapping) or not isinstance(table.get("steps"), list):
        return False
    steps = table["steps"]
    return bool(steps) and all(
        isinstance(s, Mapping) and "k" in s and (s.get("fuzzy", True) is False
                                                 or "memberships" in s)
        for s in steps)


def order_note(mujoco_config: MujocoConfig) -> str:
    return "with mujoco.motor" if mujoco_config.motor is not None else "without mujoco.motor"


def _given_steps(given: Any, n: int, mujoco_config: MujocoConfig) -> dict[int, Mapping]:
    if given is None:
        return {}
    if isinstance(given, list):
        if len(given) != n:
            raise ConfigError(
                f"afbc.steps has {len(given)} entries but the MuJoCo plant has order {n} "
                f"({order_note(mujoco_config)}); give {n} step tables (each may hold only the "
                "keys it changes), or none to derive them all"
            )
        pairs = list(enumerate(given))
    elif isinstance(given, Mapping):
        pairs = []
        for key, entry in given.items():
            if not (str(key).isdigit() and int(key) < n):
                raise ConfigError(
                    f"afbc.steps.{key}: steps are numbered 0..{n - 1} for this plant of order "
                    f"{n} ({order_note(mujoco_config)})"
                )
            pairs.append((int(key), entry))
    else:
        raise ConfigError(f"afbc.steps must be a list of tables or a table keyed by step "
                          f"index, got {given!r}")
    out = {}
    for i, entry in pairs:
        if not isinstance(entry, Mapping):
            raise ConfigError(f"afbc.steps.{i} must be a table, got {entry!r}")
        out[i] = entry
    return out


def _plant_for(data: Mapping[str, Any]) -> tuple[MujocoConfig, MujocoPlant]:
    """The [mujoco] table of ``data`` and its plant on the model the run will use
    (:func:`fuzzyctl.config.model_cache.model_for`: one compile for the design and the run)."""
    table = data.get("mujoco")
    if table is None:
        raise ConfigError(
            "[afbc] is missing or partial and there is no [mujoco] table to derive it from; "
            "give [afbc] in full (every step's k, and memberships for the fuzzy steps) or add "
            "a [mujoco] table (model, joint, actuator)"
        )
    mujoco_config = from_data(MujocoConfig, table, where="mujoco")
    return mujoco_config, plant_on(mujoco_config, model_for(mujoco_config, simulation_of(data)))


def simulation_of(data: Mapping[str, Any]) -> SimulationSettings:
    """The ``[simulation]`` table of an experiment's data (what its model's userdata needs)."""
    return from_data(SimulationSettings, data.get("simulation", {}), where="simulation")


def complete_experiment_data(data: Mapping[str, Any]) -> dict[str, Any]:
    """A one-joint spec's ``data`` with its ``[afbc]`` table derived where it is missing or
    partial (:func:`fuzzyctl.config.spec.design` calls it).

    Derived values come from the compiled model (the run's, with its overrides); keys the
    table gives replace them (module docstring). A complete table is returned untouched,
    without loading any model.

    Raises:
        ConfigError: no [mujoco] table to derive from, or steps of the wrong count.
        ModelError: the model cannot be loaded, or its joint or actuator does not fit.
    """
    given = data.get("afbc")
    if afbc_is_complete(given):
        return dict(data)
    if given is not None and not isinstance(given, Mapping):
        raise ConfigError(f"afbc must be a table, got {given!r}")
    mujoco_config, plant = _plant_for(data)
    reference = from_data(SineSum, data.get("reference", {}), where="reference")
    duration = simulation_of(data).duration
    demand = design_demand(plant, (reference,), duration)[0]
    out = dict(data)
    out["afbc"] = completed_afbc(plant, given, mujoco_config, reference=reference,
                                 duration=duration, demand=demand,
                                 period=control_period(mujoco_config, plant.model))
    return out


def completed_afbc(plant: MujocoPlant, given: Mapping | None, owner: Any, *, reference: Any,
                   duration: float, demand: JointDemand | None, period: float
                   ) -> dict[str, Any]:
    """The derived [afbc] table of one joint's plant (for ``reference`` over ``duration``,
    scaled by its ``demand`` at the control ``period``) with the given keys replacing the
    derived ones; ``owner``: its config (a MujocoConfig or JointConfig), for messages."""
    table, inputs = _derived(plant, reference, duration, demand=demand, period=period)
    given = dict(given or {})
    steps = table.pop("steps")
    for i, entry in _given_steps(given.pop("steps", None), plant.order, owner).items():
        steps[i] = {**steps[i], **copy.deepcopy(dict(entry))}
    for i, step in enumerate(steps):
        if step.get("fuzzy", True) and "memberships" not in step:
            step["memberships"] = copy.deepcopy(inputs[: i + 1])
    return {**table, **copy.deepcopy(given), "steps": steps}


# --------------------------------------------------------------------------- checking


@dataclass(frozen=True)
class SpecReport:
    """What :func:`check_spec` found: the loaded config and what to tell the user."""

    path: Path
    config: ExperimentConfig
    model_file: Path
    lines: tuple[str, ...]
    warnings: tuple[str, ...]

    def text(self) -> str:
        out = list(self.lines)
        if self.warnings:
            out.append("warnings:")
            out += [f"  - {w}" for w in self.warnings]
        return "\n".join(out)


def input_gain(plant: MujocoPlant, x0: np.ndarray) -> float:
    """d q''/d u of the joint at state x0 (u = ctrl; with a motor, the torque x_3), measured
    with two ``mj_forward`` calls inside the actuator's ctrlrange."""
    model = plant.model
    data = mujoco.MjData(model)
    aid = plant.actuator_id
    dof = int(model.jnt_dofadr[joint_id(model, plant.joint)])
    base = float(x0[2]) if plant.motor is not None else 0.0
    lo, hi = (-math.inf, math.inf)
    if model.actuator_ctrllimited[aid]:
        lo, hi = (float(v) for v in model.actuator_ctrlrange[aid])
    base = min(max(base, lo), hi)
    step = 1e-3 * (hi - lo) if math.isfinite(hi - lo) else 1e-3 * max(1.0, abs(base))
    if base + step > hi:
        step = -step
    qacc = []
    plant.set_state(data, x0)
    with callbacks_suspended():
        for u in (base, base + step):
            plant.apply(data, u)
            mujoco.mj_forward(model, data)
            qacc.append(float(data.qacc[dof]))
    return (qacc[1] - qacc[0]) / step


def check_timing(config: ExperimentConfig, plant: MujocoPlant | JointsPlant) -> None:
    """The physics step against the control and noise periods and the horizon.

    Raises:
        ConfigError: a period that is not a whole number of physics steps, a horizon
            shorter than one step.
    """
    mj, sim, h = config.mujoco, config.simulation, plant.timestep
    if mj.control_period is not None:
        whole_steps(mj.control_period, h, "mujoco.control_period")
    if sim.noise_period is not None:
        whole_steps(sim.noise_period, h, "simulation.noise_period")
    if sim.duration < h:
        raise ConfigError(f"simulation.duration {sim.duration} s is shorter than one physics "
                          f"step ({h} s); lengthen it or shorten mujoco.timestep")


def validate_joint(config: ExperimentConfig, plant: MujocoPlant) -> MujocoPlant:
    """The one-joint checks of the module docstring on the plant the run will use
    (:func:`fuzzyctl.config.spec.validate_mujoco` runs them).

    Raises:
        ConfigError: x0 or [afbc] of the wrong order.
        ModelError: an input gain d q''/d u <= 0 at x0.
    """
    mj = config.mujoco
    names = "(q, q')" if plant.motor is None else "(q, q', motor torque)"
    if len(config.x0) != plant.order:
        raise ConfigError(
            f"x0 must have {plant.order} entries {names} for this MuJoCo plant "
            f"({order_note(mj)}), got {len(config.x0)}: {list(config.x0)}"
        )
    if len(config.afbc.steps) != plant.order:
        raise ConfigError(
            f"[afbc] has {len(config.afbc.steps)} steps, the MuJoCo plant has order "
            f"{plant.order} ({order_note(mj)}); give {plant.order} steps, or leave [afbc] "
            "out to derive it"
        )
    check_input_gain(plant, np.asarray(config.x0, dtype=float))
    return plant


def check_input_gain(plant: MujocoPlant, x0: np.ndarray) -> float:
    """:func:`input_gain` at x0, which must be > 0 (Assumption 4.2).

    Raises:
        ModelError: it is not, with the gear override that flips the actuator.
    """
    gain = input_gain(plant, x0)
    if not gain > 0:
        aid = plant.actuator_id
        gear = _gear(plant.model, aid)
        what = "x_3 (the motor torque)" if plant.motor is not None else "u"
        if abs(gain) < 1e-12:
            raise ModelError(
                f"actuator {plant.actuator!r} does not accelerate joint {plant.joint!r} at x0 "
                f"(d q''/d {what} = {gain:.3g}): the paper's law needs an input gain g > 0 "
                "(Assumption 4.2); choose another actuator or x0"
            )
        raise ModelError(
            f"actuator {plant.actuator!r} accelerates joint {plant.joint!r} the negative way "
            f"at x0 (d q''/d {what} = {gain:.3g}), but the paper's law needs g > 0 "
            f"(Assumption 4.2); flip the actuator in the spec's [mujoco] table: overrides = "
            f'{{ actuators = [{{ name = "{plant.actuator}", gear = {-gear:g} }}] }}'
        )
    return gain


def format_values(values: Any) -> str:
    return "[" + ", ".join(f"{float(v):.4g}" for v in values) + "]"


def step_line(i: int, step: StepDesign, feedforward: bool) -> str:
    if not step.fuzzy:
        coupling = f"-{step.coupling:g} z_{i} " if i > 0 else ""
        extra = " + y_m'" if i == 0 and feedforward else ""
        return (f"  step {i + 1}: known model, alpha_{i + 1} = {coupling}-{step.k:g} "
                f"z_{i + 1}{extra}")
    return (f"  step {i + 1}: fuzzy, k = {step.k:g}, coupling = {step.coupling:g}, gamma = "
            f"{step.gamma:g}, lam = {step.lam:g}, rate_psi = {step.rate_psi:g}, rate_theta = "
            f"{step.rate_theta:g}, sigma_psi = {step.sigma_psi:g}, sigma_theta = "
            f"{step.sigma_theta:g}, psi_nominal = {step.psi_nominal:g}, theta_nominal = "
            f"{step.theta_nominal:g}, bound = {step.bound.constant:g} + {step.bound.gain:g}|x|")


def check_spec(path: Path, name: str, config: ExperimentConfig, raw: Mapping[str, Any],
               plant: MujocoPlant) -> SpecReport:
    """``fuzzyctl check`` of a one-joint spec (:func:`fuzzyctl.config.spec.check_spec` loads and
    validates it): the plant, what was derived and what to watch. ``raw``: the file's data
    as written (what it gives of [afbc]); ``name``: as the user named the spec."""
    mj = config.mujoco
    model = plant.model
    kind = _joint_kind(model, plant.joint)
    pos_unit, vel_unit = _units(kind)
    aid = plant.actuator_id
    target = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.actuator_trnid[aid, 0]))
    gear = _gear(model, aid)
    limits = actuator_limits(model, plant.actuator)
    gain = input_gain(plant, np.asarray(config.x0, dtype=float))
    jid = joint_id(model, plant.joint)
    degree = file_uses_degrees(mj.model)
    with callbacks_suspended():
        file_step = float(mujoco.MjModel.from_xml_path(str(model_path(mj.model))).opt.timestep)
    substeps = 1 if mj.control_period is None else whole_steps(
        mj.control_period, plant.timestep, "mujoco.control_period")
    state = [f"{plant.joint} position ({pos_unit})", f"velocity ({vel_unit})"]
    if plant.motor is not None:
        state.append(f"motor torque ({_actuator_units(model, aid)})")
    raw_afbc = raw.get("afbc")
    given = "none (all derived)" if raw_afbc is None else (
        "all (used as given)" if afbc_is_complete(raw_afbc) else "partly: " + ", ".join(
            sorted(_given_keys(raw_afbc))))
    lines = [
        f"spec: {path} (experiment {config.name!r}, plant: "
        f"{config.plant or 'none, MuJoCo only'})",
        f"model: {mj.model} -> {model_path(mj.model)}",
        f"  overrides: {mj.overrides.summary()}",
        f"  joint {plant.joint!r}: {kind}, " + (
            "range " + range_text(kind, *(float(v) for v in model.jnt_range[jid]), degree)
            if model.jnt_limited[jid] else "unlimited"),
        f"  actuator {plant.actuator!r}: drives joint {target!r}"
        + ("" if target == plant.joint else " (a parent joint)")
        + f", gear {gear:g}, limits "
        + (", ".join(f"{k} {format_values(v)}" for k, v in limits.items()) if limits else "none"),
        f"  input gain at x0: d q''/d {'x_3' if plant.motor is not None else 'u'} = "
        f"{gain:.4g} (> 0, Assumption 4.2 holds there)",
        f"physics: step {plant.timestep:g} s (the model file says {file_step:g} s), "
        f"integrator {mj.integrator}, law every {substeps} step(s) "
        f"({substeps * plant.timestep:g} s)",
        f"order n = {plant.order}: x = ({', '.join(state)}), u = "
        + ("armature voltage (V) of the Python motor "
           f"(M = {plant.motor.inductance:g}, H = {plant.motor.resistance:g}, "
           f"K_m = {plant.motor.back_emf:g})" if plant.motor is not None
           else f"ctrl of {plant.actuator!r}"),
        f"afbc: gamma_power = {config.afbc.gamma_power}, feedforward = "
        f"{str(config.afbc.feedforward).lower()}; given in the spec: {given}",
    ]
    ranges = state_ranges(plant, config.reference, config.simulation.duration)
    for i, step in enumerate(config.afbc.steps):
        lines.append(step_line(i, step, config.afbc.feedforward))
        if step.fuzzy:
            for j, m in enumerate(step.memberships):
                lines.append(f"          memberships x_{j + 1}: centres "
                             f"{format_values(m.centres)}, widths {format_values(m.widths)}")
    label = ("ranges a derived design would use (unused: the spec gives all of [afbc])"
             if afbc_is_complete(raw_afbc) else "derived ranges")
    lines.append(f"  {label}: " + "; ".join(
        f"x_{j + 1} {r.describe()}" for j, r in enumerate(ranges)))
    bounds = model_bounds(model, plant.joint, plant.actuator, motor=plant.motor is not None)
    x1 = bounds["x1"]
    lines.append(f"verdict bounds of x_1: [{bound_text(x1['low'])}, {bound_text(x1['high'])}] "
                 f"{pos_unit} ({x1['source']}); angles in the model file are in "
                 f"{'degrees' if degree else 'radians'}")
    others = dof_lines(model, bounds, degree)
    lines.append("degrees of freedom outside the controller's state:"
                 + (" none" if not others else ""))
    lines += [f"  {line}" for line, _ in others]
    chatter = loop_gain(config, plant, substeps)
    lines.append(f"loop gain of one control period at x0: {chatter.describe()}")
    demand = design_demand(plant, (config.reference,), config.simulation.duration)[0]
    lines.append(f"demand along the reference: {demand.describe()}")
    expected = expected_error(config.afbc, demand, config.reference,
                              config.simulation.duration)
    if error_line(expected):
        lines.append(error_line(expected))
    sigma = math.sqrt(config.simulation.noise_variance)
    moved = abs(law_slope(config, 0)) * sigma
    if sigma > 0:
        lines.append(f"measurement noise: each noise sample moves u by about |du/dx_1| sigma = "
                     f"{moved / sigma:.4g} x {sigma:.4g} = {moved:.3g} at x0")
    lines.append(f"ok: run it with `fuzzyctl run {name} --backend mujoco`")
    warnings = _warnings(config, plant, limits, file_step)
    warnings += _range_warnings(config, plant, bounds, degree)
    warnings += [warning for _, warning in others if warning]
    if chatter.value > CHATTER_LOOP_GAIN:
        warnings.append(chatter.warning())
    if demand_warning(demand):
        warnings.append(demand_warning(demand))
    if error_warning("", expected, "afbc.steps.0.k"):
        warnings.append(error_warning("", expected, "afbc.steps.0.k"))
    if sigma > 0 and plant.motor is None and noise_warning("", moved, demand):
        warnings.append(noise_warning("", moved, demand))
    if contact_warning(plant, np.asarray(config.x0, dtype=float)):
        warnings.append(contact_warning(plant, np.asarray(config.x0, dtype=float)))
    return SpecReport(path, config, model_path(mj.model), tuple(lines), tuple(warnings))


def bound_text(value: float | None) -> str:
    """A bound for messages: the number, or "unbounded" for None."""
    return "unbounded" if value is None else f"{value:.4g}"


def file_uses_degrees(model: str | Path) -> bool:
    """Whether the MJCF file gives angles (a hinge's ``range``, ...) in degrees: MJCF's
    default, unless its ``<compiler>`` says ``angle="radian"``. The compiled model is in
    radians either way."""
    return bool(load_spec(model).compiler.degree)


def range_text(kind: str, lo: float, hi: float, degree: bool) -> str:
    """A compiled range with what the file wrote: ``[-0.01745, 0.01745] rad (range="-1 1"
    in the file, in degrees: ...)``."""
    if kind != "hinge":
        return f"[{lo:.6g}, {hi:.6g}] m"
    if degree:
        return (f"[{lo:.6g}, {hi:.6g}] rad (the model file's range=\"{math.degrees(lo):.6g} "
                f"{math.degrees(hi):.6g}\" is in degrees: its <compiler> has no "
                "angle=\"radian\")")
    return f"[{lo:.6g}, {hi:.6g}] rad (the model file gives radians: angle=\"radian\")"


def _subtree(model: mujoco.MjModel, body: int) -> set[int]:
    out = {body}
    for b in range(body + 1, model.nbody):
        if int(model.body_parentid[b]) in out:
            out.add(b)
    return out


def _touches(model: mujoco.MjModel, body: int) -> list[str]:
    """Geoms outside the subtree of ``body`` that its geoms can collide with: contype /
    conaffinity masks and explicit <pair>s, not its (non-world) parent body; none when the
    model disables contacts. Whether they ever meet is geometry: "can", not "will"."""
    if model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT):
        return []
    inside = _subtree(model, body)
    parent = int(model.body_parentid[body])
    filtered = {parent} if parent != 0 and not (
        model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT)) else set()
    mine = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) in inside]
    names = []
    for g2 in range(model.ngeom):
        if int(model.geom_bodyid[g2]) in inside | filtered:
            continue
        for g1 in mine:
            if (model.geom_contype[g1] & model.geom_conaffinity[g2]
                    or model.geom_contype[g2] & model.geom_conaffinity[g1]):
                names.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g2)
                             or f"geom #{g2}")
                break
    for g1, g2 in zip(model.pair_geom1, model.pair_geom2, strict=True):
        for a, b in ((g1, g2), (g2, g1)):
            if int(model.geom_bodyid[a]) in inside and int(model.geom_bodyid[b]) not in inside:
                names.append(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(b))
                             or f"geom #{b}")
    return sorted(set(names))


def dof_lines(model: mujoco.MjModel, bounds: Mapping[str, Any], degree: bool
               ) -> list[tuple[str, str | None]]:
    """One line per joint outside the controller's state (what it is, what drives and what
    bounds it), each with a warning when nothing bounds it."""
    actuated: dict[int, list[str]] = {}
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) in (int(mujoco.mjtTrn.mjTRN_JOINT),
                                             int(mujoco.mjtTrn.mjTRN_JOINTINPARENT)):
            actuated.setdefault(int(model.actuator_trnid[a, 0]), []).append(
                mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"#{a}")
    controller = (bounds.get("actuator") or {}).get("name")
    out: list[tuple[str, str | None]] = []
    for jid, j in enumerate(bounds["joints"]):
        if j["role"] == "controlled":
            continue
        dofs = {"hinge": 1, "slide": 1, "ball": 3, "free": 6}[j["kind"]]
        if j["role"] == "driven":
            what = (f"driven by the controller's actuator {controller!r}, but not in its "
                    "state (the law does not see it)")
        else:
            others = actuated.get(jid, [])
            what = ("passive: no actuator drives it" if not others else
                    f"passive for the controller: actuator(s) {', '.join(others)} of the model "
                    "drive it, the run leaves their ctrl at 0")
        bounded = []
        if j["range"] is not None and j["kind"] in ("hinge", "slide"):
            bounded.append("its range " + range_text(j["kind"], *j["range"], degree) + (
                "" if j["enforced"] else " (NOT enforced: the model disables joint limits)"))
        elif j["range"] is not None:
            bounded.append(f"a {j['kind']} limit {format_values(j['range'])}")
        if "upright" in j:
            bounded.append(f"the verdict's +-{bounds['tip_bound']:.4g} rad around upright "
                           f"({j['upright']:.4g} rad: gravity tips it; leaving it fails the "
                           "run)")
        body = int(model.jnt_bodyid[jid])
        touches = _touches(model, body)
        if touches:
            bounded.append("contacts it can make with " + ", ".join(touches[:5])
                           + (" ..." if len(touches) > 5 else ""))
        line = (f"joint {j['name']!r} ({j['kind']}, {dofs} DOF, qpos[{j['qpos']}]): {what}; "
                f"bounded by " + ("; ".join(bounded) if bounded else "nothing"))
        warning = None
        if not bounded:
            warning = (f"joint {j['name']!r} ({j['role']}) has no range and touches nothing: "
                       "it is free to move anywhere, no verdict criterion can fail it, and "
                       "the law does not see it; give it a range (or end stops) if its "
                       "travel matters")
        out.append((line, warning))
    return out


def _range_warnings(config: ExperimentConfig, plant: MujocoPlant, bounds: Mapping[str, Any],
                    degree: bool) -> list[str]:
    """x0, the reference and the other joints' start (qpos0) against the joints' ranges
    and the verdict's bounds, with the unit the model file used."""
    model = plant.model
    out = []
    x0 = float(config.x0[0])
    t = np.linspace(0.0, config.simulation.duration, 2001)
    y = config.reference(t)
    for j in bounds["joints"]:
        if j["range"] is None or j["kind"] not in ("hinge", "slide"):
            continue
        lo, hi = j["range"]
        unit = "rad" if j["kind"] == "hinge" else "m"
        text = range_text(j["kind"], lo, hi, degree)
        if j["role"] == "controlled":
            if not lo <= x0 <= hi:
                hint = ""
                if degree and j["kind"] == "hinge" and (
                        math.degrees(lo) <= x0 <= math.degrees(hi)):
                    hint = ("; x0 lies inside the range read as radians: add "
                            "angle=\"radian\" to the file's <compiler> if it meant them")
                out.append(f"x0[0] = {x0:g} {unit} is outside joint {j['name']!r}'s range "
                           f"{text}: the joint starts past its limit{hint}")
            if y.min() < lo or y.max() > hi:
                out.append(f"the reference spans [{y.min():.3g}, {y.max():.3g}], beyond the "
                           f"joint's range {text}: the limit will stop the joint")
            continue
        q0 = float(model.qpos0[j["qpos"]])
        if not lo <= q0 <= hi:
            out.append(f"joint {j['name']!r} starts at its qpos0 = {q0:g} {unit}, outside its "
                       f"range {text}")
    x1 = bounds["x1"]
    low = -math.inf if x1["low"] is None else x1["low"]
    high = math.inf if x1["high"] is None else x1["high"]
    if not low <= x0 <= high:
        out.append(f"x0[0] = {x0:g} is outside the verdict's bounds of x_1 "
                   f"[{bound_text(x1['low'])}, {bound_text(x1['high'])}] ({x1['source']}): the run "
                   "fails at t = 0")
    if y.min() < low or y.max() > high:
        out.append(f"the reference spans [{y.min():.3g}, {y.max():.3g}], beyond the "
                   f"verdict's bounds of x_1 [{bound_text(x1['low'])}, {bound_text(x1['high'])}] "
                   f"({x1['source']}): tracking it fails the run")
    return out


@dataclass(frozen=True)
class LoopGain:
    """The loop gain of one control period (:func:`loop_gain`) and its parts."""

    value: float
    period: float
    plant_gain: float
    law_gain: float
    state: str
    plant_text: str

    def describe(self) -> str:
        verdict = ("> 1: u will change sign every period (chatter)" if self.value > 1 else
                   "< 1 at x0: no chattering expected from this loop; adaptation and noise "
                   "can still raise it, the run's chattering_hz says")
        return (f"lambda = {self.plant_text} x |du/d{self.state}| = {self.plant_gain:.4g} x "
                f"{self.law_gain:.4g} = {self.value:.3g} ({verdict})")

    def warning(self) -> str:
        grows = (" and above 2 the error grows every period: the run diverges or, with an "
                 "actuator limit, bangs between its ends" if self.value > 2 else "")
        limit = CHATTER_LOOP_GAIN * self.period / self.value
        return (f"the loop gain of one control period is lambda = {self.value:.3g} > "
                f"{CHATTER_LOOP_GAIN:g} ({self.plant_text} x |du/d{self.state}|, at x0 with "
                f"the initial adaptive state): one period of u moves {self.state} by lambda "
                "times the error the law answers, so each period can overshoot and u change "
                f"sign every period (chatter; the run's chattering criterion says whether it "
                f"does){grows}. Shorten the control period below "
                f"{limit:.3g} s (mujoco.control_period / mujoco.timestep) or lower the last "
                "step's gains; adaptation raises the gain further during the run")


def loop_gain(config: ExperimentConfig, plant: MujocoPlant, substeps: int) -> LoopGain:
    """:func:`joint_loop_gain` of a one-joint experiment at x0, with the input gain
    d q''/d u measured there (:func:`input_gain`)."""
    x0 = np.asarray(config.x0, dtype=float)
    return joint_loop_gain(config.build_controller(), plant, x0, config.reference,
                           substeps * plant.timestep, input_gain(plant, x0))


def joint_loop_gain(law: Any, plant: MujocoPlant, x0: np.ndarray, reference: Any,
                    period: float, gain: float) -> LoopGain:
    """How far one control period of u moves the last state against the law's answer.

    Over a period T (u held), the last state x_n moves by P du per du of the command:
    P = T g with g = d q''/d u (``gain``) without a motor, and with the motor
    M tau' + H tau = u - K_m q' (exact over T) P = (1 - exp(-T H / M)) / H. The law
    answers a change of x_n with du/dx_n, measured by central differences at x0 with the
    initial adaptive state. lambda = P |du/dx_n|: the share of an error in x_n one period
    removes. Above 1 each period overshoots (u flips sign each period); above 2 it grows.
    """
    if plant.motor is None:
        g = abs(gain)
        plant_gain, text = period * g, f"T g = {period:g} s x {g:.4g}"
        state = "x_2"
    else:
        m, h = plant.motor.inductance, plant.motor.resistance
        plant_gain = (-math.expm1(-period * h / m) / h) if h > 0 else period / m
        text, state = f"(1 - exp(-T H/M))/H with T = {period:g} s", "x_3"
    law_gain = abs(slope_of(law, x0, reference, len(x0) - 1))
    return LoopGain(plant_gain * law_gain, period, plant_gain, law_gain, state, text)


def law_slope(config: ExperimentConfig, i: int) -> float:
    """du/dx_{i+1} of the experiment's controller at x0, t = 0, with its initial adaptive
    state (central differences)."""
    return slope_of(config.build_controller(), np.asarray(config.x0, dtype=float),
                    config.reference, i)


def slope_of(law: Any, x0: np.ndarray, reference: Any, i: int) -> float:
    """du/dx_{i+1} of ``law`` at x0, t = 0, with its initial adaptive state."""
    adaptive = np.asarray(law.initial_adaptive_state(), dtype=float)
    ref = reference.derivatives(0.0, reference_order(law))
    step = 1e-6 * max(1.0, abs(float(x0[i])))
    up, down = x0.copy(), x0.copy()
    up[i] += step
    down[i] -= step
    return (float(law(0.0, up, adaptive, ref).u) - float(law(0.0, down, adaptive, ref).u)
            ) / (2 * step)


def contact_warning(plant: MujocoPlant | JointsPlant, x0: np.ndarray) -> str | None:
    """A warning when the model is in contact at x0 (``mj_forward``): the ``contact``
    criterion counts contacts beyond those at t = 0, so a start in contact hides them."""
    model = plant.model
    data = mujoco.MjData(model)
    plant.set_state(data, np.asarray(x0, dtype=float))
    if data.ncon == 0:
        return None

    def geom(g: int) -> str:
        return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom #{g}"

    pairs = sorted({f"{geom(int(c.geom1))} - {geom(int(c.geom2))} ({c.dist:.3g} m)"
                    for c in data.contact[:data.ncon]})
    return (f"at x0 the model is in contact ({data.ncon}: {', '.join(pairs[:4])}"
            + (" ..." if len(pairs) > 4 else "") + "): the verdict's contact criterion counts "
            "only contacts beyond those at t = 0, so these are never judged; start the "
            "joints where nothing touches (the model's qpos0 is one such place, usually)")


def noise_warning(name: str, moved: float, demand: JointDemand) -> str | None:
    """A warning when one noise sample moves u by more than the verdict's chattering
    amplitude share of the largest command the reference needs: the command will be
    made of noise (``chattering``). Without a motor only (with one, u is a voltage and the
    demand a torque)."""
    limits = [abs(v) for lim in demand.limits.values() for v in lim if v != 0]
    floor = CHATTER_AUTHORITY_FLOOR * min(limits) if limits else 0.0
    scale = max(demand.needed or 0.0, demand.hold or 0.0, floor)
    if not moved > 0 or (scale > 0 and moved <= CHATTER_AMPLITUDE * scale):
        return None
    share = f"{100 * moved / scale:.0f} %" if scale > 0 else "all"
    return (f"{name}each measurement noise sample moves u by about {moved:.3g}, {share} of "
            f"the command's scale ({scale:.3g}: the largest the reference needs, at least "
            f"{100 * CHATTER_AUTHORITY_FLOOR:.0f} % of the actuator's limit): the command "
            f"will switch with the noise (the verdict's chattering fails above "
            f"{100 * CHATTER_AMPLITUDE:.0f} %); lower simulation.noise_variance, or filter "
            "the output, or lower k_1")


TYPICAL_PHI = 1.5
"""phi_i = 1 + ||xi_i|| in the middle of its range [1 + 1/sqrt(rules), 2]."""


def expected_error(afbc: AFBCConfig, demand: JointDemand, reference: Any, duration: float
                   ) -> tuple[float, float] | None:
    """(rms error, the reference's rms swing) that a design of order 2 should leave: the
    law gives the command the reference needs only through z_2, with the gain
    k_2 + (thetahat phi)^2 / lambda at its start (phi = :data:`TYPICAL_PHI`), so z_2 is about
    u / gain and the error z_1 = z_2 / k_1 (alpha_1 = y_m' - k_1 z_1). A lower bound on the
    gain (adaptation raises thetahat), so an upper estimate of the error. None for a motor
    plant or an undefined demand."""
    if len(afbc.steps) != 2 or demand.needed_rms is None:
        return None
    first, step = afbc.steps
    theta = step.theta_nominal if step.theta_init is None else step.theta_init
    gain = step.k + ((theta * TYPICAL_PHI) ** 2 / step.lam if step.fuzzy else 0.0)
    if not gain > 0 or not first.k > 0:
        return None
    t = np.linspace(0.0, max(float(duration), 0.0), REFERENCE_SAMPLES)
    y = np.asarray(reference(t), dtype=float)
    swing = float(np.sqrt(np.mean((y - y.mean()) ** 2)))
    return demand.needed_rms / gain / first.k, swing


def error_line(expected: tuple[float, float] | None) -> str | None:
    """``fuzzyctl check``'s line for :func:`expected_error`."""
    if expected is None:
        return None
    error, swing = expected
    share = f", {100 * error / swing:.0f} % of the reference's rms swing {swing:.3g}" if (
        swing > 1e-9) else ""
    return (f"expected error: about {error:.3g} rms (the needed command through the law's "
            f"gain on z_2 at its start, over k_1){share}")


def error_warning(name: str, expected: tuple[float, float] | None, key: str) -> str | None:
    """The warning when :func:`expected_error` is more than the verdict's tracking
    threshold of the swing."""
    if expected is None:
        return None
    error, swing = expected
    if not (swing > 1e-9 and error > TRACKING_FRACTION * swing):
        return None
    return (f"{name}expected rms error {error:.3g} is {100 * error / swing:.0f} % of the "
            f"reference's swing (lost_tracking fails above {100 * TRACKING_FRACTION:.0f} %): "
            "the law's gain on z_2 is what the sampled loop allows at this control period; "
            "shorten the physics step (mujoco.timestep) or the control period, slow the "
            f"reference, or raise {key} (the loop gain line says how far)")


def demand_warning(demand: JointDemand) -> str | None:
    """The warning of ``fuzzyctl check`` when the reference asks more of the joint's
    actuator than :data:`fuzzyctl.config.demand.AUTHORITY_MARGIN` of its limits."""
    if demand.needed is None:
        return (f"joint {demand.joint!r}: its actuators cannot steer the listed joints "
                "independently somewhere along the reference (H_LL singular): the needed "
                "command is not defined")
    if demand.feasible is False:
        return (f"joint {demand.joint!r}: the reference needs |u| up to {demand.needed:.4g} "
                f"at t = {demand.needed_t:.3g} s, {100 * demand.share:.0f} % of what actuator "
                f"{demand.actuator!r} gives (more than {100 * AUTHORITY_MARGIN:.0f} %): "
                + ("it will saturate and lose the reference" if demand.share > 1 else
                   "little is left to correct errors, it may saturate")
                + "; slow the reference (the trajectory's times, mujoco.reference_speed) or "
                "give the actuator more (its gear, ctrlrange, forcerange)")
    return None


def _given_keys(table: Mapping) -> set[str]:
    keys = {k for k in table if k != "steps"}
    steps = table.get("steps")
    items = enumerate(steps) if isinstance(steps, list) else (
        steps.items() if isinstance(steps, Mapping) else ())
    for i, entry in items:
        if isinstance(entry, Mapping):
            keys |= {f"steps.{i}.{k}" for k in entry}
    return keys


def _warnings(config: ExperimentConfig, plant: MujocoPlant,
              limits: dict[str, tuple[float, float]], file_step: float) -> list[str]:
    model = plant.model
    out = []
    aid = plant.actuator_id
    if limits and plant.motor is None:
        out.append("MuJoCo clamps u to the actuator's " + " and ".join(
            f"{k} {format_values(v)}" for k, v in limits.items()) + "; the law does not know it: a "
            "reference that needs more saturates the input")
    if limits and plant.motor is not None:
        out.append("MuJoCo clamps the motor torque x_3 to the actuator's limits when it "
                   "applies it, while the motor state goes on: keep the torque inside them")
    dyn = mujoco.mjtDyn(int(model.actuator_dyntype[aid]))
    if plant.motor is None and dyn != mujoco.mjtDyn.mjDYN_NONE:
        out.append(f"actuator {plant.actuator!r} has activation dynamics ({dyn.name}): a state "
                   "the law does not see")
    if abs(file_step - plant.timestep) > 1e-12:
        out.append(f"mujoco.timestep {plant.timestep:g} s replaces the model file's "
                   f"{file_step:g} s")
    return out
