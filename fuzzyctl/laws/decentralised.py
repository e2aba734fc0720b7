"""Decentralised AFBC: the paper's single-joint law on every actuated joint of an arm.

Joint j = 1..N is its own strict-feedback chain x^j = (q_j, q_j') (or (q_j, q_j', tau_j)
behind a motor) driven by its own u_j, with its own design: gains, memberships and the
(psi_i, thetahat_i) of each fuzzy step (:class:`~fuzzyctl.laws.afbc.AdaptiveFuzzyBackstepping`,
Eqs. 27-63 of Ho, Wong & Rad 2008). Nothing passes between the chains: the torques of the
other joints, the inertial coupling M_jl(q) q_l'', Coriolis, gravity and friction all enter
chain j as the unknown term its robust term thetahat_j phi_j tanh(.) must bound (the
paper's Assumption 4.4, taken per joint). That holds while the coupling stays bounded by
something the adaptation can reach: slow trajectories, light links. It fails when the
coupling grows with the motion (fast trajectories: C(q, q') q' grows as q'^2) or with the
load (a heavy payload: every M_jl grows), README "Multi-joint robots".

The implementation is the single-joint one, N times: the closed loop runs the single-joint
sample step (:func:`fuzzyctl.sim.loop.control_sample`, hence :func:`fuzzyctl.laws.afbc.afbc`)
once per joint on that joint's kernel, plan and state (:mod:`fuzzyctl.sim.mujoco`). This
class only holds the N designs and the layout of the stacked vectors: x = (x^1, ..., x^N),
u = (u_1, ..., u_N), adaptive = (a^1, ..., a^N), z likewise.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from fuzzyctl.errors import ConfigError
from fuzzyctl.laws.afbc import AdaptiveFuzzyBackstepping, AFBCKernel
from fuzzyctl.laws.protocol import LawOutput


class DecentralisedAFBC:
    """One :class:`AdaptiveFuzzyBackstepping` per joint; ``law(t, x, adaptive, refs)``.

    Args:
        laws: the joints' laws, in the plant's joint order.
        names: the joints' names (for messages and metadata); default ``joint 1..N``.
    """

    def __init__(self, laws: Sequence[AdaptiveFuzzyBackstepping],
                 names: Sequence[str] | None = None) -> None:
        if len(laws) == 0:
            raise ConfigError("a decentralised controller needs at least one joint's law")
        for j, law in enumerate(laws):
            if not isinstance(law, AdaptiveFuzzyBackstepping):
                raise ConfigError(f"joint {j + 1}'s law must be an AdaptiveFuzzyBackstepping "
                                  f"(the paper's law), got {type(law).__name__}")
        self.laws = tuple(laws)
        self.names = tuple(names) if names is not None else tuple(
            f"joint {j + 1}" for j in range(len(laws)))
        if len(self.names) != len(self.laws):
            raise ConfigError(f"{len(self.names)} joint names for {len(self.laws)} laws")
        self.state_slices = _slices([law.order for law in self.laws])
        self.adaptive_slices = _slices(
            [law.initial_adaptive_state().shape[0] for law in self.laws])

    @property
    def n_joints(self) -> int:
        return len(self.laws)

    @property
    def orders(self) -> tuple[int, ...]:
        """n_j of each joint's chain."""
        return tuple(law.order for law in self.laws)

    @property
    def order(self) -> int:
        """The stacked state's length, sum of n_j."""
        return sum(self.orders)

    @property
    def n_adapted(self) -> int:
        return sum(law.n_adapted for law in self.laws)

    @property
    def derivative_order(self) -> int:
        """The jet order every joint's kernel is packed at: the largest joint's need, so
        that the N kernels have one numba type (the loop indexes them by joint)."""
        return max(law.derivative_order for law in self.laws)

    def initial_adaptive_state(self) -> np.ndarray:
        return np.concatenate([law.initial_adaptive_state() for law in self.laws])

    def kernels(self) -> tuple[AFBCKernel, ...]:
        """Each joint's :class:`AFBCKernel`, all at :attr:`derivative_order`."""
        order = self.derivative_order
        return tuple(law.kernel(order) for law in self.laws)

    def __call__(self, t: float, x: np.ndarray, adaptive: np.ndarray, refs: np.ndarray
                 ) -> LawOutput:
        """u = (u_1, ..., u_N): joint j's law on its slice of x and adaptive with
        refs[j] = [y_m^j, y_m^j', ...]; the rates and z stacked like x and adaptive."""
        x = np.asarray(x, dtype=float)
        adaptive = np.asarray(adaptive, dtype=float)
        refs = np.atleast_2d(np.asarray(refs, dtype=float))
        if x.shape != (self.order,):
            raise ValueError(f"x must have shape ({self.order},) (the joints' states "
                             f"stacked, orders {self.orders}), got {x.shape}")
        if refs.shape[0] != self.n_joints:
            raise ValueError(f"refs must have one row per joint ({self.n_joints}), got "
                             f"shape {refs.shape}")
        outs = [law(t, x[s], adaptive[a], refs[j]) for j, (law, s, a) in enumerate(
            zip(self.laws, self.state_slices, self.adaptive_slices, strict=True))]
        return LawOutput(np.array([out.u for out in outs]),
                         np.concatenate([out.adaptive_rate for out in outs]),
                         np.concatenate([out.z for out in outs]))


def _slices(sizes: Sequence[int]) -> tuple[slice, ...]:
    ends = np.cumsum([0, *sizes])
    return tuple(slice(int(lo), int(hi)) for lo, hi in zip(ends[:-1], ends[1:], strict=True))
