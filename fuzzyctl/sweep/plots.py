"""The sweep's plots, drawn from its table rows: ``iae_boxplot.png`` and ``heatmap.png``.

The box plot shows the IAE of the completed runs per controller and counts the diverged
and failed ones; the heat map shows the mean IAE over two axes (``heatmap`` in the sweep
file, see :attr:`fuzzyctl.sweep.spec.SweepSpec.heatmap_axes`). numpy and matplotlib are
imported where used, so importing this module (and :mod:`fuzzyctl.sweep.run`) stays cheap.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from fuzzyctl.sweep.spec import Sweep, cell_text


def write_plots(sweep: Sweep, rows: list[dict], out: Path) -> list[str]:
    """Save under ``out`` the plots that have something to show; return their file names."""
    from fuzzyctl.outputs.plots import figure_files, save_figure

    files = []
    if any(r["status"] != "pending" for r in rows):
        save_figure(plot_iae_boxplot(sweep, rows), out / "iae_boxplot.png")
        files += figure_files("iae_boxplot.png")
        pair = sweep.spec.heatmap_axes
        fig = plot_heatmap(sweep, rows, pair) if pair else None
        if fig is not None:
            save_figure(fig, out / "heatmap.png")
            files += figure_files("heatmap.png")
    return files


def _base_data(sweep: Sweep) -> dict:
    """The base experiment's data with the sweep's overrides (names list entries)."""
    from fuzzyctl.config.toml import apply_overrides

    try:
        return apply_overrides(sweep.experiment_data, sweep.spec.overrides)
    except Exception:  # noqa: BLE001  (only for labels: the runs report a bad override)
        return dict(sweep.experiment_data)


def iae_label(sweep: Sweep) -> str:
    """The IAE axis label, with the unit of the experiment's output times seconds."""
    unit = ""
    try:
        from fuzzyctl.config.experiment import build_config
        from fuzzyctl.runner import run_units

        unit = run_units(build_config(sweep.experiment_data, sweep.spec.overrides),
                         sweep.spec.backend).output
    except Exception:  # noqa: BLE001  (a label only; a broken base is the runs' error)
        unit = ""
    if sweep.joints:  # the table's iae: the joints' summed (fuzzyctl.analysis.metrics.totals)
        return (rf"IAE $\sum_j \int |q_j - y_m^j|\,dt$ over {len(sweep.joints)} joints "
                f"({unit} s)").replace("( s)", "(s)")
    return rf"IAE $\int |x_1 - y_m|\,dt$ ({unit} s)".replace("( s)", "(s)")


def axis_label(sweep: Sweep, name: str) -> str:
    """A heat map axis as a reader names it (not ``mujoco.overrides.bodies.0.mass_scale``)."""
    from fuzzyctl.analysis.units import readable_key

    if name == "controller":
        return "controller"
    axis = next((a for a in sweep.spec.grid.axes if a.name == name), None)
    key = axis.keys[0] if axis is not None and len(axis.keys) == 1 else name
    return readable_key(key, _base_data(sweep))


def plot_iae_boxplot(sweep: Sweep, rows: Sequence[Mapping[str, Any]]):
    """IAE of the tracked runs per controller; untracked, diverged and failed runs are
    counted under each box, never drawn in it."""
    import numpy as np

    from fuzzyctl.laws.controllers import label as controller_label
    from fuzzyctl.outputs.plots import new_figure

    fig, axes = new_figure(1, 1, width=max(4.0, 1.6 * len(sweep.controllers) + 2),
                           row_height=4.0)
    ax = axes[0, 0]
    data, labels = [], []
    for c in sweep.controllers:
        mine = [r for r in rows if r["controller"] == c]
        iae = [r["iae"] for r in mine if r["status"] == "ok" and r.get("iae") is not None]
        bad = {s: sum(r["status"] == s for r in mine) for s in _NOT_OK}
        data.append(iae)
        note = ", ".join(f"{n} {s}" for s, n in bad.items() if n)
        labels.append(f"{controller_label(c)}\n{len(iae)} tracked" + (f"\n{note}" if note else ""))
    ax.boxplot(data, tick_labels=labels, showfliers=False)
    rng = np.random.default_rng(0)
    for i, values in enumerate(data, start=1):
        ax.plot(i + rng.uniform(-0.12, 0.12, len(values)), values, ".", color="C0",
                alpha=0.6)
    flat = [v for d in data for v in d]
    if flat and min(flat) > 0 and max(flat) / min(flat) > 50:
        ax.set_yscale("log")
    ax.set_ylabel(iae_label(sweep))
    ax.set_title(f"{sweep.name}: IAE per controller ({sweep.spec.backend}; tracked runs)",
                 fontsize=10)
    return fig


#: Statuses that are not "tracked", in the order the plots count them.
_NOT_OK = ("untracked", "diverged", "failed")


def plot_heatmap(sweep: Sweep, rows: Sequence[Mapping[str, Any]], pair: tuple[str, str]):
    """Mean IAE of the tracked runs in each cell of two axes (one panel per controller
    unless "controller" is one of them), all panels on ONE colour scale so the controllers
    compare. A cell with untracked, diverged or failed runs says how many and is framed
    (red hatch: diverged or failed; orange dashes: untracked); a cell with no tracked run
    is not coloured by anything (grey, or light red when every run diverged). None if no
    run has both axes."""
    import matplotlib
    import numpy as np
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.patches import Rectangle

    from fuzzyctl.laws.controllers import label as controller_label
    from fuzzyctl.outputs.plots import new_figure, wrap_title

    a_name, b_name = pair

    def axis_values(name: str) -> list[Any]:
        if name == "controller":
            return list(sweep.controllers)
        return list(next(a for a in sweep.spec.grid.axes if a.name == name).values)

    def value(row: Mapping[str, Any], name: str) -> Any:
        return row["controller"] if name == "controller" else row.get(name)

    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="lightgrey")
    a_vals, b_vals = axis_values(a_name), axis_values(b_name)
    a_idx = {cell_text(v): i for i, v in enumerate(a_vals)}
    b_idx = {cell_text(v): i for i, v in enumerate(b_vals)}
    by_panel: dict[str, list] = {}
    for row in rows:
        if value(row, a_name) is None or value(row, b_name) is None:
            continue
        panel = "all" if "controller" in pair else row["controller"]
        by_panel.setdefault(panel, []).append(row)
    if not by_panel:
        return None
    panels = {}
    for panel, panel_rows in by_panel.items():
        cells: dict[tuple[int, int], list] = {}
        for row in panel_rows:
            key = (b_idx[cell_text(value(row, b_name))], a_idx[cell_text(value(row, a_name))])
            cells.setdefault(key, []).append(row)
        mean = np.full((len(b_vals), len(a_vals)), np.nan)
        for (i, j), members in cells.items():
            iae = [r["iae"] for r in members if r["status"] == "ok" and r["iae"] is not None]
            if iae:
                mean[i, j] = float(np.mean(iae))
        panels[panel] = (cells, mean)
    finite = np.concatenate([m[np.isfinite(m)] for _, m in panels.values()])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if hi <= lo:
        lo, hi = (lo * 0.9, hi * 1.1) if lo > 0 else (lo - 1.0, hi + 1.0)
    norm = LogNorm(lo, hi) if lo > 0 and hi / lo > 20 else Normalize(lo, hi)
    fig, axes = new_figure(1, len(panels), width=max(4.5, 0.9 * len(a_vals) + 2.5),
                           row_height=max(3.5, 0.6 * len(b_vals) + 1.5), sharex=False)
    image = None
    for ax, (panel, (cells, mean)) in zip(axes[0], panels.items(), strict=True):
        image = ax.imshow(np.ma.masked_invalid(mean), origin="lower", aspect="auto",
                          cmap=cmap, norm=norm)
        for (i, j), members in cells.items():
            n = len(members)
            bad = {s: sum(r["status"] == s for r in members) for s in _NOT_OK}
            pending = sum(r["status"] == "pending" for r in members)
            coloured = bool(np.isfinite(mean[i, j]))
            lines = [f"{mean[i, j]:.3g}"] if coloured else []
            lines += [f"{k}/{n} {s}" for s, k in bad.items() if k]
            lines += [f"{pending}/{n} pending"] if pending else []
            dark = coloured and norm(mean[i, j]) < 0.6
            ax.text(j, i, "\n".join(lines), ha="center", va="center", fontsize=7,
                    color="white" if dark else "black")
            if not coloured and bad["diverged"] + bad["failed"] == n:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="#f6c9c4",
                                       edgecolor="none", zorder=0.5))
            if bad["diverged"] or bad["failed"]:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//",
                                       edgecolor="tab:red", linewidth=1.2))
            elif bad["untracked"]:
                ax.add_patch(Rectangle((j - 0.45, i - 0.45), 0.9, 0.9, fill=False,
                                       linestyle="--", edgecolor="tab:orange", linewidth=1.5))
        ax.set_xticks(range(len(a_vals)), [_label(v) for v in a_vals], fontsize=8)
        ax.set_yticks(range(len(b_vals)), [_label(v) for v in b_vals], fontsize=8)
        ax.set_xlabel(axis_label(sweep, a_name))
        ax.set_ylabel(axis_label(sweep, b_name))
        ax.set_title(controller_label(panel) if panel != "all" else "all controllers", fontsize=10)
    fig.colorbar(image, ax=list(axes[0]), shrink=0.85,
                 label="mean " + iae_label(sweep) + ", tracked runs")
    width = 12 * int(fig.get_figwidth())  # characters a 9-pt line holds
    fig.suptitle(wrap_title(f"{sweep.name} ({sweep.spec.backend}): one colour scale for every "
                            "panel\nred hatch: some runs diverged or failed (light red: all); "
                            "orange dashes: some did not track; grey: none tracked", width),
                 fontsize=9)
    return fig


def _label(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else cell_text(value)
