"""The sweep's plots, drawn from its table rows: ``iae_boxplot.png`` and ``heatmap.png``.

The box plot shows the IAE of the completed runs per controller and counts the diverged
and failed ones; the heat map shows the mean IAE over two axes (``heatmap`` in the sweep
file, see :attr:`fuzzyctl.sweep_spec.SweepSpec.heatmap_axes`). numpy and matplotlib are
imported where used, so importing this module (and :mod:`fuzzyctl.sweep`) stays cheap.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from fuzzyctl.sweep_spec import Sweep, cell_text


def write_plots(sweep: Sweep, rows: list[dict], out: Path) -> list[str]:
    """Save under ``out`` the plots that have something to show; return their file names."""
    from fuzzyctl.plots import save_figure

    files = []
    if any(r["status"] != "pending" for r in rows):
        save_figure(plot_iae_boxplot(sweep, rows), out / "iae_boxplot.png")
        files.append("iae_boxplot.png")
        pair = sweep.spec.heatmap_axes
        fig = plot_heatmap(sweep, rows, pair) if pair else None
        if fig is not None:
            save_figure(fig, out / "heatmap.png")
            files.append("heatmap.png")
    return files


def plot_iae_boxplot(sweep: Sweep, rows: Sequence[Mapping[str, Any]]):
    """IAE of the completed runs per controller; diverged and failed runs are counted."""
    import numpy as np

    from fuzzyctl.plots import new_figure

    fig, axes = new_figure(1, 1, width=max(4.0, 1.6 * len(sweep.controllers) + 2),
                           row_height=4.0)
    ax = axes[0, 0]
    data, labels = [], []
    for c in sweep.controllers:
        mine = [r for r in rows if r["controller"] == c]
        iae = [r["iae"] for r in mine if r["status"] == "ok" and r.get("iae") is not None]
        bad = {s: sum(r["status"] == s for r in mine) for s in ("diverged", "failed")}
        data.append(iae)
        note = ", ".join(f"{n} {s}" for s, n in bad.items() if n)
        labels.append(f"{c}\n{len(iae)} ok" + (f"\n{note}" if note else ""))
    ax.boxplot(data, tick_labels=labels, showfliers=False)
    rng = np.random.default_rng(0)
    for i, values in enumerate(data, start=1):
        ax.plot(i + rng.uniform(-0.12, 0.12, len(values)), values, ".", color="C0",
                alpha=0.6)
    flat = [v for d in data for v in d]
    if flat and min(flat) > 0 and max(flat) / min(flat) > 50:
        ax.set_yscale("log")
    ax.set_ylabel(r"IAE $\int |x_1 - y_m|\,dt$")
    ax.set_title(f"{sweep.name}: IAE per controller ({sweep.spec.backend}; completed runs)",
                 fontsize=10)
    return fig


def plot_heatmap(sweep: Sweep, rows: Sequence[Mapping[str, Any]], pair: tuple[str, str]):
    """Mean IAE of the completed runs in each cell of two axes (one panel per controller
    unless "controller" is one of them); cells with diverged or failed runs say how many,
    cells with none completed are grey. None if no run has both axes."""
    import matplotlib
    import numpy as np
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.patches import Rectangle

    from fuzzyctl.plots import new_figure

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
    fig, axes = new_figure(1, len(by_panel), width=max(4.5, 0.9 * len(a_vals) + 2.5),
                           row_height=max(3.5, 0.6 * len(b_vals) + 1.5), sharex=False)
    for ax, (panel, panel_rows) in zip(axes[0], by_panel.items(), strict=True):
        cells: dict[tuple[int, int], list] = {}
        for row in panel_rows:
            key = (b_idx[cell_text(value(row, b_name))], a_idx[cell_text(value(row, a_name))])
            cells.setdefault(key, []).append(row)
        mean = np.full((len(b_vals), len(a_vals)), np.nan)
        for (i, j), members in cells.items():
            iae = [r["iae"] for r in members if r["status"] == "ok" and r["iae"] is not None]
            if iae:
                mean[i, j] = float(np.mean(iae))
        finite = mean[np.isfinite(mean)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        norm = LogNorm(lo, hi) if lo > 0 and hi / lo > 20 else Normalize(lo, hi)
        image = ax.imshow(np.ma.masked_invalid(mean), origin="lower", aspect="auto",
                          cmap=cmap, norm=norm)
        for (i, j), members in cells.items():
            n = len(members)
            bad = {s: sum(r["status"] == s for r in members) for s in ("diverged", "failed")}
            pending = sum(r["status"] == "pending" for r in members)
            lines = [f"{mean[i, j]:.3g}"] if np.isfinite(mean[i, j]) else []
            lines += [f"{k}/{n} {s}" for s, k in bad.items() if k]
            lines += [f"{pending}/{n} pending"] if pending else []
            ax.text(j, i, "\n".join(lines), ha="center", va="center", fontsize=7,
                    color="black" if not np.isfinite(mean[i, j]) else "white")
            if bad["diverged"] or bad["failed"]:
                ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//",
                                       edgecolor="tab:red", linewidth=1.2))
        ax.set_xticks(range(len(a_vals)), [_label(v) for v in a_vals], fontsize=8)
        ax.set_yticks(range(len(b_vals)), [_label(v) for v in b_vals], fontsize=8)
        ax.set_xlabel(a_name)
        ax.set_ylabel(b_name)
        ax.set_title(f"{panel}: mean IAE" if panel != "all" else "mean IAE", fontsize=10)
        fig.colorbar(image, ax=ax, shrink=0.85)
    fig.suptitle(f"{sweep.name} ({sweep.spec.backend})\nred hatch: some runs diverged or "
                 "failed; grey: none completed", fontsize=9)
    return fig


def _label(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else cell_text(value)
