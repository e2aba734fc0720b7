"""The HTML report (results/index.html), opened in a real headless browser.

What this protects: every figure and video the report links loads in Chromium (images
decode: naturalWidth > 0; videos: metadata loaded, no media error, a frame size), its
tables render with their rows, and the links are relative: the report is built, its
folder MOVED, and only then opened. The results are a small fixture made here (a figure,
a markdown table, a 1 s video rendered from a made-up trajectory on the cart-pole model,
a run folder), not a full reproduce.

The browser is Debian's chromium with chromium-driver (.ci/run installs them), driven by
selenium with the flags a closed network needs (no background connections). Without them
the test is skipped, except under CI, where it fails.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest

from fuzzyctl.io import write_json, write_text
from fuzzyctl.report import markdown_html, write_report
from fuzzyctl.trajectory import Trajectory

CHROMIUM, CHROMEDRIVER = Path("/usr/bin/chromium"), Path("/usr/bin/chromedriver")
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--autoplay-policy=no-user-gesture-required")


def _browser_or_skip():
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("selenium")
    if missing:
        message = f"needs {', '.join(missing)} (apt-get install chromium chromium-driver)"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)


def _fixture_results(root: Path) -> dict[str, dict]:
    """A tiny results folder: a study (figure + SVG, table) and a MuJoCo run (video)."""
    from fuzzyctl.models import load_model
    from fuzzyctl.plots import new_figure, save_figure
    from fuzzyctl.render import render_video

    paper = root / "paper"
    paper.mkdir(parents=True)
    fig, axes = new_figure(1)
    axes[0, 0].plot([0, 1], [0, 1])
    save_figure(fig, paper / "fig4.png")
    write_text(paper / "iae_table.md", "# IAE\n\n| example | IAE |\n|---|---|\n"
               "| Ex. 1 | 0.182 |\n| Ex. 2 | 0.633 |\n\n* a note with `code`\n")
    run = root / "ex1_pendulum" / "20260101T000000Z-mujoco-afbc-seed0"
    run.mkdir(parents=True)
    t = np.arange(0, 1.0001, 0.01)
    x1 = 0.1 * np.sin(3 * t)
    traj = Trajectory(t=t, x=np.stack([x1, np.gradient(x1, t)], axis=1), y=x1, y_m=0 * t,
                      u=np.cos(t), z=np.zeros((len(t), 2)), adaptive=np.zeros((len(t), 1)))
    render_video(traj, load_model("cartpole"), joint="pole_hinge", path=run / "video.mp4",
                 fps=10, width=160, height=120, workers=1)
    fig, axes = new_figure(1)
    axes[0, 0].plot(t, x1)
    save_figure(fig, run / "response.png")
    write_json(run / "metrics.json", {"success": True, "summary": "tracked", "iae": 0.05,
                                      "iae_sum": 5.0, "max_control": 1.0})
    write_json(run / "manifest.json", {"experiment": "ex1_pendulum"})
    return {"paper": {"path": str(paper), "seconds": 1.0},
            "mujoco ex1_pendulum afbc": {"path": str(run), "seconds": 2.0}}


def test_markdown_tables_and_lists_become_html():
    out = markdown_html("# T\n\n| a | b \\| c |\n|---|---|\n| 1 | **2** |\n\n* x\n  y\n")
    assert "<h3>T</h3>" in out
    assert "<th>b | c</th>" in out and "<td><strong>2</strong></td>" in out
    assert "<li>x y</li>" in out


def test_report_links_are_relative_and_everything_loads_in_chromium(tmp_path):
    _browser_or_skip()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.support.ui import WebDriverWait

    built = tmp_path / "built"
    sections = _fixture_results(built)
    summary = "# fuzzyctl reproduce\n\n| part | seconds |\n|---|---|\n| paper | 1 |\n"
    index = write_report(built, sections, summary=summary)
    assert index == built / "index.html"
    text = index.read_text()
    assert str(tmp_path) not in text  # nothing absolute
    moved = tmp_path / "moved"
    shutil.move(built, moved)  # relative links survive a move

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for flag in FLAGS:
        options.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="fuzzyctl-chromium-")
    options.add_argument(f"--user-data-dir={profile}")
    driver = webdriver.Chrome(options=options, service=Service(str(CHROMEDRIVER)))
    try:
        driver.set_page_load_timeout(60)
        driver.get((moved / "index.html").as_uri())
        images = driver.execute_script(
            "return Array.from(document.images).map(i => [i.getAttribute('src'), "
            "i.complete, i.naturalWidth]);")
        assert len(images) == 2  # fig4 and the run's response
        for src, complete, width in images:
            assert complete and width > 0, f"image {src} did not load"
        WebDriverWait(driver, 30).until(lambda d: d.execute_script(
            "return Array.from(document.querySelectorAll('video')).every("
            "v => v.error !== null || v.readyState >= 1);"))
        videos = driver.execute_script(
            "return Array.from(document.querySelectorAll('video')).map(v => [v.getAttribute("
            "'src'), v.error && v.error.code, v.readyState, v.videoWidth, v.duration]);")
        assert len(videos) == 1
        for src, error, ready, width, duration in videos:
            assert error is None, f"video {src}: media error {error}"
            assert ready >= 1 and width == 160, (src, ready, width)
            assert duration == pytest.approx(1.1, abs=0.15)  # 11 frames at 10 fps
        tables = driver.execute_script(
            "return Array.from(document.querySelectorAll('table')).map(t => "
            "[t.rows.length, t.getBoundingClientRect().height]);")
        assert len(tables) == 2  # the summary and the IAE table
        assert all(rows >= 2 and height > 0 for rows, height in tables)
        links = driver.execute_script(
            "return Array.from(document.querySelectorAll('a[href]')).map(a => a.href);")
        files = [Path(unquote(urlparse(h).path)) for h in links if h.startswith("file:")]
        assert sum(f.suffix == ".svg" for f in files) == 2
        assert all(f.exists() and moved in f.parents for f in files), files
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)
