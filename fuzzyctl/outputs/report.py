"""The HTML report of ``fuzzyctl reproduce``: ``results/index.html``.

The page opens with the findings in words (:func:`findings_html`): which runs tracked,
which did not and why (each failed criterion with its time and detail, per joint of a
multi-joint run), which saturated or chattered, every warning, each linked to its section.
Only a run whose status is "tracked" (and ``success`` true) is shown green; a tracked run
with warnings is amber; any other status ("failed", "not judged", ...) is red. Then one
section per part of the reproduction, headed by what it is (a run: experiment, controller,
backend and verdict; a study: :data:`STUDY_TITLES`), its time in a small line below: its
figures (PNG, each linked to its SVG), its tables (the markdown tables the studies write,
as HTML tables), and for MuJoCo runs the video (``<video>``), the response figure and the
verdict per joint. The summary's timings close the page. Every link is relative to the
report, so the results folder can be moved or copied as a whole. No script, no network: a
plain HTML file with its CSS inline.

:func:`write_report` takes the folder and the summary's sections (``reproduce_all``'s
``sections``: name -> {"path", "seconds", ...}); any section whose folder holds figures,
tables or videos is shown, so a new study appears without changes here.
"""

from __future__ import annotations

import datetime
import html
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fuzzyctl.core.io import read_json, write_text

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px;
       padding: 0 1em; color: #222; line-height: 1.4; }
h1, h2, h3 { line-height: 1.2; }
h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: .25em .5em; text-align: left; vertical-align: top; }
th { background: #f2f2f2; }
figure { display: inline-block; margin: .5em; vertical-align: top; max-width: 100%; }
figure img, figure video { max-width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: .85em; color: #555; }
.bad { color: #b00020; font-weight: bold; }
.good { color: #1b7f3b; }
.warn { color: #9a5b00; font-weight: bold; }
.meta { font-size: .8em; color: #666; margin-top: -.6em; }
nav a { margin-right: 1em; }
code { background: #f4f4f4; padding: 0 .2em; }
"""


def _rel(path: Path, root: Path) -> str:
    """``path`` relative to ``root``, as a URL path (forward slashes, quoted)."""
    from urllib.parse import quote

    return quote(Path(os.path.relpath(path, root)).as_posix())


#: The TeX the tables' headers use, as plain characters (the report runs no script).
_TEX = {r"\int": "∫", r"\sum": "Σ", r"\,": " ", r"\ge": "≥", r"\|": "|", "$": ""}


def _inline(text: str) -> str:
    """Markdown inline text as HTML: escaped, with **bold**, `code` and simple TeX."""
    for tex, plain in _TEX.items():
        text = text.replace(tex, plain)
    text = html.escape(text, quote=False)
    text = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", text)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", text)


def _cells(line: str) -> list[str]:
    """The cells of a markdown table line (``\\|`` is a literal pipe)."""
    body = line.strip().strip("|")
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", body)]


def markdown_html(text: str, *, folder: Path | None = None, root: Path | None = None) -> str:
    """The markdown the studies write (headings, tables, bullet lists, paragraphs, images)
    as HTML; image paths relative to ``folder`` are rewritten relative to ``root``."""
    out: list[str] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("|"):
            block = []
            while i < len(lines) and lines[i].startswith("|"):
                block.append(lines[i])
                i += 1
            head, body = _cells(block[0]), [
                _cells(b) for b in block[1:] if not re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", b.strip())]
            out.append("<table><thead><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head)
                       + "</tr></thead><tbody>")
            for row in body:
                out.append("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>")
            out.append("</tbody></table>")
            continue
        heading = re.match(r"(#{1,6})\s+(.*)", line)
        image = re.fullmatch(r"!\[(.*?)\]\((.+?)\)", line.strip())
        if heading:
            level = min(len(heading.group(1)) + 2, 6)  # below the report's own h1/h2
            out.append(f"<h{level}>{_inline(heading.group(2))}</h{level}>")
        elif image and folder is not None and root is not None:
            out.append(_figure(folder / image.group(2), root, image.group(1)))
        elif re.match(r"\s*[*-]\s+", line):
            items = []
            while i < len(lines) and lines[i].strip():
                if re.match(r"\s*[*-]\s+", lines[i]):
                    items.append(re.sub(r"^\s*[*-]\s+", "", lines[i]))
                else:  # a continuation line of the item above
                    items[-1] += " " + lines[i].strip()
                i += 1
            out.append("<ul>" + "".join(f"<li>{_inline(t)}</li>" for t in items) + "</ul>")
            continue
        elif line.strip():
            out.append(f"<p>{_inline(line)}</p>")
        i += 1
    return "\n".join(out)


def _figure(png: Path, root: Path, caption: str = "") -> str:
    svg = png.with_suffix(".svg")
    img = f'<img src="{_rel(png, root)}" alt="{html.escape(caption or png.stem)}">'
    if svg.exists():
        img = f'<a href="{_rel(svg, root)}">{img}</a>'
    text = html.escape(caption or png.name) + (" (click for SVG)" if svg.exists() else "")
    return f"<figure>{img}<figcaption>{text}</figcaption></figure>"


def _video(mp4: Path, root: Path, caption: str) -> str:
    return (f'<figure><video controls muted preload="auto" width="640" '
            f'src="{_rel(mp4, root)}"></video><figcaption>{html.escape(caption)} '
            f'(<a href="{_rel(mp4, root)}">MP4</a>)</figcaption></figure>')


#: Titles of the parts ``fuzzyctl reproduce`` writes that are not single runs; any other
#: part is titled by its name.
STUDY_TITLES = {
    "paper": "The paper's examples (analytic): Figs. 3-8, the IAE table, IAFC's survival",
    "multi-joint baselines": "Multi-joint arms: AFBC against computed torque and PD",
    "physics variants": "The paper's controller on physics variants the paper never tried",
    "pushes": "The largest push each controller recovers from",
}


def run_status(metrics: Mapping[str, Any]) -> str:
    """The verdict's status ("tracked", "failed", "not judged", ...); metrics without one
    say "tracked" only when ``success`` is True."""
    status = metrics.get("status")
    if isinstance(status, str) and status:
        return status
    return "tracked" if metrics.get("success") is True else "failed"


def tracked(metrics: Mapping[str, Any]) -> bool:
    """True only for status "tracked" with ``success`` True: any other status is not good."""
    return run_status(metrics) == "tracked" and metrics.get("success") is True


def _scopes(metrics: Mapping[str, Any]) -> list[tuple[str, Mapping[str, Any]]]:
    """("joint 'name': ", its metrics) per joint of a multi-joint run, else ("", metrics)."""
    joints = metrics.get("joints")
    if isinstance(joints, Mapping) and joints:
        return [(f"joint {name!r}: ", m) for name, m in joints.items()
                if isinstance(m, Mapping)]
    return [("", metrics)]


def _failure_text(failure: Mapping[str, Any]) -> str:
    joint = f"joint {failure['joint']!r}: " if failure.get("joint") else ""
    t = failure.get("t")
    when = f" at t = {t:.3f} s" if isinstance(t, int | float) else ""
    detail = f": {failure['detail']}" if failure.get("detail") else ""
    return f"{joint}{failure.get('criterion', 'failed')}{when}{detail}"


def failure_lines(metrics: Mapping[str, Any]) -> list[str]:
    """Why a run did not track, one line per failed criterion ("<criterion> at t = ... s:
    <detail>", per joint of a multi-joint run); a scope not tracked without a failure
    listed gives its summary (e.g. "not judged: ..."). Empty for a tracked run."""
    lines = []
    for prefix, m in _scopes(metrics):
        own = [prefix + _failure_text(f) for f in m.get("failed") or ()
               if isinstance(f, Mapping)]
        if not own and not tracked(m):
            own = [prefix + str(m.get("summary") or run_status(m))]
        lines += own
    if not lines and not tracked(metrics):
        lines = [_failure_text(f) for f in metrics.get("failed") or ()
                 if isinstance(f, Mapping)] or [str(metrics.get("summary")
                                                    or run_status(metrics))]
    return lines


def actuation_lines(metrics: Mapping[str, Any]) -> list[str]:
    """Where the command saturated or chattered, per joint of a multi-joint run: its
    ``saturation_fraction`` above the verdict's SATURATION_WARNING, its ``chattering_hz``
    above CHATTER_WARNING_HZ."""
    from fuzzyctl.analysis.verdict import CHATTER_WARNING_HZ, SATURATION_WARNING

    lines = []
    for prefix, m in _scopes(metrics):
        sat, hz = m.get("saturation_fraction"), m.get("chattering_hz")
        found = []
        if isinstance(sat, int | float) and sat > SATURATION_WARNING:
            found.append(f"the command is at its limit {100 * sat:.1f} % of the time")
        if isinstance(hz, int | float) and hz > CHATTER_WARNING_HZ:
            found.append(f"u changes sign {hz:.3g} times per second")
        if found:
            lines.append(prefix + " and ".join(found))
    return lines


def _look(metrics: Mapping[str, Any]) -> str:
    """The CSS class of a run's status: good (tracked, nothing to warn about), warn
    (tracked with warnings: saturated, chattering, ...) or bad (any other status)."""
    if not tracked(metrics):
        return "bad"
    return "warn" if metrics.get("warnings") or actuation_lines(metrics) else "good"


def _badge(metrics: Mapping[str, Any], *, run: Mapping[str, Any] | None = None) -> str:
    """The status in its colour; a joint of a ``run`` that did not track well is never
    green (its tracked joints are shown plain)."""
    status, look = run_status(metrics), _look(metrics)
    word = status if look != "warn" else f"{status}, with warnings"
    if run is not None and look == "good" and _look(run) != "good":
        look = "plain"
    return f'<span class="{look}">{html.escape(word)}</span>'


@dataclass(frozen=True)
class _Part:
    """One part of the report: a section's folder, what it is, and a run's results."""

    name: str
    anchor: str
    folder: Path
    seconds: float | None
    metrics: dict | None = None  # a run's metrics.json (None: a study)
    manifest: dict = field(default_factory=dict)
    description: str = ""

    @property
    def title(self) -> str:
        if self.metrics is None:
            return STUDY_TITLES.get(self.name, self.name)
        m = self.manifest
        return (f"{m.get('experiment', self.folder.parent.name)}: "
                f"{m.get('controller', '?')} on {m.get('backend', '?')}")


def _read(path: Path) -> dict:
    try:
        data = read_json(path)
    except Exception:  # noqa: BLE001  (an unreadable file: the report says so)
        return {}
    return data if isinstance(data, dict) else {}


def _part(index: int, name: str, folder: Path, seconds: Any) -> _Part:
    seconds = float(seconds) if isinstance(seconds, int | float) else None
    anchor = f"part{index}"
    if not ((folder / "manifest.json").exists() and (folder / "metrics.json").exists()):
        return _Part(name, anchor, folder, seconds)
    description = _read(folder / "config.json").get("description", "")
    return _Part(name, anchor, folder, seconds, _read(folder / "metrics.json"),
                 _read(folder / "manifest.json"), str(description))


def _link(part: _Part) -> str:
    return f'<a href="#{part.anchor}">{html.escape(part.title)}</a>'


def findings_html(parts: Sequence[_Part]) -> str:
    """The report's opening, in words: which runs tracked, which did not and why (each
    failed criterion, per joint), which saturated or chattered, every warning; each run
    linked to its section."""
    runs = [p for p in parts if p.metrics is not None]
    if not runs:
        return "<p>No single runs in this report; the tables below hold the verdicts.</p>"
    counts: dict[str, int] = {}
    for p in runs:
        counts[run_status(p.metrics)] = counts.get(run_status(p.metrics), 0) + 1
    good = [p for p in runs if tracked(p.metrics)]
    bad = [p for p in runs if not tracked(p.metrics)]
    rough = [(p, actuation_lines(p.metrics)) for p in runs]
    rough = [(p, lines) for p, lines in rough if lines]
    warned = [(p, [str(w) for w in p.metrics.get("warnings") or ()]) for p in runs]
    warned = [(p, lines) for p, lines in warned if lines]
    out = [f"<p>{len(runs)} run{'s' * (len(runs) != 1)}: " + ", ".join(
        f"{n} {html.escape(status)}" for status, n in counts.items())
        + f"; {len(rough)} saturated or chattered.</p>"]

    def items(entries: Sequence[tuple[_Part, list[str]]]) -> str:
        return "<ul>" + "".join(
            f"<li>{_link(p)} ({_badge(p.metrics)})" + ("<ul>" + "".join(
                f"<li>{html.escape(line)}</li>" for line in lines) + "</ul>" if lines else "")
            + "</li>" for p, lines in entries) + "</ul>"

    out.append("<h3>Did not track</h3>")
    out.append(items([(p, failure_lines(p.metrics)) for p in bad]) if bad
               else "<p>None: every run tracked.</p>")
    out.append("<h3>Saturated or chattered</h3>")
    out.append(items(rough) if rough else "<p>None: no command sat at its limit more "
               "than half the time or switched sign faster than the warning threshold.</p>")
    if warned:
        out.append("<h3>Warnings</h3>")
        out.append(items(warned))
    out.append("<h3>Tracked</h3>")
    out.append("<p>" + (", ".join(f"{_link(p)} ({_badge(p.metrics)})" for p in good)
                        if good else "None.") + "</p>")
    studies = [p for p in parts if p.metrics is None]
    if studies:
        out.append("<p>Studies judging many runs, their verdicts in their tables: "
                   + ", ".join(_link(p) for p in studies) + ".</p>")
    return "\n".join(out)


def _joint_table(metrics: Mapping[str, Any]) -> str:
    """A multi-joint run's verdict per joint: status, IAE, max |u|, saturation, switching."""
    joints = metrics.get("joints")
    if not isinstance(joints, Mapping) or not joints:
        return ""

    def number(value: Any, scale: float = 1.0, unit: str = "") -> str:
        return f"{scale * value:.3g}{unit}" if isinstance(value, int | float) else "-"

    rows = "".join(
        f"<tr><td>{html.escape(str(name))}</td><td>{_badge(m, run=metrics)}</td>"
        f"<td>{html.escape(str(m.get('summary', '')))}</td><td>{number(m.get('iae'))}</td>"
        f"<td>{number(m.get('max_control'))}</td>"
        f"<td>{number(m.get('saturation_fraction'), 100, ' %')}</td>"
        f"<td>{number(m.get('chattering_hz'))}</td></tr>"
        for name, m in joints.items() if isinstance(m, Mapping))
    return ("<table><thead><tr><th>joint</th><th>status</th><th>verdict</th><th>IAE</th>"
            "<th>max |u|</th><th>at its limit</th><th>sign changes of u per s</th></tr>"
            f"</thead><tbody>{rows}</tbody></table>")


def _run_section(part: _Part, root: Path) -> list[str]:
    """A run folder: verdict in words (per joint), video, response figure, data links."""
    folder, metrics = part.folder, part.metrics or {}
    parts = []
    if part.description:
        parts.append(f"<p>{html.escape(part.description)}</p>")
    if metrics:
        from fuzzyctl.analysis.metrics import numbers_text  # (numpy: imported where used)

        verdict = html.escape(str(metrics.get("summary", run_status(metrics))))
        parts.append(f"<p>verdict: {_badge(metrics)}: {verdict}; "
                     f"{html.escape(numbers_text(metrics))}</p>")
        parts.append(_joint_table(metrics))
        why = failure_lines(metrics)
        if why:
            parts.append('<p class="bad">why it did not track:</p><ul>' + "".join(
                f"<li>{html.escape(line)}</li>" for line in why) + "</ul>")
        for warning in metrics.get("warnings") or ():
            parts.append(f'<p class="warn">warning: {html.escape(str(warning))}</p>')
    else:
        parts.append('<p class="bad">metrics.json is missing or unreadable</p>')
    if (folder / "video.mp4").exists():
        parts.append(_video(folder / "video.mp4", root, folder.name))
    for png in sorted(folder.glob("*.png")):
        parts.append(_figure(png, root, png.stem))
    data = [p for p in sorted(folder.iterdir()) if p.suffix in (".csv", ".parquet", ".npz",
                                                                ".json")]
    if data:
        parts.append("<p>data: " + ", ".join(
            f'<a href="{_rel(p, root)}">{html.escape(p.name)}</a>' for p in data) + "</p>")
    return parts


def _study_section(folder: Path, root: Path) -> list[str]:
    """A study folder: its markdown tables (with their notes), figures and videos."""
    parts = []
    shown: set[Path] = set()
    for md in sorted(folder.glob("*.md")):
        text = md.read_text(errors="replace")
        parts.append(markdown_html(text, folder=folder, root=root))
        shown |= {folder / m for m in re.findall(r"!\[.*?\]\((.+?)\)", text)}
    # the paper's figures first, then the rest by name
    for png in sorted(folder.glob("*.png"), key=lambda p: (not p.name.startswith("fig"), p.name)):
        if png not in shown:
            parts.append(_figure(png, root, png.stem))
    for mp4 in sorted(folder.rglob("*.mp4")):
        parts.append(_video(mp4, root, str(mp4.relative_to(folder))))
    data = sorted(p for p in folder.iterdir() if p.suffix in (".csv", ".parquet"))
    if data:
        parts.append("<p>data: " + ", ".join(
            f'<a href="{_rel(p, root)}">{html.escape(p.name)}</a>' for p in data) + "</p>")
    return parts


def write_report(out: str | os.PathLike, sections: Mapping[str, Mapping],
                 *, summary: str = "", title: str = "fuzzyctl reproduce") -> Path:
    """Write ``out/index.html`` for the parts in ``sections`` (name -> {"path": folder,
    "seconds": ...}); ``summary`` is the summary's markdown (summary.md). The page opens
    with :func:`findings_html`. Returns the path.
    """
    from fuzzyctl import __version__

    root = Path(out)
    parts: list[_Part] = []
    for index, (name, info) in enumerate(sections.items()):
        folder = Path(info.get("path", ""))
        if not folder.is_absolute() and not folder.exists():
            folder = root / folder
        if folder.is_dir():
            parts.append(_part(index, name, folder, info.get("seconds")))
    body: list[str] = []
    for part in parts:
        heading = html.escape(part.title)
        if part.metrics is not None:
            heading += f" — {_badge(part.metrics)}"
        took = f" · {part.seconds:.0f} s" if part.seconds is not None else ""
        body.append(f'<h2 id="{part.anchor}">{heading}</h2>')
        body.append(f'<p class="meta">{html.escape(part.name)}{took} · folder <a href="'
                    f'{_rel(part.folder, root)}/">{html.escape(_rel(part.folder, root))}/'
                    "</a></p>")
        body.extend(_run_section(part, root) if part.metrics is not None
                    else _study_section(part.folder, root))
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    page = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>fuzzyctl {html.escape(__version__)}, written {stamp}. Every link is relative: "
        "the folder can be moved as a whole.</p>",
        '<h2 id="findings">Findings</h2>', findings_html(parts),
        "<nav>" + " ".join(_link(p) for p in parts) + ' <a href="#summary">timings</a></nav>',
        *body,
        '<h2 id="summary">What ran, where, how long</h2>',
        # the summary's folders relative to the report, as every link is
        markdown_html(summary.replace(f"{root}{os.sep}", "")) if summary else "",
        "</body></html>",
    ]
    return write_text(root / "index.html", "\n".join(page) + "\n")
