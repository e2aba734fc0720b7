"""The HTML report (results/index.html), opened in a real headless browser.

What this protects: every figure and video the report links loads in Chromium (images
decode: naturalWidth > 0; videos: metadata loaded, no media error, a frame size), its
tables render with their rows, and the links are relative: the report is built, its
folder MOVED, and only then opened. The results are a small fixture made here (a figure,
a markdown table, a 1 s video rendered from a made-up trajectory on the cart-pole model,
a run folder), not a full reproduce.

The findings (no browser): the page opens with them; they name each run that did not
track, its failed criteria with time and detail (per joint), which runs saturated or
chattered, each linked to its section; only a run that tracked with nothing to warn about
is green (any other status, including one the report has never seen, is red); sections
are headed by what they are, their time in a small line.

The browser is Debian's chromium with chromium-driver (.ci/run installs them), driven by
selenium with the flags a closed network needs (no background connections). Without them
the test is skipped, except under CI, where it fails.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np
import pytest

from fuzzyctl.core.io import write_json, write_text
from fuzzyctl.outputs.report import markdown_html, write_report
from fuzzyctl.sim.trajectory import Trajectory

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
    from fuzzyctl.outputs.plots import new_figure, save_figure
    from fuzzyctl.outputs.render import render_video
    from fuzzyctl.plants.mujoco.models import load_model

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


# ------------------------------------------------------------- the findings, in words


def _run(root: Path, experiment: str, metrics: dict, *, description: str = "") -> Path:
    """A run folder with only what the report reads: manifest, metrics, config."""
    run = root / experiment / "20260101T000000Z-mujoco-afbc-seed0"
    run.mkdir(parents=True)
    write_json(run / "manifest.json", {"experiment": experiment, "controller": "afbc",
                                       "backend": "mujoco"})
    write_json(run / "metrics.json", metrics)
    write_json(run / "config.json", {"description": description})
    return run


def _joint(status: str, *, failed=(), saturation=0.0, hz=0.0) -> dict:
    return {"status": status, "success": status == "tracked", "failed": list(failed),
            "summary": status if not failed else f"failed: {failed[0]['criterion']}",
            "saturation_fraction": saturation, "chattering_hz": hz, "warnings": [],
            "iae": 0.1, "max_control": 1.0}


FAILED_ELBOW = {"criterion": "lost_tracking", "t": 6.25,
                "detail": "rms error after t = 5 s is 0.3, 40 % of the reference's swing"}


@pytest.fixture
def judged(tmp_path):
    """Five runs: tracked; tracked but chattering; a multi-joint run whose elbow failed
    and saturated; not judged; a status the report has never seen."""
    root = tmp_path / "results"
    clean = _run(root, "clean_arm", {"status": "tracked", "success": True,
                                     "summary": "tracked", "failed": [], "warnings": [],
                                     "iae": 0.01, "iae_sum": 1.0, "max_control": 2.0,
                                     "saturation_fraction": 0.0, "chattering_hz": 0.5},
                 description="a robot that tracks")
    noisy = _run(root, "noisy_arm", {"status": "tracked", "success": True,
                                     "summary": "tracked", "failed": [],
                                     "warnings": ["u changes sign 353 times per second"],
                                     "iae": 0.2, "iae_sum": 2.0, "max_control": 280.0,
                                     "saturation_fraction": None, "chattering_hz": 353.0})
    joints = {"shoulder": _joint("tracked"),
              "elbow": _joint("failed", failed=[FAILED_ELBOW], saturation=0.97, hz=292.0)}
    two = _run(root, "two_link_arm", {
        "status": "failed", "success": False, "joints": joints,
        "summary": "failed: joint 'elbow': lost_tracking at t = 6.250 s",
        "failed": [FAILED_ELBOW | {"joint": "elbow"}], "warnings": [],
        "iae": [0.1, 0.1], "iae_sum": 2.0, "max_control": [1.0, 1.0],
        "saturation_fraction": 0.97, "chattering_hz": 292.0})
    short = _run(root, "short_run", {"status": "not judged", "success": False, "failed": [],
                                     "summary": "not judged: 1 s is shorter than its "
                                     "transient (2.5 s)", "warnings": [], "iae": 0.0,
                                     "iae_sum": 0.0, "max_control": 0.0})
    odd = _run(root, "odd_run", {"status": "surprising", "success": True, "failed": [],
                                 "summary": "surprising", "warnings": [], "iae": 0.0,
                                 "iae_sum": 0.0, "max_control": 0.0})
    sections = {f"mujoco {p.parent.name} afbc": {"path": str(p), "seconds": 12.0 + i}
                for i, p in enumerate((clean, noisy, two, short, odd))}
    index = write_report(root, sections, summary="| part | seconds |\n|---|---|\n| x | 1 |\n")
    return index.read_text()


def _findings(page: str) -> str:
    return page[page.index('<h2 id="findings">'):page.index("<nav>")]


def _items(html_text: str, heading: str) -> str:
    """The HTML between ``<h3>heading</h3>`` and the next heading."""
    rest = html_text[html_text.index(f"<h3>{heading}</h3>") + len(heading) + 9:]
    return rest[:rest.index("<h3>")] if "<h3>" in rest else rest


def _section(page: str, anchor: str) -> str:
    start = page.index(f'<h2 id="{anchor}">')
    end = page.find("<h2 ", start + 1)
    return page[start:end]


def test_findings_open_the_report_and_say_which_runs_failed_and_why(judged):
    findings = _findings(judged)
    assert judged.index('<h2 id="findings">') < judged.index("<h2 id=\"part0\">")
    assert "5 runs: 2 tracked, 1 failed, 1 not judged, 1 surprising" in findings
    failed = _items(findings, "Did not track")
    # the multi-joint run: its failed joint, the criterion, when, and the verdict's detail
    assert "two_link_arm: afbc on mujoco" in failed
    assert ("joint &#x27;elbow&#x27;: lost_tracking at t = 6.250 s: rms error after t = 5 s "
            "is 0.3, 40 % of the reference&#x27;s swing") in failed
    assert "shoulder" not in failed  # the joint that tracked is not blamed
    assert "not judged: 1 s is shorter than its transient (2.5 s)" in failed
    assert "odd_run" in failed and "clean_arm" not in failed and "noisy_arm" not in failed
    rough = _items(findings, "Saturated or chattered")
    assert ("joint &#x27;elbow&#x27;: the command is at its limit 97.0 % of the time and u "
            "changes sign 292 times per second") in rough
    assert "u changes sign 353 times per second" in rough and "clean_arm" not in rough
    # every run named is a link to its own section, which is about that run
    for name in ("two_link_arm", "short_run", "noisy_arm", "clean_arm", "odd_run"):
        anchor = re.search(rf'<a href="#(part\d)">{name}: afbc on mujoco</a>', findings)
        assert anchor, name
        assert f"<h2 id=\"{anchor.group(1)}\">{name}: afbc on mujoco" in judged


def test_only_a_run_that_tracked_cleanly_looks_good(judged):
    findings = _findings(judged)
    for name, look in (("clean_arm", "good"), ("noisy_arm", "warn"), ("two_link_arm", "bad"),
                       ("short_run", "bad"), ("odd_run", "bad")):
        badges = re.findall(rf'{name}: afbc on mujoco</a> \(<span class="(\w+)">', findings)
        assert badges and set(badges) == {look}, (name, badges)
        anchor = re.search(rf'<a href="#(part\d)">{name}', findings).group(1)
        section = _section(judged, anchor)
        assert ('class="good"' in section) == (look == "good"), name
    # in the failed multi-joint run's table: the failed joint red, the other one plain
    table = _section(judged, "part2")
    assert re.search(r'<td>elbow</td><td><span class="bad">failed</span>', table)
    assert re.search(r'<td>shoulder</td><td><span class="plain">tracked</span>', table)


def test_sections_are_headed_by_what_they_are_and_timed_in_a_small_line(judged):
    headings = re.findall(r"<h2[^>]*>(.*?)</h2>", judged)
    assert headings[0] == "Findings"
    assert not any(re.search(r"\(\d+ s\)|\d+ s\b", h) for h in headings), headings
    clean = _section(judged, "part0")
    assert clean.startswith('<h2 id="part0">clean_arm: afbc on mujoco — ')
    assert '<p class="meta">mujoco clean_arm afbc · 12 s · folder' in clean
    assert "<p>a robot that tracks</p>" in clean  # the spec's description
