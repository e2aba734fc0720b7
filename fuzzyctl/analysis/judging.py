"""From when, and over how long, a run is judged: derived from its design and reference.

The verdict (:mod:`fuzzyctl.analysis.verdict`) judges tracking and actuation from a *transient* on,
and only when at least a *window* of the run is left after it; both come from the
experiment, never a fixed time, and go with the run as ``meta["judging"]``:

* transient = :data:`SETTLING_FACTOR` / r, at least :data:`MIN_TRANSIENT`:
  r is the slowest rate of the controller's nominal error dynamics: k_1 of the AFBC's
  first step (alpha_1 = -k_1 z_1: the error's own rate, the kinematic step that no input
  gain scales; the slowest over the joints), the real part of the slowest root of
  s^2 + k_1 s + k_2 for IAFC (Wang's e'' + k_1 e' + k_2 e = 0), the smallest gain for the
  exact-model law; for any other law the experiment's AFBC design's. 4 time constants:
  within 2 % of a first-order settle.
  A run that starts on its reference (every joint's q and q' at y_m(0), y_m'(0): a
  waypoint trajectory from x0) has no initial error to settle: transient 0, the whole
  motion judged, however fast.
* window = the reference's own time scale: half the period of its slowest sine, or its
  longest move between waypoints (at its speed), at least
  :data:`~fuzzyctl.analysis.verdict.MIN_WINDOW`.

``verdict.transient`` and ``verdict.window`` in the experiment (``--transient`` on
``fuzzyctl run``) replace either, and its ``[verdict]`` thresholds go along.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from fuzzyctl.analysis.verdict import DEFAULT_TRANSIENT, MIN_WINDOW, VerdictConfig
from fuzzyctl.core.reference import SineSum, Waypoints

SETTLING_FACTOR = 4.0
"""Time constants of the slowest error mode in the transient (e^-4 < 2 %)."""
START_TOLERANCE = 1e-9
"""|q(0) - y_m(0)| and |q'(0) - y_m'(0)| (rad, m, per s) below which a run starts on its
reference."""
MIN_TRANSIENT = 0.1
"""The shortest derived transient (s): a stiff design's few time constants, still long
enough for the adaptive states to leave their start. Short on purpose: a fast reference's
whole move can lie in the first second, and the verdict must see it."""


def _rate(config: Any, controller: Any) -> tuple[float, str] | None:
    name = controller if isinstance(controller, str) else None
    name = name or (config.controller if controller is None else None)
    if name == "iafc" and config.iafc is not None:
        k1, k2 = (float(v) for v in config.iafc.k)
        roots = np.roots([1.0, k1, k2])
        rate = float(np.min(-roots.real))
        return rate, f"IAFC's slowest error root, s^2 + {k1:g} s + {k2:g}: rate {rate:.3g}/s"
    if name == "ideal" and config.ideal is not None:
        rate = float(min(config.ideal.gains))
        return rate, f"the exact-model law's smallest gain {rate:g}/s"
    designs = ([j.afbc for j in config.mujoco.joints] if config.multi else [config.afbc])
    firsts = [float(d.steps[0].k) for d in designs if d is not None and d.steps]
    if not firsts:
        return None
    rate = min(firsts)
    who = "" if name in (None, "afbc") else " (the experiment's design, for this controller)"
    return rate, f"the AFBC's first step k_1 = {rate:g}/s{who}"


def _time_scale(reference: SineSum | Waypoints) -> float:
    if isinstance(reference, Waypoints):
        times = np.asarray(reference.scaled_times, dtype=float)
        moving = np.abs(np.diff(np.asarray(reference.positions, dtype=float))) > 0
        return float(np.max(np.diff(times)[moving])) if np.any(moving) else 0.0
    moving = [abs(w) for a, w in zip(reference.amplitudes, reference.frequencies, strict=True)
              if a != 0 and w != 0]
    return math.pi / min(moving) if moving else 0.0


def starts_on_reference(config: Any) -> bool:
    """Whether every joint starts at its reference's position and speed (to
    :data:`START_TOLERANCE`): then there is no initial transient."""
    x0 = np.asarray(config.x0, dtype=float)
    orders = ([3 if j.motor is not None else 2 for j in config.mujoco.joints]
              if config.multi else [len(x0)])
    at = 0
    for order, reference in zip(orders, config.references, strict=True):
        y = np.asarray(reference.derivatives(0.0, 1), dtype=float)
        if abs(x0[at] - y[0]) > START_TOLERANCE or abs(x0[at + 1] - y[1]) > START_TOLERANCE:
            return False
        at += order
    return True


def judging(config: Any, controller: Any = None, *,
            control_period: float | None = None) -> dict[str, Any]:
    """``meta["judging"]`` of a run of ``config`` with ``controller`` (module docstring):
    transient, window (s), where each came from, the thresholds and the control period."""
    settings: VerdictConfig = config.verdict
    rate = _rate(config, controller)
    if settings.transient is not None:
        transient, t_source = settings.transient, "verdict.transient"
    elif rate is None or not rate[0] > 0:
        transient, t_source = DEFAULT_TRANSIENT, (f"no design to derive it from: "
                                                  f"{DEFAULT_TRANSIENT:g} s")
    elif starts_on_reference(config):
        transient, t_source = 0.0, "x0 is on the reference (q and q' at y_m(0), y_m'(0)): " \
                                   "no initial error to settle, the whole run is judged"
    else:
        transient = max(SETTLING_FACTOR / rate[0], MIN_TRANSIENT)
        t_source = f"{SETTLING_FACTOR:g} time constants of {rate[1]}"
        if transient == MIN_TRANSIENT:
            t_source += f", at least {MIN_TRANSIENT:g} s"
    if settings.window is not None:
        window, w_source = settings.window, "verdict.window"
    else:
        scale = max(_time_scale(r) for r in config.references)
        window = max(scale, MIN_WINDOW)
        w_source = (f"the reference's time scale {scale:.3g} s (half its slowest period, or "
                    f"its longest move), at least {MIN_WINDOW:g} s")
    out = {"transient": float(transient), "transient_source": t_source,
           "window": float(window), "window_source": w_source,
           "thresholds": settings.thresholds()}
    if control_period is not None:
        out["control_period"] = float(control_period)
    return out
