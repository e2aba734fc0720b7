"""Declarative variants of any MuJoCo model: typed overrides applied to a ``mujoco.MjSpec``.

A variant is a :class:`ModelOverrides`: lists of per-element overrides, each naming its
target by MuJoCo name, plus an optional physics step. Built from plain data (a TOML table)
with :func:`parse_overrides`, applied to a loaded spec with :func:`apply_overrides`, or
compiled from a ``[mujoco]`` table's ``overrides`` by
:func:`fuzzyctl.plants.mujoco.plant.configured_model`::

    [[overrides.joints]]
    name = "pole_hinge"
    frictionloss = 0.005            # N m (hinge) -- N on a slide joint

    [[overrides.bodies]]
    name = "pole"
    length_scale = 1.3              # see BodyOverride: the whole body scaled, mass kept

    [[overrides.geoms]]
    name = "stop_left"
    conaffinity = 2                 # collide with the cart (contype 2)

Nothing here is specific to a model: the same tables serve the packaged cart-pole and arm
and any user MJCF. What each field means, in the model's units:

==========  ==============  =================================================================
element     field           effect (units)
==========  ==============  =================================================================
body        mass            new mass (kg); inertia scaled by new / old mass, CoM kept
body        mass_scale      mass and inertia times this factor, CoM kept
body        length_scale    body scaled geometrically by s about its frame origin, mass kept
joint       frictionloss    dry friction: N (slide) or N m (hinge)
joint       damping         viscous damping: N s/m (slide) or N m s/rad (hinge)
joint       armature        reflected inertia: kg (slide) or kg m^2 (hinge)
geom        contype         collision bitmask (int); contact needs (contype_a & conaffinity_b)
geom        conaffinity     or (contype_b & conaffinity_a) non-zero
geom        pos             position in the parent body's frame (m)
geom        friction        (sliding, torsional, rolling) contact friction
actuator    gear            first gear entry (for joint transmissions, the only one)
actuator    ctrlrange       (lo, hi) clamp of ``ctrl`` (ctrl units), sets ctrllimited
actuator    forcerange      (lo, hi) clamp of ``actuator_force`` (N or N m), sets forcelimited
(option)    timestep        physics step h (s)
==========  ==============  =================================================================

Mass and inertia. The body's inertial (mass, CoM, principal inertia and its orientation) is
first read from the *compiled* nominal model, so it is the same whether the MJCF gives an
``<inertial>`` or lets MuJoCo infer one from the geoms, and is then written back explicitly
(``explicitinertial``), so scaling geoms never changes the mass through their density.

``length_scale`` s, exactly: every position and size inside the body is multiplied by s
(geom ``pos``, ``fromto`` and ``size``, radii included; site ``pos`` and ``size``; joint
``pos``; the CoM ``ipos``; the ``pos`` of child bodies, which stay attached at the scaled
point but are not scaled themselves). The mass is kept, so the inertia about the CoM is
multiplied by s^2 in every component, which is exact for a geometric scaling at fixed mass.
For a uniform rod of length L pivoted at one end (the cart-pole's pole, L = 2 l = 1 m),
"length +30 %" therefore means: L -> 1.3 L, CoM L/2 -> 1.3 L/2 from the hinge, inertia about
the centre m L^2/12 -> m (1.3 L)^2/12, mass unchanged (a longer, thinner-walled rod).
Cameras and lights in the body are not moved (they are not physics). Bodies with mesh,
height-field or SDF geoms or with ``<frame>`` children are refused: their shapes cannot be
scaled from here.

Names are checked before anything changes: a wrong one raises
:class:`~fuzzyctl.errors.ModelError` listing the names of that kind, and the spec is left
as it was. Values are checked when the overrides are built (:class:`ConfigError`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from fuzzyctl.core.data import from_data, to_data
from fuzzyctl.errors import ConfigError, ModelError
from fuzzyctl.plants.mujoco.callback import callbacks_suspended

_UNSCALABLE_GEOMS = {
    mujoco.mjtGeom.mjGEOM_MESH: "mesh",
    mujoco.mjtGeom.mjGEOM_HFIELD: "height field",
    mujoco.mjtGeom.mjGEOM_SDF: "SDF",
}


def _positive(where: str, value: float | None) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{where} must be finite and > 0, got {value}")


def _non_negative(where: str, value: float | None) -> None:
    if value is not None and not (math.isfinite(value) and value >= 0):
        raise ConfigError(f"{where} must be finite and >= 0, got {value}")


def _range(where: str, value: tuple[float, float] | None) -> None:
    if value is None:
        return
    lo, hi = value
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ConfigError(f"{where} must be two finite numbers lo < hi, got {list(value)}")


def _set_fields(entry: Any) -> str:
    """``name: field=value, ...`` for the fields that are set."""
    parts = [
        f"{f.name}={_short(getattr(entry, f.name))}"
        for f in dataclasses.fields(entry)
        if f.name != "name" and getattr(entry, f.name) is not None
    ]
    return f"{entry.name}: {', '.join(parts) or 'no change'}"


def _short(value: Any) -> str:
    if isinstance(value, tuple):
        return "(" + ", ".join(_short(v) for v in value) + ")"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


@dataclass(frozen=True)
class BodyOverride:
    """Mass or size of body ``name`` (module docstring: what ``length_scale`` changes).

    Attributes:
        name: the body's MuJoCo name.
        mass: new mass (kg), inertia scaled by the same ratio; exclusive with mass_scale.
        mass_scale: mass and inertia multiplied by this (> 0).
        length_scale: geometric scale s of the body at fixed mass (> 0): positions and
            sizes times s, inertia times s^2. Combined with a mass change, both apply.
    """

    name: str
    mass: float | None = None
    mass_scale: float | None = None
    length_scale: float | None = None

    def __post_init__(self) -> None:
        if self.mass is not None and self.mass_scale is not None:
            raise ConfigError(f"body {self.name!r}: give mass or mass_scale, not both")
        _positive(f"body {self.name!r} mass", self.mass)
        _positive(f"body {self.name!r} mass_scale", self.mass_scale)
        _positive(f"body {self.name!r} length_scale", self.length_scale)


@dataclass(frozen=True)
class JointOverride:
    """Passive properties of joint ``name`` (units of the joint: slide m, hinge rad).

    Attributes:
        name: the joint's MuJoCo name.
        frictionloss: dry (Coulomb) friction, N or N m, >= 0.
        damping: viscous damping, N s/m or N m s/rad, >= 0 (replaces the model's value).
        armature: added reflected inertia, kg or kg m^2, >= 0.
    """

    name: str
    frictionloss: float | None = None
    damping: float | None = None
    armature: float | None = None

    def __post_init__(self) -> None:
        for field in ("frictionloss", "damping", "armature"):
            _non_negative(f"joint {self.name!r} {field}", getattr(self, field))


@dataclass(frozen=True)
class GeomOverride:
    """Contact and placement of geom ``name``.

    Attributes:
        name: the geom's MuJoCo name.
        contype, conaffinity: collision bitmasks (>= 0); two geoms of different bodies can
            touch when (contype_a & conaffinity_b) or (contype_b & conaffinity_a) is non-zero.
        pos: position (m) in the parent body's frame.
        friction: (sliding, torsional, rolling) friction coefficients, >= 0.
    """

    name: str
    contype: int | None = None
    conaffinity: int | None = None
    pos: tuple[float, float, float] | None = None
    friction: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        for field in ("contype", "conaffinity"):
            value = getattr(self, field)
            if value is not None and value < 0:
                raise ConfigError(f"geom {self.name!r} {field} must be >= 0, got {value}")
        if self.pos is not None and not all(math.isfinite(v) for v in self.pos):
            raise ConfigError(f"geom {self.name!r} pos must be finite, got {list(self.pos)}")
        if self.friction is not None:
            for v in self.friction:
                _non_negative(f"geom {self.name!r} friction", v)


@dataclass(frozen=True)
class ActuatorOverride:
    """Gear and limits of actuator ``name``.

    Attributes:
        name: the actuator's MuJoCo name.
        gear: the first gear entry (finite, non-zero).
        ctrlrange: (lo, hi): MuJoCo clamps ``ctrl`` to it before computing the force.
        forcerange: (lo, hi): MuJoCo clamps ``actuator_force`` (N or N m) to it.
    """

    name: str
    gear: float | None = None
    ctrlrange: tuple[float, float] | None = None
    forcerange: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.gear is not None and not (math.isfinite(self.gear) and self.gear != 0):
            raise ConfigError(f"actuator {self.name!r} gear must be finite and non-zero, "
                              f"got {self.gear}")
        _range(f"actuator {self.name!r} ctrlrange", self.ctrlrange)
        _range(f"actuator {self.name!r} forcerange", self.forcerange)


@dataclass(frozen=True)
class ModelOverrides:
    """Everything a variant changes in a model; empty = the nominal model.

    Attributes:
        bodies, joints, geoms, actuators: per-element overrides (one entry per name).
        timestep: physics step h (s); None keeps the config's step.
    """

    bodies: tuple[BodyOverride, ...] = ()
    joints: tuple[JointOverride, ...] = ()
    geoms: tuple[GeomOverride, ...] = ()
    actuators: tuple[ActuatorOverride, ...] = ()
    timestep: float | None = None

    def __post_init__(self) -> None:
        _positive("timestep", self.timestep)
        for kind in ("bodies", "joints", "geoms", "actuators"):
            names = [entry.name for entry in getattr(self, kind)]
            repeated = sorted({n for n in names if names.count(n) > 1})
            if repeated:
                raise ConfigError(
                    f"{kind}: {repeated[0]!r} is overridden twice; merge its entries into one"
                )

    @property
    def empty(self) -> bool:
        return self == ModelOverrides()

    def summary(self) -> str:
        """One line: ``joint pole_hinge: frictionloss=0.005; ...`` (or ``nominal``)."""
        parts = [
            f"{kind} {_set_fields(entry)}"
            for kind, entries in (("body", self.bodies), ("joint", self.joints),
                                  ("geom", self.geoms), ("actuator", self.actuators))
            for entry in entries
        ]
        if self.timestep is not None:
            parts.append(f"timestep={self.timestep:g} s")
        return "; ".join(parts) or "nominal"

    def to_data(self) -> dict:
        """Plain data that :func:`parse_overrides` reads back."""
        return to_data(self)


def parse_overrides(data: Mapping[str, Any] | None, *, where: str = "overrides") -> ModelOverrides:
    """A :class:`ModelOverrides` from a TOML-style table (None or {} = nominal).

    Raises:
        ConfigError: an unknown key (the message names it and the allowed keys) or a value
            of the wrong type or range.
    """
    return from_data(ModelOverrides, data or {}, where=where)


# --------------------------------------------------------------------------- applying


def _check_names(kind: str, plural: str, wanted: Sequence[str],
                 elements: Sequence[Any]) -> None:
    available = [e.name for e in elements if e.name]
    missing = [name for name in wanted if name not in available]
    if missing:
        raise ModelError(
            f"model has no {kind} named {missing[0]!r}; its {plural} are {available}"
        )


def compile_spec(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile with the control callback suspended (safe inside another rollout)."""
    with callbacks_suspended():
        try:
            return spec.compile()
        except ValueError as error:
            raise ModelError(f"MuJoCo cannot compile the variant: {error}") from error


def _scale_body(body: mujoco.MjsBody, s: float) -> None:
    for geom in body.geoms:
        if geom.type in _UNSCALABLE_GEOMS:
            raise ModelError(
                f"length_scale on body {body.name!r}: geom {geom.name or '<unnamed>'!r} is a "
                f"{_UNSCALABLE_GEOMS[geom.type]}, whose shape cannot be scaled here; scale "
                "the asset instead"
            )
    if body.frames:
        raise ModelError(
            f"length_scale on body {body.name!r}: it has <frame> children, which are not "
            "scaled; flatten them into the elements' own pos/quat first"
        )
    for geom in body.geoms:
        geom.pos = np.asarray(geom.pos) * s
        geom.size = np.asarray(geom.size) * s
        fromto = np.asarray(geom.fromto)
        if not np.isnan(fromto[0]):
            geom.fromto = fromto * s
    for site in body.sites:
        site.pos = np.asarray(site.pos) * s
        site.size = np.asarray(site.size) * s
    for joint in body.joints:
        joint.pos = np.asarray(joint.pos) * s
    for child in body.bodies:
        child.pos = np.asarray(child.pos) * s


def _apply_bodies(spec: mujoco.MjSpec, entries: Sequence[BodyOverride]) -> None:
    if not entries:
        return
    if spec.compiler.inertiafromgeom == mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_TRUE:
        raise ModelError(
            'the model sets <compiler inertiafromgeom="true">, which ignores explicit '
            'inertials, so body masses cannot be overridden; use inertiafromgeom="auto"'
        )
    nominal = compile_spec(spec.copy())  # the inertials as MuJoCo computes them
    for entry in entries:
        compiled = nominal.body(entry.name)
        mass = float(compiled.mass[0])
        ipos = np.array(compiled.ipos, dtype=float)
        inertia = np.array(compiled.inertia, dtype=float)
        iquat = np.array(compiled.iquat, dtype=float)
        if entry.mass is not None or entry.mass_scale is not None:
            factor = entry.mass_scale if entry.mass_scale is not None else entry.mass / mass
            if not mass > 0:
                raise ModelError(f"body {entry.name!r} has mass {mass}: nothing to scale; give "
                                 "it an <inertial> first")
            mass, inertia = mass * factor, inertia * factor
        body = spec.body(entry.name)
        if entry.length_scale is not None:
            s = entry.length_scale
            _scale_body(body, s)
            ipos, inertia = ipos * s, inertia * s * s
        body.explicitinertial = True
        body.mass = mass
        body.ipos = ipos
        body.iquat = iquat
        body.inertia = inertia
        body.fullinertia = [math.nan, 0.0, 0.0, 0.0, 0.0, 0.0]


def _limited(value: bool) -> mujoco.mjtLimited:
    return mujoco.mjtLimited.mjLIMITED_TRUE if value else mujoco.mjtLimited.mjLIMITED_FALSE


def apply_overrides(spec: mujoco.MjSpec, overrides: ModelOverrides) -> mujoco.MjSpec:
    """Apply ``overrides`` to ``spec`` in place and return it (compile it afterwards).

    Every name is checked first; on a wrong name nothing is changed.

    Raises:
        ModelError: a name the spec does not have (the message lists that kind's names), a
            body that cannot be scaled, or a nominal spec that does not compile.
    """
    _check_names("body", "bodies", [e.name for e in overrides.bodies], spec.bodies)
    _check_names("joint", "joints", [e.name for e in overrides.joints], spec.joints)
    _check_names("geom", "geoms", [e.name for e in overrides.geoms], spec.geoms)
    _check_names("actuator", "actuators", [e.name for e in overrides.actuators],
                 spec.actuators)
    _apply_bodies(spec, overrides.bodies)
    for entry in overrides.joints:
        joint = spec.joint(entry.name)
        if entry.frictionloss is not None:
            joint.frictionloss = entry.frictionloss
        if entry.damping is not None:  # MuJoCo 4: (linear, polynomial terms...); set linear
            damping = np.array(joint.damping, dtype=float)
            damping[0] = entry.damping
            joint.damping = damping
        if entry.armature is not None:
            joint.armature = entry.armature
    for entry in overrides.geoms:
        geom = spec.geom(entry.name)
        if entry.contype is not None:
            geom.contype = entry.contype
        if entry.conaffinity is not None:
            geom.conaffinity = entry.conaffinity
        if entry.pos is not None:
            geom.pos = list(entry.pos)
        if entry.friction is not None:
            geom.friction = list(entry.friction)
    for entry in overrides.actuators:
        actuator = spec.actuator(entry.name)
        if entry.gear is not None:
            gear = np.array(actuator.gear, dtype=float)
            gear[0] = entry.gear
            actuator.gear = gear
        if entry.ctrlrange is not None:
            actuator.ctrllimited = _limited(True)
            actuator.ctrlrange = list(entry.ctrlrange)
        if entry.forcerange is not None:
            actuator.forcelimited = _limited(True)
            actuator.forcerange = list(entry.forcerange)
    if overrides.timestep is not None:
        spec.option.timestep = overrides.timestep
    return spec
