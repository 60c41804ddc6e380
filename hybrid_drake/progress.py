"""Progress on the terminal for long runs (stderr, so stdout stays clean)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Reports ``done/total`` for a named task: one line rewritten in place on
    a terminal (at most every ``tty_interval`` s), otherwise (a log, a pipe)
    sparse lines: the first, then one every ``interval`` s, and the last;
    each with the time taken and, once under way, an estimate of the time
    left.  Call ``start(total)`` when the work begins, so that a long run
    speaks from its first second, then ``progress(done, total)`` as it goes.
    Several runs reported as one: ``stage(offset, grand_total)``."""

    def __init__(self, label: str, stream=None, enabled: bool = True, interval: float = 10.0,
                 tty_interval: float = 0.2, clock=time.perf_counter):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.interval = interval
        self.tty_interval = tty_interval
        self.clock = clock
        self.start_time = clock()
        self._last_write = None
        self._tty = getattr(self.stream, "isatty", lambda: False)()

    def start(self, total: float) -> None:
        """Restarts the clock and reports 0 %."""
        self.start_time = self.clock()
        self._last_write = None
        self(0.0, total)

    def __call__(self, done: float, total: float) -> None:
        if not self.enabled or total <= 0:
            return
        fraction = min(max(done / total, 0.0), 1.0)
        now = self.clock()
        if self._due(fraction, now):
            self._write(self._text(fraction, now - self.start_time), final=fraction >= 1.0)
            self._last_write = now

    def _due(self, fraction: float, now: float) -> bool:
        """Whether to report now: the first and the last call always."""
        if self._last_write is None or fraction >= 1.0:
            return True
        if self._tty:
            return now - self._last_write >= self.tty_interval
        return now - self._last_write >= self.interval

    def stage(self, offset: float, grand_total: float) -> "Stage":
        """A progress for one of several runs reported as this one: its
        ``done/total`` counts as ``offset + done`` of ``grand_total``, and its
        ``start`` does not restart the clock."""
        return Stage(self, offset, grand_total)

    def _text(self, fraction: float, elapsed: float) -> str:
        text = f"{self.label}: {fraction:4.0%} ({elapsed:.1f} s"
        if 0.01 <= fraction < 1.0 and elapsed >= 1.0:
            text += f", about {elapsed * (1.0 - fraction) / fraction:.0f} s left"
        return text + ")"

    def _write(self, text: str, final: bool) -> None:
        if self._tty:
            self.stream.write("\r\033[K" + text + ("\n" if final else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


class Stage:
    """One run's share of a ``Progress`` (``Progress.stage``)."""

    def __init__(self, parent: Progress, offset: float, grand_total: float):
        self.parent, self.offset, self.grand_total = parent, offset, grand_total

    def start(self, total: float) -> None:
        self(0.0, total)

    def __call__(self, done: float, total: float) -> None:
        self.parent(self.offset + min(done, total), self.grand_total)
