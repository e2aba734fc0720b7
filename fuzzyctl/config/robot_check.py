"""``fuzzyctl check`` of a one-joint robot spec (:mod:`fuzzyctl.config.robot_spec`).

What :func:`check_spec` reports beside (warnings, not refusals): every degree of freedom
outside the controller's state (driven by its actuator, like a cart, or passive), what
drives it and what bounds it (its range, contacts, or nothing); the verdict's bounds of
x_1 (:func:`fuzzyctl.plants.mujoco.bounds.model_bounds`); an x0, a reference or another joint's
start outside a joint's range, with the unit the model file used (MJCF ranges are degrees unless
``<compiler angle="radian">``; the compiled model is radians); the loop gain of one
control period (:func:`loop_gain`), warned about when it is large enough to chatter; and,
with output noise, how far one noise sample moves u (:func:`law_slope`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from fuzzyctl.analysis.verdict import CHATTER_AMPLITUDE, CHATTER_AUTHORITY_FLOOR, TRACKING_FRACTION
from fuzzyctl.config.demand import AUTHORITY_MARGIN, JointDemand
from fuzzyctl.config.design import (
    CHATTER_LOOP_GAIN,
    REFERENCE_SAMPLES,
    actuator_limits,
    actuator_units,
    design_demand,
    gear_of,
    joint_kind,
    kind_units,
    state_ranges,
)
from fuzzyctl.config.experiment import AFBCConfig, ExperimentConfig
from fuzzyctl.config.robot_spec import SpecReport, afbc_is_complete, input_gain
from fuzzyctl.laws.afbc import StepDesign
from fuzzyctl.plants.mujoco.bounds import model_bounds
from fuzzyctl.plants.mujoco.callback import callbacks_suspended
from fuzzyctl.plants.mujoco.models import joint_id, load_spec, model_path
from fuzzyctl.plants.mujoco.plant import JointsPlant, MujocoPlant
from fuzzyctl.sim.analytic import reference_order
from fuzzyctl.sim.settings import whole_steps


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
    kind = joint_kind(model, plant.joint)
    pos_unit, vel_unit = kind_units(kind)
    aid = plant.actuator_id
    target = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.actuator_trnid[aid, 0]))
    gear = gear_of(model, aid)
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
        state.append(f"motor torque ({actuator_units(model, aid)})")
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
    d q''/d u measured there (:func:`~fuzzyctl.config.robot_spec.input_gain`)."""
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
