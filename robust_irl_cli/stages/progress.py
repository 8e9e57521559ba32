"""Progress of a long loop on stderr: done, total, rate and time left.

On a terminal, one line rewritten in place (``\\r``); otherwise (a pipe, a file, a CI log)
a full line at most every ``interval`` seconds (5, or ``$RIRL_PROGRESS_INTERVAL``), and a
closing line when anything was printed. Nothing is printed when ``quiet``. Only the CLI and
the stages use it; the math layers never print.

    with Progress("attack", "runs", total=20) as progress:
        for r in range(20):
            ...
            progress.update(r + 1)
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from typing import TextIO

INTERVAL = 5.0  # seconds between lines when stderr is not a terminal
ENV_VAR = "RIRL_PROGRESS_INTERVAL"  # overrides INTERVAL (seconds; 0: a line per update)


def default_interval() -> float:
    """``$RIRL_PROGRESS_INTERVAL`` if it is a number >= 0, else ``INTERVAL``."""
    try:
        value = float(os.environ.get(ENV_VAR, ""))
    except ValueError:
        return INTERVAL
    return value if math.isfinite(value) and value >= 0 else INTERVAL


def duration(seconds: float) -> str:
    """``9`` -> ``9s``; ``75`` -> ``1m15s``; ``3700`` -> ``1h01m``; ``90000`` -> ``1d01h``."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    if s < 86400:
        return f"{s // 3600}h{(s % 3600) // 60:02d}m"
    return f"{s // 86400}d{(s % 86400) // 3600:02d}h"


class Progress:
    """A progress reporter for ``total`` units of work called ``unit`` (``total`` may be None:
    then no rate-based time left is given).

    Args:
        prefix: the command's name, the line's first word (``attack: 3/20 runs ...``).
        unit: what is counted (plural).
        total: how many units there are, or None when unknown.
        stream: where to write (default ``sys.stderr``).
        interval: seconds between lines when ``stream`` is not a terminal (default:
            ``$RIRL_PROGRESS_INTERVAL``, else 5).
        clock: the time source (``time.monotonic``; tests pass a fake).
        tty: whether ``stream`` is a terminal (default: ask it).
        quiet: print nothing.
    """

    def __init__(self, prefix: str, unit: str, total: int | None, *, stream: TextIO | None = None,
                 interval: float | None = None, clock: Callable[[], float] = time.monotonic,
                 tty: bool | None = None, quiet: bool = False):
        self.prefix, self.unit, self.total = prefix, unit, total
        self.stream = stream if stream is not None else sys.stderr
        self.interval = default_interval() if interval is None else interval
        self.clock, self.quiet = clock, quiet
        self.tty = _isatty(self.stream) if tty is None else tty
        self.start = self.clock()
        self.last_line = self.start
        self.done = 0
        self.detail = ""
        self.printed = False
        self._width = 0
        self._last: tuple | None = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def line(self) -> str:
        """The current state as one line (no newline)."""
        elapsed = self.clock() - self.start
        count = f"{self.done}/{self.total}" if self.total is not None else f"{self.done}"
        parts = [f"{self.prefix}: {count} {self.unit}"]
        if self.done and elapsed > 0 and (self.total is None or self.done < self.total):
            rate = self.done / elapsed
            parts.append(f"{rate:.3g}/s" if rate >= 1 else f"{1 / rate:.3g} s each")
            if self.total is not None:
                parts.append(f"about {duration((self.total - self.done) / rate)} left")
        parts.append(f"{duration(elapsed)} elapsed")
        text = ", ".join(parts)
        return f"{text} ({self.detail})" if self.detail else text

    def update(self, done: int | None = None, detail: str | None = None) -> None:
        """Record progress (``done`` units finished, optional free text) and print it if due."""
        if done is not None:
            self.done = int(done)
        if detail is not None:
            self.detail = detail
        if self.quiet:
            return
        now = self.clock()
        if self.tty:
            self._rewrite(self.line())
        elif now - self.last_line >= self.interval:
            self._print(self.line())
            self.last_line = now

    def close(self) -> None:
        """End the report: clear the terminal line, or print the closing line if any was
        printed (so a log shows how the run ended)."""
        if self.quiet:
            return
        if self.tty and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self.stream.flush()
        elif not self.tty and self.printed and (self.done, self.detail) != self._last:
            self._print(self.line())

    def _print(self, text: str) -> None:
        self.stream.write(text + "\n")
        self.stream.flush()
        self.printed = True
        self._last = (self.done, self.detail)

    def _rewrite(self, text: str) -> None:
        import shutil

        text = text[: max(20, shutil.get_terminal_size().columns - 1)]  # never wrap
        pad = max(0, self._width - len(text))
        self.stream.write("\r" + text + " " * pad)
        self.stream.flush()
        self._width = len(text)


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def em_reporter(progress: Progress) -> Callable[[str, object], None]:
    """A ``learn`` stage ``progress(method, FitProgress)`` callback driving ``progress``
    (counted in methods; the detail is the current method's restart, iteration and
    log-likelihood)."""
    seen: list[str] = []

    def update(method: str, p) -> None:
        if method not in seen:
            seen.append(method)
        progress.update(len(seen) - 1, f"{method}: restart {p.restart}, iteration {p.iteration}, "
                                       f"log-likelihood {p.log_likelihood:.6g}")

    return update
