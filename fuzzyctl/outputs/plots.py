"""Figures drawn from saved :class:`~fuzzyctl.sim.trajectory.Trajectory` objects.

The layouts follow Ho, Wong & Rad (2008), Section 6:

* Fig. 3 (IAFC, Ex. 1): (a) y_m (solid) and y (dashed), (b) control u.
* Figs. 4-6 (AFBC, Ex. 1-2): (a), (b) as above, (c) the adapted thetahat_i and psi_i.
* Figs. 7-8 (AFBC, Ex. 3): (a), (b), (c) thetahat_2, thetahat_3, (d) psi_2, psi_3.

Figures are built on :class:`matplotlib.figure.Figure` with an explicit Agg canvas: no
pyplot, hence no global figure registry to leak, no display needed. ``save_figure`` writes
a PNG atomically.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from fuzzyctl.analysis.units import Units, trajectory_units
from fuzzyctl.analysis.units import label as unit_label
from fuzzyctl.core.io import atomic_path
from fuzzyctl.sim.trajectory import Trajectory

if TYPE_CHECKING:
    from fuzzyctl.config.experiment import ExperimentConfig

#: One adaptive-parameter panel: adaptive-state column -> legend label.
AdaptivePanel = Mapping[int, str]

_PANEL_LETTERS = "abcdefgh"


def adaptive_panels(config: ExperimentConfig, layout: str) -> list[AdaptivePanel]:
    """Columns and labels of the AFBC estimates to plot, for ``layout`` (see
    :class:`fuzzyctl.studies.figures.PaperFigure`).

    The adaptive state is (psi_1, thetahat_1, ..., psi_n, thetahat_n); steps with a known
    model (``fuzzy = false``, step 1 of Ex. 1 and 3) keep theirs constant and are left out.
    """
    if layout == "none":
        return []
    fuzzy = [i for i, step in enumerate(config.afbc.steps) if step.fuzzy]
    thetas = {2 * i + 1: rf"$\hat\theta_{i + 1}$" for i in fuzzy}
    psis = {2 * i: rf"$\psi_{i + 1}$" for i in fuzzy}
    if layout == "joint":
        return [thetas | psis]
    if layout == "split":
        return [thetas, psis]
    raise ValueError(f"adaptive layout must be 'none', 'joint' or 'split', got {layout!r}")


def new_figure(rows: int, cols: int = 1, *, width: float = 7.0, row_height: float = 2.3,
               sharex: bool = True) -> tuple[Figure, np.ndarray]:
    """A Figure on an Agg canvas with a (rows, cols) array of axes."""
    fig = Figure(figsize=(width * cols, row_height * rows + 0.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    return fig, axes


def _end_note(traj: Trajectory) -> str:
    return "" if traj.success else f" (stopped at t = {traj.t[-1]:.2f} s)"


def _mark_stop(ax: Axes, traj: Trajectory, color) -> None:
    """A vertical dotted line where a diverged rollout stopped."""
    if not traj.success and len(traj.t):
        ax.axvline(float(traj.t[-1]), color=color, linestyle=":", linewidth=1.0)


def wrap_title(title: str, width: int = 72) -> str:
    """``title`` with each line wrapped at ``width`` characters: a 7-inch figure's title
    holds about 75 at 11 pt, and a longer one is cut off at both edges."""
    import textwrap

    return "\n".join(textwrap.fill(line, width) or line for line in title.splitlines())


def _letter(ax: Axes, index: int, text: str) -> None:
    ax.set_title(f"({_PANEL_LETTERS[index]}) {text}", loc="left", fontsize=10)


def _colors(n: int) -> list:
    return [f"C{i % 10}" for i in range(n)]


def _legend(ax: Axes, **kwargs) -> None:
    """The legend to the right of the axes, never over the data."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
              fontsize=8, frameon=False, **kwargs)


def _units(traj_by_label: Mapping[str, Trajectory]) -> Units:
    return trajectory_units(next(iter(traj_by_label.values())))


def plot_output(ax: Axes, traj_by_label: Mapping[str, Trajectory], *,
                show_measured: bool = True) -> None:
    """Panel (a) of Figs. 3-8: y_m solid, the system output y = x_1 dashed (runs with a
    reference of their own: each dotted in the run's colour).

    With output noise (measured y != x_1, Ex. 2-3) the measured output the controller saw
    is drawn thin and faint behind.
    """
    first = next(iter(traj_by_label.values()))
    ax.plot(first.t, first.y_m, color="k", linewidth=1.4, label=r"$y_m$ (reference)")
    same = all(len(tr.t) == len(first.t) and np.array_equal(tr.y_m, first.y_m)
               for tr in traj_by_label.values())
    for (label, traj), color in zip(traj_by_label.items(), _colors(len(traj_by_label)),
                                    strict=True):
        if not same and traj is not first:  # runs with other references: each its own
            ax.plot(traj.t, traj.y_m, color=color, linewidth=0.9, linestyle=":")
        noisy = show_measured and not np.allclose(traj.y, traj.x[:, 0])
        if noisy:
            ax.plot(traj.t, traj.y, color=color, linewidth=0.4, alpha=0.35,
                    label="measured (noisy)" if len(traj_by_label) == 1 else None)
        name = label if len(traj_by_label) > 1 else "$y = x_1$"
        ax.plot(traj.t, traj.x[:, 0], color=color, linestyle="--", linewidth=1.3,
                label=f"{name}{_end_note(traj)}")
        _mark_stop(ax, traj, color)
    ax.set_ylabel(unit_label("output", _units(traj_by_label).output))
    _legend(ax)


def command_limits(traj: Trajectory, signal: str = "u") -> tuple[float, float] | None:
    """(low, high) where ``signal`` ("u", or "x_3": a motor run's actuator ctrl) saturates:
    the intersection of every limit the verdict knows (``traj.meta``'s bounds: the
    actuator's ctrlrange and forcerange / gain, a motor's voltage and torque ranges, the
    loop's control limit; :func:`fuzzyctl.analysis.signals.saturation_fraction`). None:
    unlimited."""
    from fuzzyctl.analysis.signals import command_limits

    limits = [(lo, hi) for which, lo, hi in command_limits(
        traj.meta.get("bounds"), traj.meta.get("control_limit")) if which == signal]
    if not limits:
        return None
    return max(lo for lo, _ in limits), min(hi for _, hi in limits)


def applied_command(traj: Trajectory, signal: str = "u") -> np.ndarray | None:
    """The command the actuator applies: ``signal`` clipped to :func:`command_limits`, what
    MuJoCo does to ctrl (ctrlrange, then forcerange on gain x ctrl) and a motor to its
    voltage (an input disturbance adds to ctrl before MuJoCo's clamp: not included).
    None when the command has no limit."""
    limits = command_limits(traj, signal)
    if limits is None:
        return None
    value = np.asarray(traj.u if signal == "u" else traj.x[:, 2], dtype=float)
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(value), np.clip(value, *limits), value)


def _draw_limits(ax: Axes, limits: set[tuple[float, float]]) -> None:
    """Dashed lines at each (low, high), labelled once."""
    label = "actuator limits"
    for lo, hi in sorted(limits):
        for value in (lo, hi):
            if np.isfinite(value):
                ax.axhline(value, color="0.35", linestyle="--", linewidth=0.9, label=label,
                           zorder=1.5)
                label = None


def plot_control(ax: Axes, traj_by_label: Mapping[str, Trajectory], *,
                 legend: bool = True, signal: str = "u") -> None:
    """Panel (b) of Figs. 3-8: the control input u(t), in its unit (N, V, N m); with
    actuator limits (:func:`command_limits`) dashed, and the applied (clamped) command
    drawn over the commanded one (orange for one run, faint in the run's colour for
    several). ``signal="x_3"``: a motor run's torque."""
    limits: set[tuple[float, float]] = set()
    single = len(traj_by_label) == 1
    for (label, traj), color in zip(traj_by_label.items(), _colors(len(traj_by_label)),
                                    strict=True):
        value = traj.u if signal == "u" else traj.x[:, 2]
        applied = applied_command(traj, signal)
        if applied is None:
            ax.plot(traj.t, value, color=color, linewidth=0.9, label=label)
        else:
            limits.add(command_limits(traj, signal))
            ax.plot(traj.t, value, color="C1" if single else color, linewidth=0.8,
                    alpha=0.8 if single else 0.35, label="commanded" if single else None)
            ax.plot(traj.t, applied, color=color, linewidth=0.9,
                    label="applied (clamped)" if single else label)
        _mark_stop(ax, traj, color)
    _draw_limits(ax, limits)
    units = _units(traj_by_label)
    unit = units.control if signal == "u" else "N m" if units.output == "rad" else "N"
    ax.set_ylabel(unit_label(f"${signal}$", unit))
    if legend and (len(traj_by_label) > 1 or limits):
        _legend(ax)


def joint_panels(traj_by_label: Mapping[str, Trajectory]) -> list[tuple[str, int, str]]:
    """The other joints (name, qpos address, unit) the runs recorded, e.g. the cart-pole's
    cart: what the law does not control but the physics moves."""
    first = next(iter(traj_by_label.values()))
    if first.qpos is None:
        return []
    return [j for j in _units(traj_by_label).joints if j[1] < first.qpos.shape[1]]


def plot_joint(ax: Axes, traj_by_label: Mapping[str, Trajectory], joint: tuple[str, int, str],
               *, legend: bool = True) -> None:
    """A recorded joint's position against t (e.g. the cart's drift on its rail)."""
    name, address, unit = joint
    for (label, traj), color in zip(traj_by_label.items(), _colors(len(traj_by_label)),
                                    strict=True):
        if traj.qpos is not None and address < traj.qpos.shape[1]:
            ax.plot(traj.t, traj.qpos[:, address], color=color, linewidth=1.1, label=label)
            _mark_stop(ax, traj, color)
    ax.axhline(0.0, color="k", linewidth=0.5)
    ax.set_ylabel(unit_label(name, unit))
    if legend and len(traj_by_label) > 1:
        _legend(ax)


def plot_adaptive(ax: Axes, traj: Trajectory, panel: AdaptivePanel) -> None:
    """Panels (c)/(d) of Figs. 4-8: the named adaptive-state columns against t.

    The estimates are pure numbers: the law adds the z_i with unit coefficients (Eq. 27),
    as the paper does, so psi_i and thetahat_i carry no physical unit."""
    for (column, label), color in zip(panel.items(), _colors(len(panel)), strict=True):
        if not 0 <= column < traj.adaptive.shape[1]:
            raise ValueError(
                f"adaptive column {column} outside 0..{traj.adaptive.shape[1] - 1}"
            )
        ax.plot(traj.t, traj.adaptive[:, column], color=color, linewidth=1.1, label=label)
    _mark_stop(ax, traj, "grey")
    ax.set_ylabel("estimate (no unit)")
    _legend(ax)


def plot_paper_figure(
    traj_by_label: Mapping[str, Trajectory],
    *,
    title: str,
    adaptive_labels: Sequence[AdaptivePanel] = (),
    show_measured: bool = True,
) -> Figure:
    """The layout of the paper's Figs. 3-8, plus a panel per other recorded joint.

    Args:
        traj_by_label: one trajectory (or several to overlay in (a) and (b)); the adaptive
            panels use the first.
        title: the figure title.
        adaptive_labels: one mapping per adaptive panel, column of ``traj.adaptive`` ->
            legend label. Empty for Fig. 3 (IAFC: output and control only); one panel for
            Figs. 4-6; two (thetahat, psi) for Figs. 7-8.
        show_measured: draw the noisy measured output behind y in (a).

    A MuJoCo run of the cart-pole also gets the cart's position (the law does not control
    it; it drifts), from ``traj.qpos`` and the joints in ``traj.meta["units"]``; a motor
    run whose torque x_3 (the actuator's ctrl) is limited gets a panel of it. Panel (b)
    draws the actuator's limits and the applied command (:func:`plot_control`).
    """
    if not traj_by_label:
        raise ValueError("plot_paper_figure needs at least one trajectory")
    joints = joint_panels(traj_by_label)
    first = next(iter(traj_by_label.values()))
    torque = command_limits(first, "x_3") is not None  # a motor whose torque saturates
    fig, axes = new_figure(2 + torque + len(joints) + len(adaptive_labels))
    ax = axes[:, 0]
    plot_output(ax[0], traj_by_label, show_measured=show_measured)
    _letter(ax[0], 0, r"desired $y_m$ (solid) and output $y$ (dashed)")
    plot_control(ax[1], traj_by_label)
    _letter(ax[1], 1, "control input $u$")
    row = 2
    if torque:
        plot_control(ax[row], traj_by_label, signal="x_3")
        _letter(ax[row], row, "motor torque $x_3$ (the actuator's ctrl)")
        row += 1
    for joint in joints:
        plot_joint(ax[row], traj_by_label, joint)
        _letter(ax[row], row, f"{joint[0]} position (not controlled)")
        row += 1
    for panel in adaptive_labels:
        plot_adaptive(ax[row], first, panel)
        _letter(ax[row], row, "estimated parameters: " + ", ".join(panel.values()))
        row += 1
    ax[-1].set_xlabel("t (s)")
    fig.suptitle(wrap_title(title), fontsize=11)
    return fig


def plot_comparison(traj_by_label: Mapping[str, Trajectory], *, title: str) -> Figure:
    """Several runs on one experiment: (a) outputs, (b) error x_1 - y_m, (c) u, and a
    panel per other recorded joint (the cart).

    Used for Ex. 1's AFBC-vs-IAFC comparison (Figs. 3-4 side by side), to set each
    AFBC run against the exact-model backstepping controller, and by ``fuzzyctl compare``.
    """
    if not traj_by_label:
        raise ValueError("plot_comparison needs at least one trajectory")
    joints = joint_panels(traj_by_label)
    fig, axes = new_figure(3 + len(joints))
    ax = axes[:, 0]
    plot_output(ax[0], traj_by_label, show_measured=False)
    _letter(ax[0], 0, r"$y_m$ (solid, black) and outputs $x_1$ (dashed)")
    for (label, traj), color in zip(traj_by_label.items(), _colors(len(traj_by_label)),
                                    strict=True):
        ax[1].plot(traj.t, traj.error, color=color, linewidth=1.0, label=label)
        _mark_stop(ax[1], traj, color)
    ax[1].axhline(0.0, color="k", linewidth=0.5)
    ax[1].set_ylabel(unit_label(r"$x_1 - y_m$", _units(traj_by_label).output))
    _letter(ax[1], 1, "tracking error (colours as in (a))")
    plot_control(ax[2], traj_by_label, legend=False)
    _letter(ax[2], 2, "control input $u$")
    for row, joint in enumerate(joints, start=3):
        plot_joint(ax[row], traj_by_label, joint, legend=False)
        _letter(ax[row], row, f"{joint[0]} position (not controlled)")
    ax[-1].set_xlabel("t (s)")
    fig.suptitle(wrap_title(title), fontsize=11)
    return fig


def plot_joints(traj_by_label: Mapping[str, Trajectory], *, title: str) -> Figure:
    """A multi-joint run per joint (one row each): y_m^j and q_j (as :func:`plot_output`),
    and u_j (:func:`plot_control`); several runs on the same joints overlay (a controller
    against baselines). Each row is titled with the joint and, for one run, its verdict
    when it failed (``summaries``)."""
    if not traj_by_label:
        raise ValueError("plot_joints needs at least one trajectory")
    first = next(iter(traj_by_label.values()))
    if first.joints is None:
        raise ValueError("plot_joints needs a multi-joint run (traj.joints)")
    names = [j["joint"] for j in first.joints]
    fig, axes = new_figure(len(names), 2, width=5.2, row_height=2.0)
    for row, name in enumerate(names):
        views = {label: traj.joint(name) for label, traj in traj_by_label.items()}
        plot_output(axes[row, 0], views, show_measured=False)
        axes[row, 0].set_title(f"{name}: $y_m$ (solid) and $q$ (dashed)", loc="left",
                               fontsize=9)
        plot_control(axes[row, 1], views)
        axes[row, 1].set_title(f"{name}: $u$ (limits dashed)", loc="left", fontsize=9)
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    fig.suptitle(title, fontsize=11)
    return fig


def _robust_limits(values: Sequence[np.ndarray], floor: float) -> tuple[float, float]:
    """Symmetric y-limits covering the bulk of the data (a diverged run would flatten it)."""
    finite = np.concatenate([np.asarray(v, float)[np.isfinite(v)] for v in values] or [[0.0]])
    span = float(np.percentile(np.abs(finite), 98)) if finite.size else floor
    span = max(span, floor) * 1.3
    return -span, span


def plot_survival(
    groups: Mapping[str, Mapping[str, Trajectory]],
    *,
    title: str,
    second: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    second_label: str = "",
) -> Figure:
    """Many runs per group (e.g. 20 IAFC seeds, without and with projection).

    One column per group: the top row overlays every run's output x_1 on y_m, survivors
    in blue and diverged runs in red with a cross where they stopped; the optional second
    row draws a per-run signal (e.g. IAFC's ghat(x(t)), whose zero crossing makes u
    singular) with the same colours. Extends the paper's Fig. 3, which shows one run.
    """
    if not groups:
        raise ValueError("plot_survival needs at least one group")
    rows = 1 if second is None else 2
    fig, axes = new_figure(rows, len(groups), width=5.5, row_height=3.0)
    for col, (group, runs) in enumerate(groups.items()):
        ax = axes[0, col]
        failed = sum(not tr.success for tr in runs.values())
        t_ref = next(iter(runs.values())).t if runs else np.zeros(1)
        ym = next(iter(runs.values())).y_m if runs else np.zeros(1)
        lo, hi = _robust_limits([ym], floor=0.05)
        lo, hi = min(lo, -0.5), max(hi, 0.5)
        for tr in runs.values():
            color = "tab:blue" if tr.success else "tab:red"
            ax.plot(tr.t, tr.x[:, 0], color=color, linewidth=0.8, alpha=0.7,
                    zorder=3 if tr.success else 2)
            if not tr.success and len(tr.t):
                ax.plot(tr.t[-1], np.clip(tr.x[-1, 0], lo, hi), "x", color=color)
        ax.plot(t_ref, ym, color="k", linewidth=1.4)
        ax.set_ylim(lo, hi)
        ax.set_title(f"{group}: {len(runs) - failed}/{len(runs)} survive "
                     f"(red = diverged, x = stop)", fontsize=9)
        first = next(iter(runs.values()), None)
        ax.set_ylabel(unit_label(r"$x_1$", trajectory_units(first).output if first else ""))
        if second is not None:
            ax2 = axes[1, col]
            signals = second.get(group, {})
            for name, tr in runs.items():
                if name in signals:
                    color = "tab:blue" if tr.success else "tab:red"
                    ax2.plot(tr.t[: len(signals[name])], signals[name], color=color,
                             linewidth=0.8, alpha=0.7, zorder=3 if tr.success else 2)
            ax2.axhline(0.0, color="k", linewidth=0.6)
            # Limits from the survivors: a diverging run's signal would flatten the rest.
            kept = [signals[n] for n, tr in runs.items() if tr.success and n in signals]
            if kept or signals:
                lo2, hi2 = _robust_limits(kept or list(signals.values()), floor=0.5)
                ax2.set_ylim(min(lo2, -0.5 * hi2), hi2)
            ax2.set_ylabel(second_label)
        axes[-1, col].set_xlabel("t (s)")
    fig.suptitle(wrap_title(title), fontsize=11)
    return fig


def save_figure(fig: Figure, path: str | os.PathLike, *, dpi: int = 120,
                svg: bool = True) -> Path:
    """Write ``fig`` as PNG and, with ``svg``, as SVG beside it (same name, ``.svg``),
    each atomically (a reader never sees a half-written image); returns the PNG's path.

    The temporary file's suffix is not ``.png``, so the format is given explicitly.
    The figure's canvas is cleared afterwards; the Figure is not reused.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    if svg:
        with atomic_path(path.with_suffix(".svg")) as tmp:
            fig.savefig(tmp, format="svg")
    fig.clear()
    return path


def figure_files(path: str | os.PathLike, *, svg: bool = True) -> list[str]:
    """The file names :func:`save_figure` writes for ``path``: the PNG, and its SVG."""
    path = Path(path)
    return [path.name] + ([path.with_suffix(".svg").name] if svg else [])
