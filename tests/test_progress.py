"""Progress in a log: plain lines, throttled, silent for short work (fuzzyctl.core.progress)."""

from __future__ import annotations

import io

from fuzzyctl.core import progress
from fuzzyctl.core.progress import LogProgress


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_a_long_part_prints_a_line_per_tenth_at_most_every_15_s_and_a_last_line():
    clock, out = Clock(), io.StringIO()
    bar = LogProgress(total=100, desc="sweep", unit="run", stream=out, clock=clock)
    for _ in range(100):  # 100 runs of 1 s each: 100 s
        clock.now += 1.0
        bar.update()
    bar.close()
    lines = out.getvalue().splitlines()
    # a tenth is 10 s here: the 15 s rule makes it a line every 15 runs
    assert lines[0] == "sweep: 15 % (15/100 run), 15 s, ETA 85 s"
    assert lines[1] == "sweep: 30 % (30/100 run), 30 s, ETA 70 s"
    assert lines[-1] == "sweep: done, 100/100 run in 100 s"
    assert len(lines) == 7  # 15, 30, 45, 60, 75, 90 %, done


def test_short_work_prints_nothing_and_a_stop_says_so():
    clock, out = Clock(), io.StringIO()
    with LogProgress(total=10, desc="mujoco", unit="it", stream=out, clock=clock) as bar:
        clock.now = 1.0
        bar.update(10)
    assert out.getvalue() == ""
    bar = LogProgress(total=10, desc="render", unit="frame", stream=out, clock=clock)
    clock.now = 31.0
    bar.set_postfix_str("ex1")
    bar.update(3)
    bar.close()
    assert out.getvalue().splitlines() == [
        "render: 30 % (3/10 frame), 30 s, ETA 70 s [ex1]", "render: stopped, 3/10 frame in 30 s"]


def test_a_log_gets_lines_and_a_terminal_a_bar(monkeypatch):
    monkeypatch.setattr(progress.sys.stderr, "isatty", lambda: False, raising=False)
    assert isinstance(progress.progress_bar(total=3, desc="x"), LogProgress)
    monkeypatch.setattr(progress.sys.stderr, "isatty", lambda: True, raising=False)
    bar = progress.progress_bar(total=3, desc="x", keep=True)
    assert not isinstance(bar, LogProgress) and bar.leave
    bar.close()
    assert progress.progress_bar(total=3, desc="x", enabled=False).disable
