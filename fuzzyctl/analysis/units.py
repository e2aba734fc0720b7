"""Units of what the plots, tables and videos show, and readable names for config keys.

A run's output ``y = x_1`` and control ``u`` have the units of its plant:

| plant | y | u |
|---|---|---|
| Ex. 1 cart-pole (analytic, or ``cart_force`` in MuJoCo) | rad | N (force on the cart) |
| Ex. 2 second-order system (abstract) | none | none |
| Ex. 3 one-link arm with the DC motor | rad | V (armature voltage) |
| a MuJoCo joint without a motor | rad (hinge) or m (slide) | N m (on a hinge) or N (on a slide) |

For a MuJoCo actuator whose ctrl is scaled (``gear`` x ``gainprm``, e.g. dm_control's
cart-pole) ``u`` is the ctrl and the unit says what one unit of it applies ("1 = -10 N":
dm_control's gear 10, flipped by the spec). :func:`fuzzyctl.runner.run_units` stores these
in ``traj.meta["units"]`` so that a saved run is plotted with its units later
(:func:`trajectory_units`).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

#: (output, control) units of the analytic plants (:data:`fuzzyctl.plants.analytic.PLANTS`).
ANALYTIC_UNITS = {
    "cartpole": ("rad", "N"),
    "second_order": ("", ""),
    "one_link_arm": ("rad", "V"),
}


@dataclass(frozen=True)
class Units:
    """Units of x_1 (``output``), of u (``control``), and the other joints a MuJoCo run
    recorded in ``traj.qpos`` (``joints``: name -> (qpos address, unit)), e.g. the cart."""

    output: str = ""
    control: str = ""
    joints: tuple[tuple[str, int, str], ...] = ()

    def to_data(self) -> dict:
        return asdict(self) | {"joints": [list(j) for j in self.joints]}

    @classmethod
    def from_data(cls, data: Mapping[str, Any] | None) -> Units:
        if not data:
            return cls()
        joints = tuple((str(n), int(a), str(u)) for n, a, u in data.get("joints", ()))
        return cls(str(data.get("output", "")), str(data.get("control", "")), joints)


def label(name: str, unit: str) -> str:
    """``name (unit)``, or ``name`` alone for a quantity without a unit."""
    return f"{name} ({unit})" if unit else name


def mujoco_units(model, joint: str, actuator: str, *, motor: bool) -> Units:
    """Units of a MuJoCo plant: x_1 from the joint's type, u from the motor (V) or the
    actuator's joint (N m on a hinge, N on a slide, times its ctrl scale when not 1),
    and every other hinge or slide joint with its unit."""
    import mujoco

    from fuzzyctl.plants.mujoco.models import actuator_id, joint_id

    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)

    def joint_unit(j: int) -> str:
        return {hinge: "rad", slide: "m"}.get(int(model.jnt_type[j]), "")

    jid = joint_id(model, joint)
    if motor:
        control = "V"
    else:
        act = actuator_id(model, actuator)
        force = "N"
        if int(model.actuator_trntype[act]) in (int(mujoco.mjtTrn.mjTRN_JOINT),
                                                int(mujoco.mjtTrn.mjTRN_JOINTINPARENT)):
            driven = int(model.actuator_trnid[act, 0])
            force = "N m" if int(model.jnt_type[driven]) == hinge else "N"
        scale = float(model.actuator_gear[act, 0]) * float(model.actuator_gainprm[act, 0])
        control = force if abs(scale - 1.0) < 1e-12 else f"1 = {scale:g} {force}"
    return Units(joint_unit(jid), control, other_joints(model, int(model.jnt_qposadr[jid])))


def other_joints(model, qpos_address: int) -> tuple[tuple[str, int, str], ...]:
    """Every hinge or slide joint but the one at ``qpos_address``: (name, qpos address,
    unit), e.g. the cart-pole's cart_slide (m) beside its pole hinge."""
    import mujoco

    units = {int(mujoco.mjtJoint.mjJNT_HINGE): "rad", int(mujoco.mjtJoint.mjJNT_SLIDE): "m"}
    out = []
    for j in range(model.njnt):
        kind, address = int(model.jnt_type[j]), int(model.jnt_qposadr[j])
        if kind in units and address != qpos_address:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}"
            out.append((name, address, units[kind]))
    return tuple(out)


def analytic_units(plant: str | None) -> Units:
    """Units of an analytic plant by name; none for an unknown one."""
    output, control = ANALYTIC_UNITS.get(plant or "", ("", ""))
    return Units(output, control)


def trajectory_units(traj) -> Units:
    """The units a run stored in ``traj.meta["units"]`` (none for older runs)."""
    return Units.from_data(getattr(traj, "meta", {}).get("units"))


# ------------------------------------------------------------------- readable config keys

_SECTIONS = {"afbc": "AFBC", "iafc": "IAFC", "ideal": "ideal", "simulation": "",
             "plant_params": "", "mujoco": "", "reference": "reference"}
#: Leaf keys with a symbol or a plain name (AFBC's step fields: fuzzyctl.laws.afbc).
_LEAVES = {
    "k": "gain k_{i}", "rate_theta": "rate Γ_{i}2 (θ̂)", "rate_psi": "rate Γ_{i}1 (ψ)",
    "sigma_theta": "leakage δ_{i}2", "sigma_psi": "leakage δ_{i}1", "gamma": "γ_{i}",
    "lam": "λ_{i}", "coupling": "coupling", "seed": "seed", "duration": "horizon (s)",
    "step": "step (s)", "noise_variance": "noise variance", "pole_mass": "pole mass (kg)",
    "half_length": "pole half-length (m)", "cart_mass": "cart mass (kg)",
    "mass_scale": "mass ×", "length_scale": "length ×", "mass": "mass (kg)",
    "frictionloss": "dry friction", "damping": "damping", "timestep": "physics step (s)",
}


def readable_key(key: str, data: Mapping[str, Any] | None = None) -> str:
    """A config key as an axis name: ``mujoco.overrides.bodies.0.length_scale`` ->
    ``pole length ×`` (the list entry's ``name`` looked up in ``data``, the config's
    data, when given), ``afbc.steps.1.k`` -> ``AFBC gain k_2``."""
    parts = key.split(".")
    step = None
    owner = ""
    node: Any = data
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, Mapping):
            node = node.get(part)
        elif isinstance(node, Sequence) and not isinstance(node, str) and part.isdigit():
            node = node[int(part)] if int(part) < len(node) else None
        else:
            node = None
        if part.isdigit():
            if parts[i - 1] == "steps":
                step = int(part) + 1
            elif isinstance(node, Mapping) and node.get("name"):
                owner = str(node["name"])
            else:
                owner = f"{parts[i - 1].rstrip('s')} {part}"
    leaf = _LEAVES.get(parts[-1], parts[-1].replace("_", " "))
    leaf = re.sub(r"_?\{i\}", "", leaf) if step is None else leaf.replace("{i}", str(step))
    head = _SECTIONS.get(parts[0], parts[0])
    words = [w for w in (head if head in ("AFBC", "IAFC", "ideal") else "", owner, leaf) if w]
    return " ".join(words) if len(parts) > 1 else leaf
