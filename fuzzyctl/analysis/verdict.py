"""Did a run track? A verdict from the run's samples and bounds derived from its model.

"Completed" (the run reached its horizon) is not "tracked": a pole lying on its limit, a
cart parked on its rail's end stop or a state past the model's bounds fail the run even
when the simulation went on to the horizon. Two pieces:

* :func:`~fuzzyctl.plants.mujoco.bounds.model_bounds` derives, from a compiled ``MjModel``,
  the bounds of every degree of freedom as plain JSON data (``traj.meta["bounds"]``);
  :func:`~fuzzyctl.plants.mujoco.bounds.bound_arrays` turns them into per-qpos ``low`` /
  ``high`` arrays for a hard stop (:mod:`fuzzyctl.plants.mujoco.bounds`).
* :func:`verdict` judges a :class:`~fuzzyctl.sim.trajectory.Trajectory` against the criteria
  below; :func:`fuzzyctl.analysis.metrics.compute_metrics` adds its fields to every run's metrics.

Criteria (each reported with the time ``t`` at which it first failed):

======================  ===============================================================
criterion               fails when
======================  ===============================================================
``non_finite``          a state (x, or any qpos), u or an adapted parameter is NaN or inf
``stopped_early``       the run stopped before its horizon (``traj.success`` False), at
                        its last sample; a hard stop that names its criterion in
                        ``traj.meta["stop"]`` ({criterion, t, detail}) is reported as that
``outside_bounds``      x_1 outside the model-derived bounds of the controlled joint: its
                        range (widened by :data:`~fuzzyctl.plants.mujoco.bounds.LIMIT_TOLERANCE`
                        of its width for MuJoCo's soft limits) if limited, and for a hinge
                        that gravity tips the upright +-
                        :data:`~fuzzyctl.plants.mujoco.bounds.TIP_BOUND` (past horizontal: fallen)
``passive_outside_limits``  a joint other than the controlled one (the cart of a
                        cart-pole, a passive shoulder) outside its bounds: its range (+
                        tolerance), and upright +- :data:`~fuzzyctl.plants.mujoco.bounds.TIP_BOUND`
                        for a hinge that gravity tips (an acrobot's shoulder that fell)
``on_limit``            joint-limit constraints active (``traj.limits > 0``, else qpos
                        at a range end) for more than :data:`LIMIT_FRACTION` of the run
``contact``             more contacts than at t = 0 (``traj.contacts``: an end stop, the
                        floor) for more than :data:`CONTACT_FRACTION` of the run
``lost_tracking``       after the transient, the rms of e = x_1 - y_m above
                        :data:`TRACKING_FRACTION` of the reference's rms swing (a
                        reference that moves; at the judged window's start)
``saturated``           after the transient, the command at a limit more than
                        :data:`SATURATION_FRACTION` of the judged samples
``chattering``          after the transient, u changes sign more than
                        :data:`CHATTER_RATE_FRACTION` of the control rate and its part
                        faster than :data:`~fuzzyctl.analysis.signals.CHATTER_SMOOTHING` is above
                        :data:`CHATTER_AMPLITUDE` of its largest |u|
``growing_command``     max |u| over the judged window's last third above
                        :data:`COMMAND_GROWTH` times its max before
``adaptation_growing``  an adapted estimate (an AFBC's psi_i, thetahat_i; another law's
                        adapted vector by its norm) ends above :data:`ADAPTATION_GROWTH`
                        times its value at the last third's start, still at its largest
======================  ===============================================================

Tracking and actuation are judged only after the run's *transient* and only when a
*window* (both derived, :mod:`fuzzyctl.analysis.judging`, carried in ``meta["judging"]`` with the
thresholds of the experiment's ``[verdict]`` table, :class:`VerdictConfig`) is left after
it; a shorter run is ``not judged`` (status "not judged", not a success).

``t`` of a fraction criterion is when the time spent on the limit (or in contact) first
exceeded the fraction of the horizon; its detail gives the first touch. Analytic runs
(no model, no bounds) get ``non_finite``, ``stopped_early`` and ``lost_tracking``.

Reported beside the criteria: the whole run's saturation fraction (share of samples whose
applied command is at the actuator's ctrlrange, its forcerange / gain, or the loop's
control limit) and chattering (sign changes of u per second), the judged window's, max |u|
and the control energy (integral of u^2 dt), with warnings above
:data:`SATURATION_WARNING` and :data:`CHATTER_WARNING_HZ` over the whole run.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from fuzzyctl.analysis.signals import (
    CHATTER_SMOOTHING,
    chattering_hz,
    command_limits,
    control_effort,
    saturation_fraction,
    switching_amplitude,
)
from fuzzyctl.errors import ConfigError
from fuzzyctl.plants.mujoco.bounds import finite_or_none, none_to_inf
from fuzzyctl.sim.trajectory import Trajectory

LIMIT_FRACTION = 0.02
"""``on_limit`` fails when joint limits are active more than this share of the horizon
(0.4 s of a 20 s run): a bounce off a stop lasts a few constraint time constants (MuJoCo's
default 0.02 s); longer is resting on it."""
CONTACT_FRACTION = 0.02
"""``contact`` fails when there are more contacts than at t = 0 for more than this share
of the horizon (as for limits)."""


SATURATION_WARNING = 0.5
"""A warning when the command is at a limit for more than this share of the samples."""
CHATTER_WARNING_HZ = 10.0
"""A warning above this many sign changes of u per second (a sinusoidal reference of a
few rad/s gives about one)."""


def _failure(criterion: str, t: float, detail: str) -> dict[str, Any]:
    return {"criterion": criterion, "t": float(t), "detail": detail}


def _first(mask: np.ndarray) -> int | None:
    hits = np.flatnonzero(mask)
    return int(hits[0]) if hits.size else None


def _step(t: np.ndarray) -> float:
    return float(np.median(np.diff(t))) if len(t) > 1 else 0.0


def _horizon(traj: Trajectory) -> float:
    planned = traj.meta.get("duration")
    if isinstance(planned, (int, float)) and math.isfinite(planned) and planned > 0:
        return float(planned)
    return float(traj.t[-1] - traj.t[0]) if len(traj.t) > 1 else 0.0


def _dwell(traj: Trajectory, active: np.ndarray, fraction: float
           ) -> tuple[int | None, int | None, float]:
    """(first active sample, sample at which the time active first exceeds ``fraction``
    of the horizon, total time active)."""
    h = _step(traj.t)
    spent = np.cumsum(active) * h
    first = _first(active)
    over = _first(spent > fraction * _horizon(traj) + 1e-12) if first is not None else None
    return first, over, float(spent[-1]) if len(spent) else 0.0


def qpos_of(traj: Trajectory) -> np.ndarray | None:
    q = traj.qpos
    return None if q is None or len(q) != len(traj.t) else np.asarray(q, dtype=float)


def _outside(values: np.ndarray, low: float | None, high: float | None) -> np.ndarray:
    lo, hi = none_to_inf(low, -1.0), none_to_inf(high, 1.0)
    with np.errstate(invalid="ignore"):
        return (values < lo) | (values > hi)


def at_range_end(qpos: np.ndarray, joints: Sequence[Mapping[str, Any]]
                  ) -> tuple[np.ndarray, list[tuple[str, np.ndarray]]]:
    """Per sample: some limited joint at or past an end of its range (MuJoCo activates a
    limit when the distance to it is below the joint's margin)."""
    active = np.zeros(len(qpos), dtype=bool)
    per_joint = []
    for j in joints:
        if j["range"] is None or j["kind"] not in ("hinge", "slide"):
            continue
        lo, hi = j["range"]
        q = qpos[:, j["qpos"]]
        with np.errstate(invalid="ignore"):
            on = (q - lo < j["margin"]) | (hi - q < j["margin"])
        per_joint.append((j["name"], on))
        active |= on
    return active, per_joint


def _fmt_t(t: float) -> str:
    return f"{t:.3f}"


def _limits_criterion(traj: Trajectory, bounds: Mapping[str, Any] | None,
                      qpos: np.ndarray | None, fraction: float) -> dict[str, Any] | None:
    limits = getattr(traj, "limits", None)
    per_joint: list[tuple[str, np.ndarray]] = []
    if qpos is not None and bounds is not None:
        from_qpos, per_joint = at_range_end(qpos, bounds["joints"])
    if limits is not None and len(limits) == len(traj.t):
        active, how = np.asarray(limits) > 0, "joint-limit constraints active"
    elif per_joint:
        active, how = from_qpos, "a joint at an end of its range (from qpos)"
    else:
        return None
    first, over, spent = _dwell(traj, active, fraction)
    if over is None:
        return None
    names = [name for name, on in per_joint if on[over]] if per_joint else []
    which = f" ({', '.join(names)})" if names else ""
    return _failure("on_limit", traj.t[over],
                    f"{how}{which} for {spent:.3g} s in all, over {fraction:g} of the "
                    f"{_horizon(traj):.3g} s horizon; first touch at t = "
                    f"{_fmt_t(traj.t[first])} s")


def _contact_criterion(traj: Trajectory, fraction: float) -> dict[str, Any] | None:
    contacts = getattr(traj, "contacts", None)
    if contacts is None or len(contacts) != len(traj.t) or not len(contacts):
        return None
    contacts = np.asarray(contacts)
    active = contacts > contacts[0]
    first, over, spent = _dwell(traj, active, fraction)
    if over is None:
        return None
    return _failure("contact", traj.t[over],
                    f"{int(contacts[over])} contacts (t = 0: {int(contacts[0])}) for "
                    f"{spent:.3g} s in all, over {fraction:g} of the {_horizon(traj):.3g} s "
                    f"horizon; first at t = {_fmt_t(traj.t[first])} s")


TRACKING_FRACTION = 0.25
"""``lost_tracking`` fails when, after the transient, the rms tracking error exceeds this
share of the reference's own rms variation: a quarter of the signal missed is not tracking
(the paper's runs stay under 15 %). Only for a reference that moves."""
REGULATION_SCALE = 1e-3
"""A reference whose rms swing is below this (rad, m) holds still: its run is judged
against the initial error (at least this) instead, so a joint that never reaches a fixed
target fails too."""
DEFAULT_TRANSIENT = 1.0
"""The transient (s) of a run whose trajectory carries no derived one (``meta["judging"]``:
:func:`fuzzyctl.analysis.judging.judging`), e.g. an episode recorded outside the runner."""
MIN_WINDOW = 1.0
"""The shortest judged window (s) after the transient, whatever the reference."""
SATURATION_FRACTION = 0.1
"""``saturated`` fails when the command is at a limit more than this share of the judged
window: a design that needs its actuator's end stops a tenth of the time has no authority
left to correct an error."""
CHATTER_RATE_FRACTION = 0.1
"""``chattering`` needs u to change sign more than this share of the control rate (100 per
second at a 1 kHz control rate; a sinusoidal reference of a few rad/s gives about one) ..."""
CHATTER_AMPLITUDE = 0.05
"""... with the part of u faster than :data:`~fuzzyctl.analysis.signals.CHATTER_SMOOTHING` (rms of u
less its moving average) above this share of the command's largest |u| over the window: a command
made of switching, not a smooth one with a small dither (on an oversized actuator too)."""
CHATTER_AUTHORITY_FLOOR = 0.1
"""... where |u| counts as at least this share of the actuator's authority (half its tightest
limit): a dither of a thousandth of what the actuator gives is not switching, whatever the
command's own size."""


COMMAND_GROWTH = 3.0
"""``growing_command`` fails when max |u| over the last third of the judged window exceeds
this many times max |u| over its first two thirds (and is not negligible): an envelope that
grows is a loop winding up, not tracking."""
ADAPTATION_GROWTH = 2.0
"""``adaptation_growing`` fails when an adapted parameter ends the run at more than this
many times its magnitude at the start of the judged window's last third, still at its
largest: sigma-modification should have bounded it (Theorem 5.1)."""
ADAPTATION_FLOOR = 0.05
"""... and it grew by more than this share of the largest adapted magnitude in the window
(a parameter near zero doubling is not growth)."""


@dataclass(frozen=True)
class VerdictConfig:
    """The verdict's thresholds: an experiment's ``[verdict]`` table (defaults: the module
    constants). ``transient`` and ``window`` (s) replace the derived ones
    (:func:`fuzzyctl.analysis.judging.judging`): tracking and actuation are judged from the
    transient on, and only when at least the window is left."""

    transient: float | None = None
    window: float | None = None
    tracking: float = TRACKING_FRACTION
    saturation: float = SATURATION_FRACTION
    chatter_rate: float = CHATTER_RATE_FRACTION
    chatter_amplitude: float = CHATTER_AMPLITUDE
    command_growth: float = COMMAND_GROWTH
    adaptation_growth: float = ADAPTATION_GROWTH

    def __post_init__(self) -> None:
        for name in ("transient", "window"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"verdict.{name} must be finite and >= 0 (s), got {value}")
        for name in ("tracking", "saturation", "chatter_rate", "chatter_amplitude"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"verdict.{name} must be finite and > 0, got {value}")
        for name in ("command_growth", "adaptation_growth"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 1):
                raise ConfigError(f"verdict.{name} must be finite and > 1, got {value}")

    def thresholds(self) -> dict[str, float]:
        """The thresholds as JSON data (``meta["judging"]["thresholds"]``)."""
        return {k: v for k, v in dataclasses.asdict(self).items()
                if k not in ("transient", "window")}


def _meta_judging(traj: Trajectory) -> Mapping[str, Any]:
    judging = traj.meta.get("judging")
    return judging if isinstance(judging, Mapping) else {}


def judged_transient(traj: Trajectory, transient: float | None = None) -> float:
    """``transient``, else the run's derived one (``meta["judging"]``), else
    :data:`DEFAULT_TRANSIENT`."""
    if transient is not None:
        return float(transient)
    return float(_meta_judging(traj).get("transient", DEFAULT_TRANSIENT))


def _judging(traj: Trajectory, transient: float | None) -> tuple[float, float, dict, float]:
    """(transient, window, thresholds, control period) of ``traj``: its
    ``meta["judging"]`` where given, else the defaults."""
    judging = _meta_judging(traj)
    transient = judged_transient(traj, transient)
    window = float(judging.get("window", MIN_WINDOW))
    thresholds = VerdictConfig().thresholds() | dict(judging.get("thresholds") or {})
    period = judging.get("control_period")
    period = float(period) if isinstance(period, (int, float)) and period > 0 else _step(traj.t)
    return float(transient), window, thresholds, period


def _tracking_criterion(traj: Trajectory, late: np.ndarray, transient: float,
                        fraction: float) -> dict[str, Any] | None:
    """rms(e) over t >= transient against ``fraction`` of rms(y_m - mean y_m); for a
    reference that (nearly) holds still, against ``fraction`` of the larger of the initial
    error and :data:`REGULATION_SCALE`: a regulation run must settle too."""
    y_m = np.asarray(traj.y_m, dtype=float)[late]
    swing = float(np.sqrt(np.mean((y_m - y_m.mean()) ** 2)))
    e = np.asarray(traj.error, dtype=float)
    rms = float(np.sqrt(np.mean(e[late] ** 2)))
    if swing >= REGULATION_SCALE:
        scale, what = swing, f"the reference's rms swing {swing:.3g}"
    else:
        scale = max(abs(float(e[0])), REGULATION_SCALE) if len(e) else REGULATION_SCALE
        what = (f"the larger of the initial error and {REGULATION_SCALE:g} ({scale:.3g}: a "
                "reference that holds still)")
    if not rms > fraction * scale:
        return None
    return _failure("lost_tracking", float(traj.t[late][0]),
                    f"rms error after t = {transient:g} s is {rms:.3g}, "
                    f"{100 * rms / scale:.0f} % of {what} (more than {100 * fraction:.0f} %)")


def _authority(limits: list[tuple[str, float, float]], u: np.ndarray) -> float:
    """Half-width of the tightest command limit on u, else max |u|."""
    widths = [(hi - lo) / 2 for signal, lo, hi in limits if signal == "u" and hi > lo]
    if widths:
        return min(widths)
    finite = u[np.isfinite(u)]
    return float(np.max(np.abs(finite))) if finite.size else 0.0


def _actuation_criteria(traj: Trajectory, late: np.ndarray, limits: list, th: Mapping,
                        period: float) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The command and the adaptation over the judged window (module docstring)."""
    t = traj.t[late]
    u = np.asarray(traj.u, dtype=float)[late]
    failed, figures = [], {}
    start = float(t[0])
    sat = saturation_fraction(_window(traj, late), None, None, limits=limits)
    figures["judged_saturation"] = sat
    if sat is not None and sat > th["saturation"]:
        failed.append(_failure("saturated", start, f"the command is at its limit "
                               f"{100 * sat:.1f} % of the judged time from t = {start:g} s "
                               f"(more than {100 * th['saturation']:.0f} %)"))
    rate = chattering_hz(_window(traj, late))
    finite = np.abs(u[np.isfinite(u)])
    largest = float(np.max(finite)) if finite.size else 0.0
    authority = _authority(limits, u)
    scale = max(largest, CHATTER_AUTHORITY_FLOOR * authority)
    amplitude = switching_amplitude(u, _step(t)) / scale if scale > 0 else 0.0
    figures |= {"judged_chattering_hz": rate, "switching_amplitude": amplitude}
    if rate > th["chatter_rate"] / period and amplitude > th["chatter_amplitude"]:
        failed.append(_failure(
            "chattering", start, f"u changes sign {rate:.3g} times per second (the control "
            f"rate is {1 / period:.4g}/s) and its part faster than {CHATTER_SMOOTHING:g} s "
            f"is {100 * amplitude:.0f} % of its largest |u| ({scale:.3g}): a switching "
            "command (a gain too high for the sampling, or measurement noise through the "
            "law's gain), not a smooth one"))
    thirds = t >= start + 2 * (float(t[-1]) - start) / 3
    mag = np.abs(np.nan_to_num(u, nan=0.0))
    early, last = (float(np.max(mag[~thirds])) if np.any(~thirds) else 0.0,
                   float(np.max(mag[thirds])) if np.any(thirds) else 0.0)
    demand_grows = _reference_activity(traj, late, thirds)
    if early > 0 and last > th["command_growth"] * early and (
            last > th["chatter_amplitude"] * authority) and not demand_grows:
        k = int(np.flatnonzero(thirds)[0])
        failed.append(_failure(
            "growing_command", float(t[k]), f"max |u| grows from {early:.3g} (t < "
            f"{t[k]:.3g} s) to {last:.3g} over the last third of the judged window (more "
            f"than {th['command_growth']:g} x) while the reference asks no more: the loop "
            "winds up"))
    signals = _adapted_magnitudes(np.asarray(traj.adaptive, dtype=float)[late],
                                  traj.meta.get("law"))
    if signals and np.any(thirds):
        k = int(np.flatnonzero(thirds)[0])
        values = np.column_stack([v for _, v in signals])
        floor = ADAPTATION_FLOOR * float(np.nanmax(values)) if np.all(
            np.isfinite(values)) else 0.0
        for name, v in signals:
            mid, end, top = v[k], v[-1], np.max(v[k:])
            if end > th["adaptation_growth"] * mid and end >= top and end - mid > floor:
                failed.append(_failure(
                    "adaptation_growing", float(t[k]),
                    f"{name} grows from {mid:.3g} at t = {t[k]:.3g} s to {end:.3g} at the "
                    f"end (more than {th['adaptation_growth']:g} x) and is still at its "
                    "largest: the adaptation is not bounded"))
                break
    return failed, figures


#: Laws whose adapted entries are each a magnitude (the AFBC's psi_i, thetahat_i: bounds
#: that sigma-modification holds), judged one by one by ``adaptation_growing``.
MAGNITUDE_LAWS = ("AdaptiveFuzzyBackstepping", "DecentralisedAFBC")


def _reference_activity(traj: Trajectory, late: np.ndarray, thirds: np.ndarray) -> bool:
    """Whether the reference asks more in the window's last third than before it: its
    speed or acceleration envelope (finite differences of y_m) grows by more than half.
    Then a growing command follows the reference (a late move), not a winding loop."""
    t = traj.t[late]
    y = np.asarray(traj.y_m, dtype=float)[late]
    if len(t) < 3 or not np.any(thirds) or np.all(thirds):
        return False
    speed = np.abs(np.gradient(y, t))
    accel = np.abs(np.gradient(np.gradient(y, t), t))
    for v in (speed, accel):
        before, after = float(np.max(v[~thirds])), float(np.max(v[thirds]))
        if after > 1.5 * before + 1e-12:
            return True
    return False


def _adapted_magnitudes(adaptive: np.ndarray, law: Any) -> list[tuple[str, np.ndarray]]:
    """What ``adaptation_growing`` watches: each entry of a law in :data:`MAGNITUDE_LAWS`
    on its own; any other law's (IAFC's rule weights, a law of your own) as the norm of
    the whole vector (one weight drifting through its range is not growth)."""
    if adaptive.ndim != 2 or not adaptive.shape[1] or not len(adaptive):
        return []
    if law in MAGNITUDE_LAWS:
        return [(f"adapted parameter {c}", np.abs(adaptive[:, c]))
                for c in range(adaptive.shape[1])]
    return [(f"the norm of the {adaptive.shape[1]} adapted parameters",
             np.sqrt(np.sum(adaptive ** 2, axis=1)))]


def _window(traj: Trajectory, late: np.ndarray) -> Trajectory:
    """The samples of ``late`` as a trajectory (for the per-sample figures)."""
    return Trajectory(t=traj.t[late], x=traj.x[late], y=traj.y[late], y_m=traj.y_m[late],
                      u=np.asarray(traj.u)[late], z=traj.z[late],
                      adaptive=traj.adaptive[late], meta=traj.meta)


def verdict(traj: Trajectory, bounds: Mapping[str, Any] | None = None, *,
            control_limit: float | None = None, limit_fraction: float = LIMIT_FRACTION,
            contact_fraction: float = CONTACT_FRACTION,
            transient: float | None = None) -> dict[str, Any]:
    """Whether ``traj`` tracked: the module docstring's criteria, each failure with its time.

    Args:
        traj: the run (``traj.qpos``, ``traj.limits``, ``traj.contacts`` used when present;
            ``meta["judging"]``: the derived transient, window and thresholds).
        bounds: :func:`~fuzzyctl.plants.mujoco.bounds.model_bounds` data; default
            ``traj.meta["bounds"]`` (None for an analytic run: only ``non_finite`` and
            ``stopped_early`` apply).
        control_limit: the loop's clip of u; default ``traj.meta["control_limit"]``.
        transient: judge tracking and actuation from this time (s) on; default the
            trajectory's derived one (:data:`DEFAULT_TRANSIENT` without one).

    Returns:
        JSON-ready: ``success`` (True only if the run was judged and no criterion failed),
        ``status`` ("tracked", "failed" or "not judged": too short to judge), ``summary``
        ("tracked", "failed: <criterion> at t = ... s", "not judged: <why>"), ``failed``
        (list of {criterion, t, detail}, earliest first), ``criteria`` (those checked),
        ``judged_from`` (s, None when not judged), ``saturation_fraction``,
        ``chattering_hz``, ``max_control``, ``control_energy``, the judged window's
        ``judged_saturation``, ``judged_chattering_hz`` and ``switching_amplitude``,
        ``passive_ranges`` ({joint: [min, max]} of every joint but the controlled one)
        and ``warnings``.
    """
    if bounds is None:
        bounds = traj.meta.get("bounds")
    if control_limit is None:
        control_limit = traj.meta.get("control_limit")
    transient, window, th, period = _judging(traj, transient)
    qpos = qpos_of(traj)
    failed: list[dict[str, Any]] = []
    checked = ["non_finite", "stopped_early"]
    t = traj.t
    if len(t):
        bad = ~np.all(np.isfinite(traj.x), axis=1)
        if qpos is not None:
            bad |= ~np.all(np.isfinite(qpos), axis=1)
        u_bad = ~np.isfinite(np.asarray(traj.u, dtype=float))
        adaptive = np.asarray(traj.adaptive, dtype=float)
        a_bad = (~np.all(np.isfinite(adaptive), axis=1) if adaptive.ndim == 2
                 and len(adaptive) == len(t) else np.zeros(len(t), dtype=bool))
        k = _first(bad | u_bad | a_bad)
        if k is not None:
            what = ("state " + np.array2string(np.asarray(traj.x[k]), precision=4)
                    if bad[k] else f"u = {traj.u[k]}" if u_bad[k] else "an adapted parameter")
            failed.append(_failure("non_finite", t[k], f"{what} is not finite"))
    if not traj.success:
        stop = traj.meta.get("stop")
        if isinstance(stop, Mapping) and {"criterion", "t"} <= set(stop):
            failed.append(_failure(str(stop["criterion"]), float(stop["t"]),
                                   str(stop.get("detail", traj.message))))
        else:
            failed.append(_failure("stopped_early", t[-1] if len(t) else 0.0,
                                   traj.message or "the run stopped before its horizon"))
    passive_ranges: dict[str, list[float | None]] = {}
    if bounds is not None and len(t):
        checked.append("outside_bounds")
        x1 = bounds.get("x1") or {}
        out = _outside(np.asarray(traj.x[:, 0], dtype=float), x1.get("low"), x1.get("high"))
        k = _first(out)
        if k is not None:
            failed.append(_failure(
                "outside_bounds", t[k], f"x_1 = {traj.x[k, 0]:.4g} outside "
                f"[{x1.get('low')}, {x1.get('high')}] ({x1.get('source')})"))
        if qpos is not None:
            checked.append("passive_outside_limits")
            first_k, first_detail = None, ""
            for j in bounds["joints"]:
                if j["role"] == "controlled" or j["kind"] not in ("hinge", "slide"):
                    continue
                q = qpos[:, j["qpos"]]
                passive_ranges[j["name"]] = [finite_or_none(float(np.nanmin(q))),
                                             finite_or_none(float(np.nanmax(q)))]
                k = _first(_outside(q, j["low"], j["high"]))
                if k is not None and (first_k is None or k < first_k):
                    first_k = k
                    first_detail = (f"{j['role']} joint {j['name']!r} at {q[k]:.4g} outside "
                                    f"[{j['low']:.4g}, {j['high']:.4g}] ({j['source']})")
            if first_k is not None:
                failed.append(_failure("passive_outside_limits", t[first_k], first_detail))
    if len(t):
        limit = _limits_criterion(traj, bounds, qpos, limit_fraction)
        if getattr(traj, "limits", None) is not None or (bounds is not None
                                                         and qpos is not None):
            checked.append("on_limit")
        if limit is not None:
            failed.append(limit)
        if getattr(traj, "contacts", None) is not None:
            checked.append("contact")
        contact = _contact_criterion(traj, contact_fraction)
        if contact is not None:
            failed.append(contact)
    limits = command_limits(bounds, control_limit)
    late = t >= transient - 1e-9 if len(t) else np.zeros(0, dtype=bool)
    end = float(t[-1]) if len(t) else 0.0
    judged = bool(traj.success and late.sum() >= 2 and end - transient >= window - 1e-9)
    figures: dict[str, Any] = {"judged_saturation": None, "judged_chattering_hz": None,
                               "switching_amplitude": None}
    if judged:
        checked += ["lost_tracking", "saturated", "chattering", "growing_command",
                    "adaptation_growing"]
        lost = _tracking_criterion(traj, late, transient, th["tracking"])
        if lost is not None:
            failed.append(lost)
        more, figures = _actuation_criteria(traj, late, limits, th, period)
        failed += more
    failed.sort(key=lambda f: f["t"])
    sat = saturation_fraction(traj, limits=limits)
    chatter = chattering_hz(traj)
    max_u, energy = control_effort(traj)
    warnings = []
    if sat is not None and sat > SATURATION_WARNING:
        warnings.append(f"the command is at its limit {100 * sat:.1f} % of the time")
    if chatter > CHATTER_WARNING_HZ:
        warnings.append(f"u changes sign {chatter:.3g} times per second (chattering)")
    for j in (bounds or {}).get("joints", ()):
        span = passive_ranges.get(j["name"])
        if (span and j["low"] is None and j["high"] is None and None not in span
                and span[1] - span[0] > 1e-6):
            unit = "rad" if j["kind"] == "hinge" else "m"
            warnings.append(f"{j['role']} joint {j['name']!r} moved over [{span[0]:.4g}, "
                            f"{span[1]:.4g}] {unit}: nothing in the model bounds it and the "
                            "controller does not see it, so no criterion judges it")
    if failed:
        status = "failed"
        f = failed[0]
        more = f" (+{len(failed) - 1} more)" if len(failed) > 1 else ""
        summary = f"failed: {f['criterion']} at t = {f['t']:.3f} s{more}"
    elif not judged:
        status = "not judged"
        summary = (f"not judged: the run ends at t = {end:.4g} s; judging tracking and "
                   f"actuation needs the transient {transient:.4g} s and then {window:.4g} s "
                   f"(until t = {transient + window:.4g} s): lengthen simulation.duration, "
                   "or set --transient / verdict.transient and verdict.window")
    else:
        status, summary = "tracked", "tracked"
    return {
        "success": status == "tracked", "status": status,
        "summary": summary, "failed": failed, "criteria": checked,
        "judged_from": transient if judged else None,
        "saturation_fraction": sat, "chattering_hz": chatter, "max_control": max_u,
        "control_energy": energy, "passive_ranges": passive_ranges, "warnings": warnings,
    } | figures
