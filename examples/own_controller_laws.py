"""Two controllers of your own for fuzzyctl: PD (compiled with numba) and LQR (designed with
python-control on the linearised plant, written in Python).

Each factory takes the experiment's config (and the experiment file's
``[controller_options]`` as keyword arguments) and returns a law with fuzzyctl's protocol
(``fuzzyctl.laws.protocol.ControlLaw``): ``order``, ``n_adapted``,
``initial_adaptive_state()`` and ``law(t, x, adaptive, ref) -> LawOutput(u, adaptive_rate,
z)``, where x is the measured state (x_1 with the measurement noise), ref = [y_m, y_m',
y_m'', ...] at t, and neither law adapts anything (an empty adaptive state). Name them in
an experiment file (``controller = "own_controller_laws.py:pd"``), on the command line
(``--controller examples/own_controller_laws.py:pd``) or pass the object to
``fuzzyctl.rollout(config, controller=...)``.

PD has a ``kernel()``: fuzzyctl compiles it into its loops (the compiled MuJoCo engine, the
compiled analytic loop). LQR has none: it runs on MuJoCo's callback engine and the analytic
simulator's Python path, with the same numbers either way.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fuzzyctl.laws.kernel import CompiledLaw
from fuzzyctl.laws.protocol import LawOutput


@njit(cache=True)
def pd_kernel(params, t, x, adaptive, ref, rate, z):
    """u = -kp (x_1 - y_m) - kd (x_2 - y_m'); z = (e, e', 0, ...). params = [kp, kd]."""
    for i in range(z.shape[0]):
        z[i] = 0.0
    z[0] = x[0] - ref[0]
    z[1] = x[1] - ref[1]
    return -params[0] * z[0] - params[1] * z[1]


class PD:
    """Proportional-derivative feedback on the tracking error; no model, nothing adapted.

    Its one implementation is :func:`pd_kernel` (the call below runs it too)."""

    def __init__(self, kp: float, kd: float, order: int = 2) -> None:
        if order < 2:
            raise ValueError(f"PD needs x_1 and x_2: order >= 2, got {order}")
        self.params = np.array([float(kp), float(kd)])
        self.order, self.n_adapted = order, 0

    def initial_adaptive_state(self) -> np.ndarray:
        return np.zeros(0)

    def kernel(self) -> CompiledLaw:
        return CompiledLaw(pd_kernel, self.params)

    def __call__(self, t, x, adaptive, ref) -> LawOutput:
        z = np.empty(self.order)
        u = pd_kernel(self.params, float(t), np.asarray(x, float), np.zeros(0),
                      np.asarray(ref, float), np.zeros(0), z)
        return LawOutput(float(u), np.zeros(0), z)


def pd(config, kp: float = 100.0, kd: float = 20.0) -> PD:
    """The factory: PD with gains kp (per rad, or m) and kd; the defaults put Ex. 1's
    linearised pole (x_2' = 15.8 x_1 + 1.46 u) at s^2 + 29 s + 130."""
    return PD(kp, kd, order=len(config.x0))


class LinearTracking:
    """u = u_ff - K (x - x_ref): state feedback on the tracking error around the reference
    x_ref = (y_m, y_m'), with the feedforward u_ff = (y_m'' - A_21 y_m - A_22 y_m') / B_2 of
    the linear model x' = A x + B u. Written in Python (no kernel)."""

    def __init__(self, gain: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
        self.gain = np.asarray(gain, float).reshape(-1)
        self.a, self.b = np.asarray(a, float), np.asarray(b, float).reshape(-1)
        self.order, self.n_adapted = self.gain.shape[0], 0
        if self.order != 2:
            raise ValueError("this LQR example is for second-order plants (x_1, x_2)")

    def initial_adaptive_state(self) -> np.ndarray:
        return np.zeros(0)

    def __call__(self, t, x, adaptive, ref) -> LawOutput:
        target = np.array([ref[0], ref[1]])
        z = np.asarray(x, float) - target
        feedforward = (ref[2] - self.a[1] @ target) / self.b[1]
        return LawOutput(float(feedforward - self.gain @ z), np.zeros(0), z)


def linearised(config) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the experiment's analytic plant at x = 0, u = 0, by python-control's
    ``linearize`` of the plant as a nonlinear I/O system (its disturbance left out: the
    design model is the nominal plant)."""
    import control

    plant = config.build_plant()

    def update(t, x, u, params):
        f, g = plant.fg(np.asarray(x, float))
        drive = np.append(np.asarray(x, float)[1:], u[0])
        return f + g * drive

    system = control.nlsys(update, None, inputs=1, states=plant.order, name="plant")
    linear = control.linearize(system, np.zeros(plant.order), [0.0])
    return np.asarray(linear.A), np.asarray(linear.B)


def lqr(config, q: tuple[float, float] = (100.0, 1.0), r: float = 0.01) -> LinearTracking:
    """The factory: LQR on the linearised plant (python-control's ``lqr``) with
    Q = diag(q) on (e, e') and R = r on u."""
    import control

    a, b = linearised(config)
    gain, _, _ = control.lqr(a, b, np.diag(np.asarray(q, float)), np.array([[float(r)]]))
    return LinearTracking(np.asarray(gain), a, b)
