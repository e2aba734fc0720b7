"""Disturbances: one library on three entry points, compiled, seeded.

Every engine (the analytic simulator, MuJoCo's callback engine and its compiled engine)
runs the kernels below on one packed :class:`DisturbancePlan`, so a disturbance means the
same thing everywhere. Entry points:

* ``"input"``: added to the actuator command (the law's u, after its limit): a force on
  the cart in Ex. 1, the armature voltage with a motor (Ex. 3), a torque otherwise.
* ``"output"``: added to the measurement of state ``state`` (0 = y = x_1) that the law
  sees (not to the recorded true state).
* ``"dynamics"``: a force (N) or torque (N m) on the plant. On MuJoCo it is applied to the
  named ``body`` at its centre of mass through ``mjData.xfrc_applied`` (world frame,
  along ``direction``; ``torque = true`` for a torque). On the analytic plants, which have
  no bodies, it is a generalised force Q on the coordinate x_1: x_2' += Q / I(x), with
  I the plant's inertia for that coordinate (:func:`fuzzyctl.plants.analytic.inertia`:
  m l^2 (4/3 - m cos^2 x_1 / (m_c + m)) on the cart-pole, D on the arm, 1 for Ex. 2). A
  torque on MuJoCo's pole about its hinge axis is exactly that Q (tests compare them).

Kinds (each active on the sample window [start, stop), times rounded to the step grid):

========== ==================================================================== ========
kind       value                                                                keys
========== ==================================================================== ========
impulse    ``impulse / duration`` for ``duration`` (one step if not given) from  impulse,
           ``start``: a push whose integral is ``impulse`` (N s for a force)     duration
step       ``value`` from ``start`` (until ``stop``)                             value
white      Gaussian, ``mean``, ``std``, a new draw every step                    mean, std
uniform    uniform on [``low``, ``high``], a new draw every step                 low, high
periodic   ``offset + sum a_k sin(w_k t + phase_k)`` (the reference's sine sums) amplitudes..
held       ``distribution`` (gaussian: mean, std; uniform: low, high), a new     period
           draw every ``period`` s, held in between
========== ==================================================================== ========

When a value is taken: every kind but ``periodic`` is a function of the step index k, held
over the step (a zero-order hold, exact for an impulse: force x step = impulse). A
periodic input is a known function of time and is evaluated at every stage of the
integrator (RK4's four times), as the paper's D(t) is; periodic output and dynamics values
are taken at t_k (MuJoCo holds ``xfrc_applied`` over a step; the analytic simulator holds
the dynamics entry likewise, so the two agree).

Random draws are made once per run, before it starts (numpy's default generator). A
disturbance's ``seed`` fixes its own draws; without one, disturbance i of a run draws from
``default_rng([seed, i + 1])`` with the run's seed, so ``--seed`` changes them all. The
legacy measurement noise (``simulation.noise_variance``, ``noise_period``) is a ``held``
Gaussian output disturbance drawn from ``default_rng(seed)``, as it always was.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import Literal, NamedTuple

import numpy as np
from numba import njit

from fuzzyctl.core.taylor import INLINE
from fuzzyctl.errors import ConfigError

ENTRIES = ("input", "output", "dynamics")
KINDS = ("impulse", "step", "white", "uniform", "periodic", "held")
INPUT, OUTPUT, DYNAMICS = 0, 1, 2
IMPULSE, STEP, WHITE, UNIFORM, PERIODIC, HELD = range(6)

# columns of DisturbancePlan.rows
ENTRY, KIND, TARGET, K0, K1, VALUE, HOLD, FIRST, COUNT, DIR = 0, 1, 2, 3, 4, 5, 6, 7, 8, 9
N_COLUMNS = DIR + 6  # the wrench direction: force x, y, z, torque x, y, z (world frame)
# columns of DisturbancePlan.terms (a periodic disturbance's sines)
ROW, AMPLITUDE, FREQUENCY, PHASE = 0, 1, 2, 3

#: the keys each kind reads, besides entry, kind, start, stop, seed and the entry's own
KIND_KEYS = {
    "impulse": ("impulse", "duration"),
    "step": ("value",),
    "white": ("mean", "std"),
    "uniform": ("low", "high"),
    "periodic": ("amplitudes", "frequencies", "phases", "offset"),
    "held": ("distribution", "mean", "std", "low", "high", "period"),
}
ENTRY_KEYS = {"input": (), "output": ("state",), "dynamics": ("body", "direction", "torque")}


@dataclass(frozen=True)
class Disturbance:
    """One disturbance (module docstring): what, where, when. Units: those of the entry
    point (the actuator command's, the measured state's, N or N m); times in s.

    Attributes:
        kind: impulse, step, white, uniform, periodic or held.
        entry: input, output or dynamics.
        start: active from this time (impulse: the push's time).
        stop: active until this time (exclusive); None: to the end.
        impulse: impulse's integral (N s on a force, N m s on a torque).
        duration: impulse: spread over this long (whole steps); None: one step.
        value: step's value.
        mean, std: white, held (gaussian).
        low, high: uniform, held (uniform).
        distribution: held: "gaussian" or "uniform".
        period: held: a new draw every this many seconds (a whole number of steps).
        amplitudes, frequencies, phases, offset: periodic (rad/s, rad).
        state: output: the measured state it is added to (0-based; 0 = y).
        body: dynamics on MuJoCo: the body pushed, at its centre of mass.
        direction: dynamics on MuJoCo: world-frame direction (scaled, not normalised).
        torque: dynamics on MuJoCo: a torque about ``direction`` instead of a force.
        seed: the seed of this disturbance's draws; None: derived from the run's seed.
    """

    kind: Literal["impulse", "step", "white", "uniform", "periodic", "held"]
    entry: Literal["input", "output", "dynamics"] = "input"
    start: float = 0.0
    stop: float | None = None
    impulse: float = 0.0
    duration: float | None = None
    value: float = 0.0
    mean: float = 0.0
    std: float = 0.0
    low: float = 0.0
    high: float = 0.0
    distribution: Literal["gaussian", "uniform"] = "gaussian"
    period: float | None = None
    amplitudes: tuple[float, ...] = ()
    frequencies: tuple[float, ...] = ()
    phases: tuple[float, ...] = ()
    offset: float = 0.0
    state: int = 0
    body: str = ""
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    torque: bool = False
    seed: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"unknown disturbance kind {self.kind!r}; available: "
                              f"{', '.join(KINDS)}")
        if self.entry not in ENTRIES:
            raise ConfigError(f"unknown disturbance entry {self.entry!r}; available: "
                              f"{', '.join(ENTRIES)}")
        allowed = {"kind", "entry", "start", "stop", "seed", *KIND_KEYS[self.kind],
                   *ENTRY_KEYS[self.entry]}
        for f in fields(self):
            if f.name not in allowed and getattr(self, f.name) != f.default:
                raise ConfigError(
                    f"{f.name} is not a key of a {self.kind} disturbance on the {self.entry}; "
                    f"its keys: {', '.join(sorted(allowed))}")
        if self.start < 0 or (self.stop is not None and self.stop <= self.start):
            raise ConfigError(f"a disturbance needs 0 <= start < stop, got start "
                              f"{self.start}, stop {self.stop}")
        for name in ("std", "duration", "period"):
            value = getattr(self, name)
            if value is not None and (value < 0 or (name != "std" and value == 0)):
                raise ConfigError(f"disturbance {name} must be {'>=' if name == 'std' else '>'}"
                                  f" 0, got {value}")
        if self.low > self.high:
            raise ConfigError(f"disturbance low {self.low} is above high {self.high}")
        if self.kind == "held" and self.period is None:
            raise ConfigError("a held disturbance needs period (s): a new draw every period")
        n = len(self.amplitudes)
        if len(self.frequencies) != n or (self.phases and len(self.phases) != n):
            raise ConfigError(
                "disturbance amplitudes, frequencies and phases must have equal lengths, got "
                f"{n}, {len(self.frequencies)}, {len(self.phases)}")
        if self.state < 0:
            raise ConfigError(f"disturbance state must be >= 0, got {self.state}")
        if self.entry == "dynamics" and not any(self.direction):
            raise ConfigError("a dynamics disturbance needs a nonzero direction")
        if self.seed is not None and self.seed < 0:
            raise ConfigError(f"disturbance seed must be >= 0, got {self.seed}")


class DisturbancePlan(NamedTuple):
    """Disturbances packed for the compiled kernels (:func:`pack`).

    rows: one per disturbance (columns ENTRY .. DIR+5: entry, kind, target (state index,
    MuJoCo body id), first and last+1 sample, value (impulse's force, step's value, a
    periodic's offset), steps per draw, first draw in ``samples`` and their count, wrench
    direction); samples: every random draw, already scaled; terms: the periodic sines
    (row, amplitude, frequency, phase)."""

    rows: np.ndarray
    samples: np.ndarray
    terms: np.ndarray


def _steps(time: float, h: float) -> int:
    return int(round(time / h))


def _whole(period: float, h: float, what: str) -> int:
    m = _steps(period, h)
    if m < 1 or abs(period / h - m) > 1e-9 * max(1.0, period / h):
        raise ConfigError(f"{what} {period} must be a whole multiple (>= 1) of the step {h}")
    return m


def pack(disturbances: Sequence[Disturbance], *, h: float, steps: int, seed: int,
         order: int, body_id: Callable[[str], int] | None = None,
         noise_variance: float = 0.0, noise_steps: int = 1,
         extra: Sequence[Disturbance] = ()) -> DisturbancePlan:
    """The run's disturbances for the kernels, random draws made (module docstring).

    Args:
        disturbances: as configured; h, steps: the run's step and last sample.
        seed: the run's seed; order: the plant's order (output ``state`` < order).
        body_id: a dynamics disturbance's body name -> id (MuJoCo; raises for an unknown
            name); None: analytic plants (the body is not used).
        noise_variance, noise_steps: the legacy measurement noise on x_1 (a held Gaussian,
            drawn from ``default_rng(seed)``), first when given.
        extra: disturbances configured elsewhere (``mujoco.input_disturbance``), packed
            next; they do not shift the seeds of ``disturbances``.

    Raises:
        ConfigError: an output state outside the plant, a period or duration that is not a
            whole number of steps, an unknown body.
    """
    rows, samples, terms = [], [], []
    end = steps + 1
    if noise_variance > 0:
        count = steps // noise_steps + 1
        draws = np.random.default_rng(seed).normal(0.0, float(np.sqrt(noise_variance)),
                                                   size=count)
        rows.append(_row(OUTPUT, HELD, 0, 0, end, 0.0, noise_steps, len(samples), count))
        samples.extend(draws)
    items = [(f"mujoco.input_disturbance[{j}]", [seed, 0, j], d) for j, d in enumerate(extra)]
    items += [(f"simulation.disturbances[{i}]", [seed, i + 1], d)
              for i, d in enumerate(disturbances)]
    for where, derived, d in items:
        k0 = _steps(d.start, h)
        k1 = end if d.stop is None else min(end, max(_steps(d.stop, h), k0 + 1))
        target = 0
        if d.entry == "output":
            if d.state >= order:
                raise ConfigError(f"{where}.state {d.state} is outside the plant's "
                                  f"{order} states (0..{order - 1})")
            target = d.state
        elif d.entry == "dynamics" and body_id is not None:
            target = body_id(d.body)
        rng = np.random.default_rng(d.seed if d.seed is not None else derived)
        value, hold, first, count = 0.0, 1, len(samples), 0
        if d.kind == "impulse":
            n = 1 if d.duration is None else _whole(d.duration, h, f"{where}.duration")
            k1 = min(end, k0 + n)
            value = d.impulse / (n * h)
        elif d.kind == "step":
            value = d.value
        elif d.kind == "periodic":
            value = d.offset
            phases = d.phases or (0.0,) * len(d.amplitudes)
            for a, w, p in zip(d.amplitudes, d.frequencies, phases, strict=True):
                terms.append((len(rows), a, w, p))
        else:
            if d.kind == "held":
                hold = _whole(d.period, h, f"{where}.period")
            count = max(0, -(-(k1 - k0) // hold))
            uniform = d.kind == "uniform" or (d.kind == "held" and d.distribution == "uniform")
            draws = (rng.uniform(d.low, d.high, size=count) if uniform
                     else rng.normal(d.mean, d.std, size=count))
            samples.extend(draws)
        rows.append(_row(ENTRIES.index(d.entry), KINDS.index(d.kind), target, k0, k1, value,
                         hold, first, count, _wrench(d)))
    return DisturbancePlan(np.array(rows, dtype=float).reshape(len(rows), N_COLUMNS),
                           np.array(samples, dtype=float),
                           np.array(terms, dtype=float).reshape(len(terms), 4))


def check(disturbances: Sequence[Disturbance], *, h: float, order: int,
          model=None) -> None:
    """Refuse before a run what :func:`pack` would refuse (``model``: the MuJoCo model
    whose bodies a dynamics disturbance names; None: an analytic plant)."""
    pack(disturbances, h=h, steps=1, seed=0, order=order,
         body_id=None if model is None else body_resolver(model))


def _wrench(d: Disturbance) -> tuple[float, ...]:
    zero = (0.0, 0.0, 0.0)
    direction = tuple(float(v) for v in d.direction)
    return zero + direction if d.torque else direction + zero


def _row(entry, kind, target, k0, k1, value, hold, first, count, wrench=(0.0,) * 6):
    return (float(entry), float(kind), float(target), float(k0), float(k1), float(value),
            float(hold), float(first), float(count), *wrench)


def empty_plan() -> DisturbancePlan:
    """No disturbance."""
    return pack((), h=1.0, steps=0, seed=0, order=1)


def input_terms(plan: DisturbancePlan) -> int:
    """The number of periodic input sines (what the MuJoCo engines evaluate at stages)."""
    return sum(1 for j in range(plan.terms.shape[0])
               if plan.rows[int(plan.terms[j, ROW]), ENTRY] == INPUT)


def count_input_terms(disturbances: Sequence[Disturbance], legacy: int = 0) -> int:
    """:func:`input_terms` from the config (before a run: the userdata a model needs);
    ``legacy``: the sines of ``mujoco.input_disturbance``."""
    return legacy + sum(len(d.amplitudes) for d in disturbances
                        if d.entry == "input" and d.kind == "periodic")


def body_names(model) -> list[str]:
    """The MuJoCo model's body names (unnamed ones as ``#id``)."""
    import mujoco

    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"#{b}"
            for b in range(model.nbody)]


def body_resolver(model) -> Callable[[str], int]:
    """name -> body id on ``model``, a ConfigError listing the bodies for an unknown one."""
    names = body_names(model)

    def resolve(name: str) -> int:
        if name in names and names.index(name) > 0:
            return names.index(name)
        listed = ", ".join(repr(n) for n in names[1:])
        what = "needs body = one of" if not name else f"body {name!r}: no such body; bodies:"
        raise ConfigError(f"a dynamics disturbance {what} {listed} (the world cannot be "
                          "pushed)")

    return resolve


# ------------------------------------------------------------------ the kernels


@njit(**INLINE)
def active(plan, i, k):
    """Whether row i acts at sample k."""
    return plan.rows[i, K0] <= k < plan.rows[i, K1]


@njit(**INLINE)
def held_value(plan, i, k):
    """Row i's value at sample k, but a periodic's sines: a constant for impulse and step
    (a periodic's offset), a draw for the random kinds; 0 outside its window."""
    if not active(plan, i, k):
        return 0.0
    kind = plan.rows[i, KIND]
    if kind <= STEP or kind == PERIODIC:  # impulse, step: constants; a periodic: its offset
        return plan.rows[i, VALUE]
    draw = int((k - plan.rows[i, K0]) // plan.rows[i, HOLD])
    return plan.samples[int(plan.rows[i, FIRST]) + draw]


@njit(**INLINE)
def total(plan, entry, target, k, t):
    """The sum of the disturbances on ``entry`` (and ``target``: the state, the body) at
    sample k, time t: the held values first, in row order, then the active sines in term
    order (the order :func:`stage_signal` gives the MuJoCo stages)."""
    out = 0.0
    for i in range(plan.rows.shape[0]):
        if plan.rows[i, ENTRY] == entry and plan.rows[i, TARGET] == target:
            out += held_value(plan, i, k)
    for j in range(plan.terms.shape[0]):
        i = int(plan.terms[j, ROW])
        if plan.rows[i, ENTRY] == entry and plan.rows[i, TARGET] == target and active(
                plan, i, k):
            out += plan.terms[j, AMPLITUDE] * math.sin(plan.terms[j, FREQUENCY] * t
                                                       + plan.terms[j, PHASE])
    return out


@njit(**INLINE)
def input_value(plan, k, t):
    """What is added to the actuator command in the step from sample k, at time t."""
    return total(plan, INPUT, 0, k, t)


@njit(**INLINE)
def measurement(plan, k, t, out):
    """What is added to each measured state at sample k (time t), into out."""
    for s in range(out.shape[0]):
        out[s] = total(plan, OUTPUT, s, k, t)


@njit(**INLINE)
def generalised_force(plan, k, t):
    """The analytic plants' dynamics entry at sample k: Q on x_1 (module docstring)."""
    out = 0.0
    for i in range(plan.rows.shape[0]):
        if plan.rows[i, ENTRY] == DYNAMICS:
            out += _dynamics_value(plan, i, k, t)
    return out


@njit(**INLINE)
def _dynamics_value(plan, i, k, t):
    value = held_value(plan, i, k)
    if plan.rows[i, KIND] == PERIODIC and active(plan, i, k):
        for j in range(plan.terms.shape[0]):
            if int(plan.terms[j, ROW]) == i:
                value += plan.terms[j, AMPLITUDE] * math.sin(plan.terms[j, FREQUENCY] * t
                                                             + plan.terms[j, PHASE])
    return value


@njit(**INLINE)
def apply_wrenches(plan, k, t, xfrc):
    """MuJoCo's dynamics entry for the step from sample k: each pushed body's row of
    ``xfrc_applied`` (nbody x 6) set to the sum of its disturbances (held over the step)."""
    for i in range(plan.rows.shape[0]):
        if plan.rows[i, ENTRY] == DYNAMICS:
            body = int(plan.rows[i, TARGET])
            for c in range(6):
                xfrc[body, c] = 0.0
    for i in range(plan.rows.shape[0]):
        if plan.rows[i, ENTRY] == DYNAMICS:
            body = int(plan.rows[i, TARGET])
            value = _dynamics_value(plan, i, k, t)
            for c in range(6):
                xfrc[body, c] += value * plan.rows[i, DIR + c]


@njit(**INLINE)
def stage_signal(plan, k, amplitudes, lo):
    """The input's periodic sines at step k for the MuJoCo stages: each term's amplitude
    where its disturbance is active, else 0, into ``amplitudes[lo:]``; returns the held input
    (the offset of the stages' sine sum), so that offset + sum a sin(w t + p) is
    :func:`input_value` at every stage time t."""
    out = 0.0
    for i in range(plan.rows.shape[0]):
        if plan.rows[i, ENTRY] == INPUT:
            out += held_value(plan, i, k)
    m = 0
    for j in range(plan.terms.shape[0]):
        i = int(plan.terms[j, ROW])
        if plan.rows[i, ENTRY] == INPUT:
            amplitudes[lo + m] = plan.terms[j, AMPLITUDE] if active(plan, i, k) else 0.0
            m += 1
    return out
