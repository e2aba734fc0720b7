"""Analytic closed-loop simulation: fixed-step RK4 of plant plus adaptive states.

Two modes:

* ``"rk4"``: plant and adaptive states are integrated together by classical RK4 with
  step h; the law is evaluated at every stage (continuous-time controller).
* ``"zoh"``: a digital controller: every control period the law is evaluated once, u is
  held (zero-order hold) while the plant is integrated by RK4 with step h, and the adaptive
  states advance by one forward-Euler step of the control period.

Measurement noise (seeded, Gaussian) is added to x_1 in what the controller sees, one draw
per control sample, held over the RK4 stages. A non-finite or out-of-bounds state stops the
run with :class:`DivergenceError`, which carries the partial trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from fuzzyctl.control import ControlLaw
from fuzzyctl.errors import ConfigError, DivergenceError
from fuzzyctl.plants import StrictFeedbackPlant
from fuzzyctl.progress import progress_bar
from fuzzyctl.reference import SineSum
from fuzzyctl.trajectory import Trajectory


@dataclass(frozen=True)
class SimulationSettings:
    """How to integrate a closed loop.

    Attributes:
        duration: horizon (s).
        step: integration step h (s); the paper uses 0.01.
        mode: "rk4" (law at every stage) or "zoh" (law once per control period).
        control_period: zoh control period (s); a whole multiple of ``step``; None = step.
        noise_variance: variance of the Gaussian noise on the measured output (rad^2).
        noise_period: a new noise sample every this many seconds (a whole multiple of
            ``step``), so refining the step keeps the paper's noise process; None = one
            sample per control sample.
        seed: seed of the noise generator.
        state_bound: |x_i| above this counts as divergence: one number for every state,
            or one per state (Ex. 1: the pole past horizontal, |x_1| > pi/2, has fallen).
        control_bound: |u| above this counts as divergence (a singular control).
    """

    duration: float
    step: float = 0.01
    mode: Literal["rk4", "zoh"] = "rk4"
    control_period: float | None = None
    noise_variance: float = 0.0
    noise_period: float | None = None
    seed: int = 0
    state_bound: float | tuple[float, ...] = 1e3
    control_bound: float = 1e8

    def __post_init__(self) -> None:
        for name in ("duration", "step", "control_bound"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ConfigError(f"{name} must be finite and > 0, got {value}")
        if np.any(~(np.asarray(self.state_bound) > 0)):
            raise ConfigError(f"state_bound must be > 0, got {self.state_bound}")
        if self.noise_variance < 0:
            raise ConfigError(f"noise_variance must be >= 0, got {self.noise_variance}")
        if self.mode not in ("rk4", "zoh"):
            raise ConfigError(f"mode must be 'rk4' or 'zoh', got {self.mode!r}")
        self.substeps, self.noise_steps  # noqa: B018  (validates both periods)

    @property
    def substeps(self) -> int:
        """Physics steps per control period (1 in rk4 mode)."""
        if self.mode == "rk4" or self.control_period is None:
            return 1
        return whole_steps(self.control_period, self.step, "control_period")

    @property
    def noise_steps(self) -> int:
        """Steps between two noise samples."""
        if self.noise_period is None:
            return self.substeps
        return whole_steps(self.noise_period, self.step, "noise_period")

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.step))


def whole_steps(period: float, step: float, name: str) -> int:
    """period / step as an integer >= 1, or a ConfigError saying why it is not one."""
    ratio = period / step
    m = int(round(ratio))
    if m < 1 or abs(ratio - m) > 1e-9 * max(1.0, ratio):
        raise ConfigError(
            f"{name} {period} must be a whole multiple (>= 1) of the step {step} "
            f"(ratio {ratio:.6g})"
        )
    return m


def describe_bad_state(x: np.ndarray, adaptive: np.ndarray, bound: np.ndarray,
                       names: tuple[str, ...]) -> str:
    """Which state broke its bound (or went non-finite), by name."""
    for i, value in enumerate(x):
        name = names[i] if i < len(names) else f"x_{i + 1}"
        if not np.isfinite(value) or abs(value) > bound[i]:
            return f"{name} = {value:.4g} left +-{bound[i]:g}"
    return "an adaptive state became non-finite"


def _rk4(fun, t: float, s: np.ndarray, h: float, k1: np.ndarray | None = None) -> np.ndarray:
    """One classical RK4 step; ``k1`` = fun(t, s) when the caller already has it."""
    k1 = fun(t, s) if k1 is None else k1
    k2 = fun(t + h / 2, s + h / 2 * k1)
    k3 = fun(t + h / 2, s + h / 2 * k2)
    k4 = fun(t + h, s + h * k3)
    return s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def measure(x: np.ndarray, noise: float) -> np.ndarray:
    """What the controller sees: x with noise added to the output x_1."""
    seen = np.array(x, dtype=float)
    seen[0] += noise
    return seen


def reference_order(law: ControlLaw) -> int:
    """How many reference derivatives to pass: y_m..y_m^(max(n, 2))."""
    return max(law.order, 2)


def simulate(
    plant: StrictFeedbackPlant,
    law: ControlLaw,
    reference: SineSum,
    x0: np.ndarray,
    settings: SimulationSettings,
    *,
    adaptive0: np.ndarray | None = None,
    progress: bool = False,
    meta: dict | None = None,
) -> Trajectory:
    """Simulate ``law`` on ``plant`` tracking ``reference`` from ``x0``."""
    n = plant.order
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (n,):
        raise ConfigError(f"x0 must have {n} entries for this plant, got shape {x0.shape}")
    if law.order != n:
        raise ConfigError(f"the law is designed for order {law.order}, the plant has order {n}")
    a0 = law.initial_adaptive_state() if adaptive0 is None else np.asarray(adaptive0, float)
    p = a0.shape[0]
    h, m, steps = settings.step, settings.substeps, settings.n_steps
    order = reference_order(law)
    rng = np.random.default_rng(settings.seed)
    noise_std = float(np.sqrt(settings.noise_variance))

    t_log = np.empty(steps + 1)
    x_log = np.empty((steps + 1, n))
    y_log = np.empty(steps + 1)
    ym_log = np.empty(steps + 1)
    u_log = np.full(steps + 1, np.nan)
    z_log = np.full((steps + 1, n), np.nan)
    a_log = np.empty((steps + 1, p))

    def partial(k: int, message: str) -> Trajectory:
        return Trajectory(
            t=t_log[:k], x=x_log[:k], y=y_log[:k], y_m=ym_log[:k], u=u_log[:k], z=z_log[:k],
            adaptive=a_log[:k], success=False, message=message, meta=dict(meta or {}),
        )

    bound = np.broadcast_to(np.asarray(settings.state_bound, dtype=float), (n,))
    x, a, t = x0.copy(), a0.copy(), 0.0
    noise = 0.0
    held = None  # zoh: (u, adaptive rate) of the current control period
    bar = progress_bar(total=steps, desc="simulate", enabled=progress)
    for k in range(steps + 1):
        t = k * h
        if k % settings.noise_steps == 0:
            noise = rng.normal(0.0, noise_std) if noise_std > 0 else 0.0
        seen = measure(x, noise)
        ref = reference.derivatives(t, order)
        if settings.mode == "rk4" or k % m == 0:
            out = law(t, seen, a, ref)
        t_log[k], x_log[k], y_log[k] = t, x, seen[0]
        ym_log[k], u_log[k], z_log[k], a_log[k] = ref[0], out.u, out.z, a
        if not (np.isfinite(out.u) and abs(out.u) <= settings.control_bound):
            bar.close()
            raise DivergenceError(f"control u = {out.u:.3g} at t = {t:.3f} s", partial(k + 1, (
                f"control became singular or unbounded (u = {out.u:.3g}) at t = {t:.3f} s")))
        if k == steps:
            break
        if settings.mode == "rk4":

            def field(tau: float, s: np.ndarray, noise: float = noise) -> np.ndarray:
                xs, as_ = s[:n], s[n:]
                o = law(tau, measure(xs, noise), as_, reference.derivatives(tau, order))
                return np.concatenate([plant.dynamics(tau, xs, o.u), o.adaptive_rate])

            # the law at (t_k, x_k) was just evaluated for the log: it is RK4's first stage
            k1 = np.concatenate([plant.dynamics(t, x, out.u), out.adaptive_rate])
            s = _rk4(field, t, np.concatenate([x, a]), h, k1)
            x, a = s[:n], s[n:]
        else:
            if k % m == 0:
                held = (out.u, out.adaptive_rate)
            x = _rk4(lambda tau, xs, u=held[0]: plant.dynamics(tau, xs, u), t, x, h)
            if (k + 1) % m == 0:
                a = a + (m * h) * held[1]
        bar.update(1)
        if not (np.all(np.isfinite(x)) and np.all(np.abs(x) <= bound)
                and np.all(np.isfinite(a))):
            bar.close()
            message = f"{describe_bad_state(x, a, bound, plant.state_names)} at t = {t + h:.3f} s"
            raise DivergenceError(message, partial(k + 1, message))
    bar.close()
    return Trajectory(
        t=t_log, x=x_log, y=y_log, y_m=ym_log, u=u_log, z=z_log, adaptive=a_log,
        success=True, message="completed", meta=dict(meta or {}),
    )
