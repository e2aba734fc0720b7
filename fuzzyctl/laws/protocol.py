"""What every control law in fuzzyctl looks like (one signature for both simulators)."""

from __future__ import annotations

from typing import NamedTuple, Protocol

import numpy as np


class LawOutput(NamedTuple):
    """What a control law returns at one instant."""

    u: float
    adaptive_rate: np.ndarray  # time derivative of the adaptive state
    z: np.ndarray  # the law's error variables (z_1..z_n for backstepping)


class ControlLaw(Protocol):
    """A pure law: ``law(t, x, adaptive, ref) -> LawOutput``.

    ``ref`` is [y_m, y_m', y_m'', ...] at t with at least ``order + 1`` entries; the law
    keeps no hidden state: the simulator integrates ``adaptive`` from ``adaptive_rate``.
    """

    @property
    def order(self) -> int: ...

    @property
    def n_adapted(self) -> int: ...

    def initial_adaptive_state(self) -> np.ndarray: ...

    def __call__(
        self, t: float, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray
    ) -> LawOutput: ...


class JointShape:
    """One joint of a multi-joint law written in Python (a baseline such as computed
    torque): the order of its chain, no adaptive state. Such a law has ``laws``, one
    JointShape per joint, and is called as ``law(t, x, adaptive, refs)`` on the stacked x
    with one row of refs per joint, returning u with one entry per joint (it runs on the
    MuJoCo callback engine)."""

    def __init__(self, order: int) -> None:
        self.order = int(order)

    n_adapted = 0

    def initial_adaptive_state(self) -> np.ndarray:
        return np.zeros(0)


class LawWrapper:
    """Base for a law that wraps another: forwards order, n_adapted and the initial
    adaptive state to ``self.law`` (a saturation, a compiled copy, a test recorder)."""

    law: ControlLaw

    @property
    def order(self) -> int:
        return self.law.order

    @property
    def n_adapted(self) -> int:
        return self.law.n_adapted

    def initial_adaptive_state(self) -> np.ndarray:
        return self.law.initial_adaptive_state()


def check_inputs(law: ControlLaw, x: np.ndarray, adaptive: np.ndarray, ref: np.ndarray,
                 *, ref_entries: int = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, adaptive and ref as contiguous float arrays of the shapes ``law`` needs.

    Raises:
        ValueError: a wrong shape, saying which was expected and which came.
    """
    x = np.ascontiguousarray(x, dtype=float)
    adaptive = np.ascontiguousarray(adaptive, dtype=float)
    ref = np.ascontiguousarray(ref, dtype=float)
    if x.shape != (law.order,):
        raise ValueError(f"x must have shape ({law.order},), got {x.shape}")
    size = law.initial_adaptive_state().shape[0]
    if adaptive.shape != (size,):
        raise ValueError(f"adaptive state must have shape ({size},), got {adaptive.shape}")
    if ref.ndim != 1 or ref.shape[0] < ref_entries:
        raise ValueError(f"ref must be [y_m, y_m', ...] with >= {ref_entries} entries, got "
                         f"shape {ref.shape}")
    return x, adaptive, ref
