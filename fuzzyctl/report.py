"""The HTML report of ``fuzzyctl reproduce``: ``results/index.html``.

One page with the run summary (what ran, how long, each verdict), then one section per
part of the reproduction in the summary's order: its figures (PNG, each linked to its SVG),
its tables (the markdown tables the studies write, as HTML tables), and for MuJoCo runs
the video (``<video>``), the response figure and the verdict. Every link is relative to
the report, so the results folder can be moved or copied as a whole. No script, no
network: a plain HTML file with its CSS inline.

:func:`write_report` takes the folder and the summary's sections (``reproduce_all``'s
``sections``: name -> {"path", "seconds", ...}); any section whose folder holds figures,
tables or videos is shown, so a new study appears without changes here.
"""

from __future__ import annotations

import datetime
import html
import os
import re
from collections.abc import Mapping
from pathlib import Path

from fuzzyctl.io import read_json, write_text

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


def _run_section(folder: Path, root: Path) -> list[str]:
    """A run folder: verdict and numbers, video, response figure, links to the data."""
    parts = []
    try:
        metrics = read_json(folder / "metrics.json")
    except Exception:  # noqa: BLE001  (an unreadable file: the report says so)
        metrics = {}
    if metrics:
        good = bool(metrics.get("success"))
        verdict = html.escape(str(metrics.get("summary", "")))
        from fuzzyctl.metrics import numbers_text  # (numpy: imported where used)

        numbers = numbers_text(metrics)
        parts.append(f'<p>verdict: <span class="{"good" if good else "bad"}">{verdict}</span>'
                     f"; {html.escape(numbers)}</p>")
        for warning in metrics.get("warnings") or ():
            parts.append(f"<p>warning: {html.escape(str(warning))}</p>")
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
    "seconds": ...}); ``summary`` is the summary's markdown (summary.md). Returns the path.
    """
    from fuzzyctl import __version__

    root = Path(out)
    body: list[str] = []
    nav: list[str] = []
    for index, (name, info) in enumerate(sections.items()):
        folder = Path(info.get("path", ""))
        if not folder.is_absolute() and not folder.exists():
            folder = root / folder
        if not folder.is_dir():
            continue
        anchor = f"part{index}"
        nav.append(f'<a href="#{anchor}">{html.escape(name)}</a>')
        is_run = (folder / "manifest.json").exists() and (folder / "metrics.json").exists()
        parts = _run_section(folder, root) if is_run else _study_section(folder, root)
        seconds = info.get("seconds")
        took = f" ({seconds:.0f} s)" if isinstance(seconds, int | float) else ""
        body.append(f'<h2 id="{anchor}">{html.escape(name)}{took}</h2>')
        body.append(f'<p>folder: <a href="{_rel(folder, root)}/">'
                    f"{html.escape(_rel(folder, root))}/</a></p>")
        body.extend(parts)
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    page = [
        "<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p>fuzzyctl {html.escape(__version__)}, written {stamp}. Every link is relative: "
        "the folder can be moved as a whole.</p>",
        "<nav>" + " ".join(nav) + "</nav>",
        '<h2 id="summary">Summary</h2>',
        # the summary's folders relative to the report, as every link is
        markdown_html(summary.replace(f"{root}{os.sep}", "")) if summary else "",
        *body, "</body></html>",
    ]
    return write_text(root / "index.html", "\n".join(page) + "\n")
