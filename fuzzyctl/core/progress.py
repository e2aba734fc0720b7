"""Progress of long work: a bar on a terminal, plain lines in a log.

On a terminal (stderr a TTY) a tqdm bar; a bar of a whole part (``keep=True``: the paper's
runs, a sweep, the physics table) stays as one finished line, the bars inside it vanish.
Otherwise (a log, CI, ``make reproduce > log``) plain lines on stderr: ``desc: 40 %
(4/10 run), 12 s, ETA 18 s``, at most one per :data:`LOG_STEP` of the total and one per
:data:`LOG_SECONDS`, and a last ``desc: done`` line; work shorter than
:data:`LOG_QUIET_SECONDS` prints nothing, so short inner loops stay silent.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from tqdm.auto import tqdm

#: In a log, a line at most every this share of the total ...
LOG_STEP = 0.1
#: ... and at most every this many seconds.
LOG_SECONDS = 15.0
#: Work that ends before this many seconds prints no line at all.
LOG_QUIET_SECONDS = 2.0


class LogProgress:
    """The tqdm calls fuzzyctl uses (update, set_postfix_str, close, a context manager),
    written as plain lines."""

    def __init__(self, *, total: int, desc: str, unit: str, stream: TextIO | None = None,
                 clock=time.monotonic) -> None:
        self.total, self.desc, self.unit = max(int(total), 0), desc, unit
        self.stream, self.clock = stream, clock
        self.n, self.postfix = 0, ""
        self.started = self.clock()
        self.last_line = self.started
        self.last_share = 0.0
        self.closed = False

    def _write(self, text: str) -> None:
        stream = self.stream if self.stream is not None else sys.stderr
        print(text, file=stream, flush=True)

    def _line(self, now: float) -> str:
        elapsed = now - self.started
        share = self.n / self.total if self.total else 1.0
        text = (f"{self.desc}: {100 * share:.0f} % ({self.n}/{self.total} {self.unit}), "
                f"{elapsed:.0f} s")
        if 0 < share < 1:
            text += f", ETA {elapsed * (1 - share) / share:.0f} s"
        return text + (f" [{self.postfix}]" if self.postfix else "")

    def update(self, n: int = 1) -> None:
        self.n += int(n)
        now = self.clock()
        share = self.n / self.total if self.total else 1.0
        if (now - self.started >= LOG_QUIET_SECONDS and share < 1
                and share - self.last_share >= LOG_STEP - 1e-12
                and now - self.last_line >= LOG_SECONDS):
            self._write(self._line(now))
            self.last_line, self.last_share = now, share

    def set_postfix_str(self, text: str = "", refresh: bool = True) -> None:
        self.postfix = str(text)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        now = self.clock()
        if now - self.started >= LOG_QUIET_SECONDS:
            done = "done" if self.n >= self.total else "stopped"
            self._write(f"{self.desc}: {done}, {self.n}/{self.total} {self.unit} in "
                        f"{now - self.started:.0f} s")

    def __enter__(self) -> LogProgress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_QUIET = {"on": False}


def set_quiet(on: bool = True) -> bool:
    """Silence every progress bar and line of this process (``fuzzyctl -q``), or not;
    returns the previous setting."""
    previous, _QUIET["on"] = _QUIET["on"], bool(on)
    return previous


def progress_bar(*, total: int, desc: str, enabled: bool = True, unit: str = "it",
                 keep: bool = False) -> tqdm | LogProgress:
    """A bar for ``total`` units of work: tqdm on a terminal (kept when done if ``keep``),
    plain lines otherwise (module docstring); nothing when not ``enabled`` or after
    :func:`set_quiet`."""
    enabled = enabled and not _QUIET["on"]
    if enabled and not sys.stderr.isatty():
        return LogProgress(total=total, desc=desc, unit=unit)
    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, leave=keep,
                dynamic_ncols=True)
