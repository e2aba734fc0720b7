"""Multi-joint plant specs (issue 12): one decentralised AFBC chain per joint of an MJCF arm.

A multi-joint spec's ``[mujoco]`` table lists its joints instead of one ``joint`` and
``actuator`` (:class:`~fuzzyctl.config.experiment.JointConfig`)::

    [[mujoco.joints]]
    name = "elbow"
    actuator = ""                  # none in the model: fuzzyctl adds <motor joint="elbow">
    gear = 1.0                     # ... with this gear
    ctrlrange = [-10.0, 10.0]      # ... and these ctrl limits (N m)
    trajectory = { times = [0, 2, 4], positions = [0.3, 1.2, 0.3] }   # or reference = {...}
    state_bound = [3.0, 50.0]
    afbc = { feedforward = true }  # partial: the rest derived as for a one-joint spec

or ``joints = "actuated"`` (every hinge and slide an actuator of the model drives) with
the keys every joint shares in ``[mujoco.every_joint]``. x0 holds each joint's
(q, q'[, motor torque]) in turn.

At the design step (:func:`complete_joints`, from :func:`fuzzyctl.config.spec.design`) each joint's
missing or partial ``[afbc]`` is derived exactly as a one-joint spec's
(:mod:`fuzzyctl.config.robot_spec`: Ex. 1's gains, Ex. 3's with a motor, memberships over the
joint's range, centred on its reference's start), on the model with the added actuators.
:func:`validate_joints` makes the checks of a run (the joint list: a joint or actuator named
twice, a ball or free joint, an actuator driving a joint outside the list or another listed
joint, refused by :class:`~fuzzyctl.plants.mujoco.plant.JointsPlant`; x0 and each joint's order;
each joint's input gain > 0 at x0) and :func:`check_joints` reports, for ``fuzzyctl check``,
each joint, its actuator (and whether fuzzyctl added it), its design and an estimate of the
coupling it will see at x0 (:func:`coupling_at`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from fuzzyctl.config.design import (
    CHATTER_LOOP_GAIN,
    actuator_limits,
    control_period,
    design_demand,
    state_ranges,
)
from fuzzyctl.config.experiment import ACTUATED, ExperimentConfig, MujocoConfig
from fuzzyctl.config.model_cache import model_for, plant_on
from fuzzyctl.config.robot_check import (
    bound_text,
    contact_warning,
    demand_warning,
    dof_lines,
    error_line,
    error_warning,
    expected_error,
    file_uses_degrees,
    format_values,
    joint_loop_gain,
    noise_warning,
    range_text,
    slope_of,
    step_line,
)
from fuzzyctl.config.robot_spec import (
    SpecReport,
    afbc_is_complete,
    check_input_gain,
    completed_afbc,
    simulation_of,
)
from fuzzyctl.core.data import from_data
from fuzzyctl.core.reference import SineSum
from fuzzyctl.errors import ConfigError, ModelError
from fuzzyctl.plants.mujoco.bounds import model_bounds
from fuzzyctl.plants.mujoco.models import model_path
from fuzzyctl.plants.mujoco.plant import JointsPlant


def actuated_joints(model: mujoco.MjModel) -> list[dict[str, str]]:
    """``mujoco.joints = "actuated"``: every hinge and slide that an actuator of the model
    drives through a joint transmission (its first such actuator), in joint order."""
    found: dict[int, str] = {}
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) in (int(mujoco.mjtTrn.mjTRN_JOINT),
                                             int(mujoco.mjtTrn.mjTRN_JOINTINPARENT)):
            found.setdefault(int(model.actuator_trnid[a, 0]),
                             mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"#{a}")
    kinds = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    return [{"name": mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}",
             "actuator": found[j]} for j in sorted(found) if int(model.jnt_type[j]) in kinds]


def complete_joints(data: Mapping[str, Any]) -> dict[str, Any]:
    """A multi-joint spec's data: ``joints = "actuated"`` expanded (each entry gets the
    ``[mujoco.every_joint]`` keys), every joint's [afbc] derived where missing or partial,
    on the model with the actuators fuzzyctl adds."""
    table = dict(data["mujoco"])
    joints, shared = table["joints"], table.pop("every_joint", {})
    if not isinstance(shared, Mapping):
        raise ConfigError(f"mujoco.every_joint must be a table, got {shared!r}")
    if joints == ACTUATED:
        probe = from_data(MujocoConfig, {k: v for k, v in table.items()
                                         if k not in ("joints", "reference_speed")}
                          | {"joint": "_", "actuator": "_"}, where="mujoco")
        joints = actuated_joints(model_for(probe, simulation_of(data)))  # the run's model
        if not joints:
            raise ModelError(f"mujoco.joints = \"actuated\": no actuator of {probe.model} "
                             "drives a hinge or slide; list the joints ([[mujoco.joints]]) "
                             "and fuzzyctl adds their actuators")
    elif shared:
        raise ConfigError("mujoco.every_joint goes with mujoco.joints = \"actuated\"; give a "
                          "listed joint's keys in its own [[mujoco.joints]] table")
    if not isinstance(joints, list) or not all(isinstance(j, Mapping) for j in joints):
        raise ConfigError(f"mujoco.joints must be \"{ACTUATED}\" or a list of tables "
                          f"([[mujoco.joints]]), got {joints!r}")
    entries = [copy.deepcopy(dict(shared)) | dict(j) for j in joints]
    given = [e.pop("afbc", None) for e in entries]
    mj = from_data(MujocoConfig, table | {"joints": entries}, where="mujoco")
    plant = plant_on(mj, model_for(mj, simulation_of(data)))  # checks every joint, actuator
    references = [j.path.faster(mj.reference_speed) for j in mj.joints]
    duration = simulation_of(data).duration
    demands = design_demand(plant, references, duration)
    period = control_period(mj, plant.model)
    for e, g, p, j, ref, demand in zip(entries, given, plant.plants, mj.joints, references,
                                       demands, strict=True):
        if g is not None and not isinstance(g, Mapping):
            raise ConfigError(f"joint {j.name!r}: afbc must be a table, got {g!r}")
        e["afbc"] = copy.deepcopy(dict(g)) if afbc_is_complete(g) else completed_afbc(
            p, g, j, reference=ref, duration=duration, demand=demand, period=period)
    out = dict(data)
    out["mujoco"] = table | {"joints": entries}
    return out


def validate_joints(config: ExperimentConfig, plant: JointsPlant) -> JointsPlant:
    """The multi-joint checks of a run (module docstring) on the plant the run will use
    (:func:`fuzzyctl.config.spec.validate_mujoco` runs them).

    Raises:
        ConfigError: x0 or a joint's [afbc] of the wrong order.
        ModelError: a joint's input gain d q''/d u <= 0 at x0.
    """
    x0 = np.asarray(config.x0, dtype=float)
    layout = ", ".join(p.joint + (" (q, q', tau)" if p.motor else " (q, q')")
                       for p in plant.plants)
    if x0.shape != (plant.order,):
        raise ConfigError(f"x0 must have {plant.order} entries, each joint's in turn: "
                          f"{layout}; got {len(x0)}: {list(x0)}")
    for p, j, xj in zip(plant.plants, config.mujoco.joints, plant.split(x0), strict=True):
        if len(j.afbc.steps) != p.order:
            raise ConfigError(f"joint {j.name!r}: [afbc] has {len(j.afbc.steps)} steps, the "
                              f"joint's chain has order {p.order}; give {p.order} steps, or "
                              "leave them out to derive them")
        check_input_gain(p, xj)
    return plant


def coupling_at(plant: JointsPlant, x0: np.ndarray) -> list[dict[str, float]]:
    """What each joint's robust term must bound at x0, from the model: the bias torque
    (gravity, Coriolis, springs less passive forces: ``qfrc_bias - qfrc_passive``) in
    ctrl units (divided by |gear|), and the inertial coupling sum_{l != j} |M_jl| / M_jj
    over the listed joints (``mj_fullM``): how much of joint l's acceleration leaks into
    joint j."""
    model = plant.model
    data = mujoco.MjData(model)
    plant.set_state(data, x0)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    dofs = [p.indices[1] for p in plant.plants]
    out = []
    for p, dof in zip(plant.plants, dofs, strict=True):
        gear = abs(float(model.actuator_gear[p.actuator_id, 0]))
        bias = float(data.qfrc_bias[dof] - data.qfrc_passive[dof]) / gear
        leak = sum(abs(full[dof, other]) for other in dofs if other != dof) / full[dof, dof]
        out.append({"bias": bias, "inertia": float(leak)})
    return out


def check_joints(path: Path, name: str, config: ExperimentConfig, raw: Mapping[str, Any],
                 plant: JointsPlant) -> SpecReport:
    """``fuzzyctl check`` of a multi-joint spec (:func:`fuzzyctl.config.spec.check_spec` loads and
    validates it): joints, actuators (given or added), each joint's design and coupling at
    x0; warnings for an x0 or a reference past a range. ``name``: as the user named it."""
    mj = config.mujoco
    model = plant.model
    degree = file_uses_degrees(mj.model)
    x0 = np.asarray(config.x0, dtype=float)
    couplings = coupling_at(plant, x0)
    lines = [
        f"spec: {path} (experiment {config.name!r}, multi-joint: decentralised AFBC on "
        f"{plant.n_joints} joints, MuJoCo only)",
        f"model: {mj.model} -> {model_path(mj.model)}",
        f"  overrides: {mj.overrides.summary()}",
        f"physics: step {plant.timestep:g} s, integrator {mj.integrator}",
        f"x0 = {format_values(x0)}: " + ", ".join(
            f"{p.joint} {format_values(xj)}" for p, xj in zip(plant.plants, plant.split(x0),
                                                             strict=True)),
    ]
    raw_joints = (raw.get("mujoco") or {}).get("joints")
    if raw_joints == ACTUATED:
        lines.append('joints: "actuated": every hinge and slide an actuator drives: '
                     + ", ".join(plant.joints))
    warnings: list[str] = []
    listed = set(plant.joints)
    demands = design_demand(plant, config.references, config.simulation.duration)
    period = control_period(mj, model)
    laws = config.build_controller().laws
    sigma = math.sqrt(config.simulation.noise_variance)
    for i, (p, j, ref, xj, c, demand, law) in enumerate(zip(
            plant.plants, mj.joints, config.references, plant.split(x0), couplings, demands,
            laws, strict=True)):
        jid = p.joint_id
        kind = "hinge" if int(model.jnt_type[jid]) == int(mujoco.mjtJoint.mjJNT_HINGE) else (
            "slide")
        unit = "rad" if kind == "hinge" else "m"
        limits = actuator_limits(model, p.actuator)
        gear = float(model.actuator_gear[p.actuator_id, 0])
        span = (range_text(kind, *(float(v) for v in model.jnt_range[jid]), degree)
                if model.jnt_limited[jid] else "unlimited")
        lines.append(f"joint {i + 1} {j.name!r}: {kind}, range {span}")
        lines.append(
            f"  actuator {p.actuator!r}" + (" ADDED by fuzzyctl (MjSpec <motor>)"
                                           if j.added else " (the model's)")
            + f", gear {gear:g}, limits " + (", ".join(
                f"{k} {format_values(v)}" for k, v in limits.items()) if limits else "none")
            + ("" if p.motor is None else
               f"; Python motor M = {p.motor.inductance:g}, H = {p.motor.resistance:g}, "
               f"K_m = {p.motor.back_emf:g} (u = voltage)"))
        lines.append(f"  reference: {_describe(ref)}")
        lines.append(f"  coupling at x0 (the robust term bounds it): bias torque "
                     f"{c['bias']:.4g} (ctrl units), inertia leak sum |M_jl|/M_jj = "
                     f"{c['inertia']:.3g}")
        x1 = model_bounds(model, jid, p.actuator_id, motor=p.motor is not None,
                          held=[q.joint_id for q in plant.plants])["x1"]
        lines.append(f"  verdict bounds of q: [{bound_text(x1['low'])}, {bound_text(x1['high'])}] "
                     f"{unit} ({x1['source']})")
        lines.append(f"  demand: {demand.describe()}")
        if sigma > 0:
            slope = abs(slope_of(law, np.asarray(xj, dtype=float), ref, 0))
            lines.append(f"  measurement noise: each noise sample moves u by about "
                         f"|du/dx_1| sigma = {slope:.4g} x {sigma:.4g} = {slope * sigma:.3g}")
            noisy = (noise_warning(f"joint {j.name!r}: ", slope * sigma, demand)
                     if p.motor is None else None)
            if noisy:
                warnings.append(noisy)
        sampled = joint_loop_gain(law, p, np.asarray(xj, dtype=float), ref, period,
                                  demand.gain_high)
        lines.append(f"  loop gain of one control period (largest input gain along the "
                     f"reference, initial adaptive state): {sampled.describe()}")
        if sampled.value > CHATTER_LOOP_GAIN:
            warnings.append(f"joint {j.name!r}: " + sampled.warning().replace(
                "lower the last step's gains", f"lower mujoco.joints.{i}.afbc.steps."
                f"{len(j.afbc.steps) - 1}.k and its thetahat (theta_nominal) or raise its lam"))
        if demand_warning(demand):
            warnings.append(demand_warning(demand))
        expected = expected_error(j.afbc, demand, ref, config.simulation.duration)
        if error_line(expected):
            lines.append("  " + error_line(expected))
        warning = error_warning(f"joint {j.name!r}: ", expected,
                                f"mujoco.joints.{i}.afbc.steps.0.k")
        if warning:
            warnings.append(warning)
        afbc = j.afbc
        lines.append(f"  afbc: gamma_power = {afbc.gamma_power}, feedforward = "
                     f"{str(afbc.feedforward).lower()}")
        for s, step in enumerate(afbc.steps):
            lines.append("  " + step_line(s, step, afbc.feedforward))
        ranges = state_ranges(p, ref, config.simulation.duration)
        lines.append("    derived ranges: " + "; ".join(
            f"x_{r + 1} {span.describe()}" for r, span in enumerate(ranges)))
        if model.jnt_limited[jid]:
            lo, hi = (float(v) for v in model.jnt_range[jid])
            if not lo <= xj[0] <= hi:
                warnings.append(f"joint {j.name!r}: x0 = {xj[0]:g} {unit} is outside its "
                                f"range {span}")
            y = ref(np.linspace(0.0, config.simulation.duration, 2001))
            if y.min() < lo or y.max() > hi:
                warnings.append(f"joint {j.name!r}: its reference spans [{y.min():.3g}, "
                                f"{y.max():.3g}], beyond its range {span}")
        if limits and abs(c["bias"]) > 0.8 * min(abs(v) for lim in limits.values()
                                                  for v in lim):
            warnings.append(f"joint {j.name!r}: holding it at x0 takes {abs(c['bias']):.3g} "
                            "of its actuator's limits: little is left to track")
    touching = contact_warning(plant, x0)
    if touching:
        warnings.append(touching)
    used = {p.actuator_id for p in plant.plants}
    for a in range(model.nu):
        if a in used:
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a) or f"#{a}"
        kind = mujoco.mjtTrn(int(model.actuator_trntype[a])).name.removeprefix("mjTRN_")
        warnings.append(f"actuator {name!r} ({kind.lower()} transmission) drives no listed "
                        "joint: no controller uses it and its ctrl stays 0 in the run")
    bounds = model_bounds(model, plant.plants[0].joint_id, plant.plants[0].actuator_id)
    others = [(line, w) for line, w in dof_lines(model, bounds, degree)
              if not any(line.startswith(f"joint {name!r} ") for name in listed)]
    lines.append("degrees of freedom outside the controllers' states:"
                 + (" none" if not others else ""))
    lines += [f"  {line}" for line, _ in others]
    warnings += [w for _, w in others if w]
    lines.append(f"ok: run it with `fuzzyctl run {name} --backend mujoco`")
    return SpecReport(path, config, model_path(mj.model), tuple(lines), tuple(warnings))


def _describe(path: Any) -> str:
    if isinstance(path, SineSum):
        terms = " + ".join(f"{a:g} sin({w:g} t + {p:g})" for a, w, p in zip(
            path.amplitudes, path.frequencies, path.phases or (0.0,) * len(path.amplitudes),
            strict=True))
        return f"sine sum y_m = {path.offset:g}" + (f" + {terms}" if terms else "")
    pace = "" if path.speed == 1.0 else (
        f" at speed {path.speed:g}: reached at t = {format_values(path.scaled_times)} s")
    return (f"{path.kind} trajectory through {len(path.times)} waypoints: t = "
            f"{format_values(path.times)} s, q = {format_values(path.positions)}{pace}")
