"""What a video draws over and under the 3D view: the text overlay (time, x_1, y_m, the
error, u, the other joints, the ghost's legend) and the plot strip below it, with its
moving cursor (:mod:`fuzzyctl.outputs.render`'s module docstring describes a frame).
"""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from fuzzyctl.sim.trajectory import Trajectory

GHOST_RGBA = (0.2, 1.0, 0.35, 0.55)
"""Colour of the reference-pose ghost (RGB, alpha): green against the models' orange links."""


_X1_COLOR = "#1f5fbf"
_YM_COLOR = "#d62728"
_Y_COLOR = "#7f9fcf"
_U_COLOR = "#2a7f3f"
_CURSOR_RGB = (40, 40, 40)


def _font_path() -> str:
    from matplotlib import font_manager

    # str(): matplotlib's FontPath does not pickle
    return str(font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans Mono")))


class _Plot:
    """The static plot strip (x_1, y and y_m above; u below), drawn once; ``frame(t)`` adds
    the cursor by pixel operations."""

    def __init__(self, traj: Trajectory, *, joint: str, unit: str, control_unit: str,
                 width: int, height: int):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        from fuzzyctl.analysis.units import label

        t = np.asarray(traj.t, dtype=float)
        x1 = np.asarray(traj.x, dtype=float)[:, 0]
        y = np.asarray(traj.y, dtype=float)
        y_m = np.asarray(traj.y_m, dtype=float)
        u = np.asarray(traj.u, dtype=float)
        # Sizes below are in points, which scale with dpi: a 640 x 180 strip is the design.
        scale = max(min(width / 640, height / 180), 0.5)
        dpi = 100 * scale
        fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi, layout="constrained")
        fig.get_layout_engine().set(w_pad=2 / 72, h_pad=1 / 72, hspace=0.0)
        FigureCanvasAgg(fig)
        ax, ax_u = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
        noisy = np.nanmax(np.abs(y - x1), initial=0.0) > 0
        if noisy:
            ax.plot(t, y, color=_Y_COLOR, lw=0.6, alpha=0.7, label="y (measured)")
        ax.plot(t, x1, color=_X1_COLOR, lw=1.6, label=f"x1 = {joint}")
        ax.plot(t, y_m, color=_YM_COLOR, lw=1.4, ls="--", label="y_m (reference)")
        _limits(ax, np.concatenate([x1, y_m]))
        ax_u.plot(t, u, color=_U_COLOR, lw=0.9)
        _limits(ax_u, u)
        ax_u.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0)
        ax_u.set_xlabel("t (s)", fontsize=9, labelpad=1)
        ax.set_ylabel(label("x1", unit), fontsize=9, labelpad=2)
        ax_u.set_ylabel(label("u", control_unit), fontsize=9, labelpad=2)
        for a in (ax, ax_u):
            a.tick_params(labelsize=8, length=3, width=0.6, pad=2)
            a.grid(True, lw=0.4, alpha=0.5)
            for spine in a.spines.values():
                spine.set_linewidth(0.6)
        ax.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize=8, ncol=3,
                  frameon=False, handlelength=2.0, borderaxespad=0.1, columnspacing=1.2)
        fig.align_ylabels([ax, ax_u])
        fig.canvas.draw()
        image = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        self.background = np.full((height, width, 3), 255, dtype=np.uint8)
        h, w = min(height, image.shape[0]), min(width, image.shape[1])
        self.background[:h, :w] = image[:h, :w]
        self._boxes = []
        for a in (ax, ax_u):
            box = a.get_window_extent()
            self._boxes.append(((int(math.ceil(box.x0)) + 1, int(math.floor(box.x1))),
                                (height - int(math.floor(box.y1)) + 1,
                                 height - int(math.ceil(box.y0)))))
        # Linear axes: data to pixels is one affine map per panel, kept as its matrix (the
        # strip is sent to worker processes, which then need no matplotlib).
        self._affines = [a.transData.frozen().get_matrix().copy() for a in (ax, ax_u)]
        self._height = height
        self._radius = max(2, round(3.5 * scale))
        self._cursor = max(2, round(2 * scale))
        self._series = ((0, y_m, _YM_COLOR), (0, x1, _X1_COLOR), (1, u, _U_COLOR))

    def _pixel(self, panel: int, point: tuple[float, float]) -> np.ndarray:
        return (self._affines[panel] @ np.array([point[0], point[1], 1.0]))[:2]

    def frame(self, time: float, sample: int) -> np.ndarray:
        panel = self.background.copy()
        for index, ((c0, c1), (r0, r1)) in enumerate(self._boxes):
            col = int(round(self._pixel(index, (time, 0.0))[0]))
            col = min(max(col, c0), c1 - 1)
            future = panel[r0:r1, col + 1:c1]
            future[:] = (future * 0.4 + 255 * 0.6).astype(np.uint8)
            panel[r0:r1, max(col + 1 - self._cursor, c0):col + 1] = _CURSOR_RGB
        for index, series, color in self._series:
            value = series[sample]
            if np.isfinite(value):
                col, row = self._pixel(index, (time, value))
                self._dot(panel, index, int(round(self._height - row)), int(round(col)), color)
        return panel

    def _dot(self, panel: np.ndarray, index: int, row: int, col: int, color: str) -> None:
        r = self._radius
        rows, cols = np.ogrid[-r:r + 1, -r:r + 1]
        mask = rows**2 + cols**2 <= r * r + r
        top, left = row - r, col - r
        (cmin, cmax), (rmin, rmax) = self._boxes[index]
        r0, c0 = max(top, rmin), max(left, cmin)
        r1 = min(row + r + 1, rmax)
        c1 = min(col + r + 1, cmax)
        if r0 >= r1 or c0 >= c1:
            return
        rgb = np.array([int(color[i:i + 2], 16) for i in (1, 3, 5)], dtype=np.uint8)
        region = panel[r0:r1, c0:c1]
        region[mask[r0 - top:r1 - top, c0 - left:c1 - left]] = rgb


def _limits(ax, values: np.ndarray) -> None:
    """y-limits around the finite values, padded by 8 %."""
    finite = values[np.isfinite(values)]
    low, high = (finite.min(), finite.max()) if finite.size else (-1.0, 1.0)
    pad = max(0.08 * (high - low), 1e-3)
    ax.set_ylim(low - pad, high + pad)


class _Overlay:
    """Time, x_1, y_m, the error, u and the other joints' positions, written bottom left;
    the ghost's legend top right. With ``tracked`` (a multi-joint run: each joint's name,
    unit and control unit) a table of every joint's q, y_m, error e and u instead."""

    def __init__(self, *, unit: str, control_unit: str, joints: tuple[tuple[str, str], ...],
                 width: int, height: int, ghost: bool,
                 tracked: tuple[tuple[str, str, str], ...] = ()):
        size = max(8, round(height / 34))
        if tracked:  # a row per joint: a smaller font keeps the box off the arm
            size = max(8, round(size * 0.85))
        self._font_file = _font_path()
        self._sizes = (size, max(7, round(size * 0.85)))
        self._font, self._small = (ImageFont.truetype(self._font_file, s) for s in self._sizes)
        self._unit, self._control_unit, self._joints = unit, control_unit, joints
        self._tracked = tracked
        self._names = max(len(n) for n in ("y_m", "joint", *(name for name, _ in joints),
                                           *(name for name, _, _ in tracked)))
        self._ghost = ghost
        self._pad = pad = max(3, size // 2)
        self._line_h = round(size * 1.25)
        probe = ImageDraw.Draw(Image.new("RGB", (1, 1)))
        # a fixed box: it never jitters
        n = len(tracked)
        widest = (self._table_lines(-8888.88, [-88.8888] * n, [88.8888] * n, [-88888.8] * n,
                                    [-8888.888] * len(joints)) if tracked else
                  self._lines(-8888.88, -88.8888, 88.8888, -88888.8, [-8888.888] * len(joints)))
        text_w = max(probe.textlength(line, font=self._font) for line in widest)
        text_h = self._line_h * (len(widest) - 1) + size
        self._box = (pad, height - pad * 3 - text_h, pad * 3 + text_w, height - pad)
        label = "ghost (behind): reference pose (y_m)"
        swatch = round(self._small.size * 0.9)
        right = width - pad
        left = right - probe.textlength(label, font=self._small) - swatch - 4 * pad
        self._legend = (label, (left, pad, right, pad * 3 + swatch),
                        (left + pad, pad * 2, left + pad + swatch, pad * 2 + swatch),
                        (left + 3 * pad + swatch, pad * 2))

    @property
    def top(self) -> float:
        """The text box's top edge (px from the top of the 3D view)."""
        return float(self._box[1])

    def __getstate__(self) -> dict:  # fonts do not pickle (Pillow 13): reopen them
        return {k: v for k, v in self.__dict__.items() if k not in ("_font", "_small")}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._font, self._small = (ImageFont.truetype(self._font_file, s) for s in self._sizes)

    def _line(self, name: str, text: str) -> str:
        return f"{name:<{self._names}} = {text}"

    def _others(self, positions: list[float]) -> list[str]:
        return [self._line(name, f"{position:+8.3f} {unit}")
                for (name, unit), position in zip(self._joints, positions, strict=True)]

    def _lines(self, time: float, x1: float, y_m: float, u: float,
               positions: list[float]) -> list[str]:
        def value(v: float) -> str:
            text = f"{v:+8.4f} {self._unit}".rstrip()
            if self._unit == "rad":
                text += f" {math.degrees(v):+8.2f}\N{DEGREE SIGN}"
            return text

        line = self._line
        lines = [line("t", f"{time:8.2f} s"), line("x1", value(x1)), line("y_m", value(y_m)),
                 line("e", value(x1 - y_m)), line("u", f"{u:+8.3g} {self._control_unit}"),
                 *self._others(positions)]
        return [text.rstrip() for text in lines]

    def _table_lines(self, time: float, q: list[float], y_m: list[float], u: list[float],
                     positions: list[float]) -> list[str]:
        """t, a header, then per tracked joint: q, y_m, e = q - y_m (and in degrees for a
        hinge), u; then the other joints' positions."""
        w = self._names
        lines = [self._line("t", f"{time:8.2f} s"),
                 f"{'joint':<{w}} {'q':>8} {'y_m':>8} {'e = q - y_m':>12} {'(deg)':>8}  "
                 f"{'u':>8}"]
        for (name, unit, control), qj, rj, uj in zip(self._tracked, q, y_m, u, strict=True):
            e = qj - rj
            degrees = f"{math.degrees(e):+7.2f}\N{DEGREE SIGN}" if unit == "rad" else ""
            lines.append(f"{name:<{w}} {qj:+8.4f} {rj:+8.4f} {e:+8.4f} {unit:<3} "
                         f"{degrees:>8}  {uj:+8.3g} {control}")
        return [text.rstrip() for text in lines + self._others(positions)]

    def _error_span(self, line: str) -> tuple[int, int] | None:
        """The characters of ``line`` drawn in the error's colour: the whole line "e = ..."
        of one joint, the e columns of a table row."""
        if not self._tracked:
            return (0, len(line)) if line.startswith("e ") else None
        names = {name for name, _, _ in self._tracked}
        if line.split(" ", 1)[0] not in names:
            return None
        start = self._names + 1 + 2 * 9
        return start, start + 9 + 4 + 8

    def draw(self, frame: np.ndarray, time: float, x1: float | list[float],
             y_m: float | list[float], u: float | list[float],
             positions: list[float]) -> np.ndarray:
        image = Image.fromarray(frame)
        draw = ImageDraw.Draw(image, "RGBA")
        pad = self._pad
        draw.rounded_rectangle(self._box, radius=pad, fill=(0, 0, 0, 150))
        lines = (self._table_lines(time, x1, y_m, u, positions) if self._tracked
                 else self._lines(time, x1, y_m, u, positions))
        white, yellow = (255, 255, 255, 255), (255, 225, 110, 255)
        for i, line in enumerate(lines):
            x, y = (self._box[0] + pad, self._box[1] + pad + i * self._line_h)
            a, b = self._error_span(line) or (len(line), len(line))
            for text, color in ((line[:a], white), (line[a:b], yellow), (line[b:], white)):
                if text:
                    draw.text((x, y), text, font=self._font, fill=color)
                    x += draw.textlength(text, font=self._font)
        if self._ghost:
            label, box, swatch, position = self._legend
            draw.rounded_rectangle(box, radius=pad, fill=(0, 0, 0, 150))
            rgb = tuple(round(255 * c) for c in GHOST_RGBA[:3])
            draw.rectangle(swatch, fill=(*rgb, 255))
            draw.text(position, label, font=self._small, fill=(255, 255, 255, 255))
        return np.asarray(image)
