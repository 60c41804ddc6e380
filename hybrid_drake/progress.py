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
    Several runs reported as one: ``stage(offset, grand_total)``.  The
    percentage shown never falls (until ``start`` restarts it): work whose
    total grows as it goes reports through ``ForwardProgress``."""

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
        self._shown = 0.0               # the largest fraction reported since start
        self._tty = getattr(self.stream, "isatty", lambda: False)()

    def start(self, total: float) -> None:
        """Restarts the clock and reports 0 %."""
        self.start_time = self.clock()
        self._last_write = None
        self._shown = 0.0
        self(0.0, total)

    def __call__(self, done: float, total: float) -> None:
        if not self.enabled or total <= 0:
            return
        fraction = min(max(done / total, self._shown), 1.0)
        self._shown = fraction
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


class ForwardProgress:
    """Work whose total grows as it goes (a search that adds candidates),
    reported to ``report(done, total)`` (a ``Progress``, or any callable) as
    a fraction of 1 that never falls: each ``step`` takes its share of what
    is left of the bar, (1 − shown) / (steps left + 1), so ``extend`` shares
    the rest among more steps, forward; the last share is ``finish``'s, the
    one report of 1 (k of N steps announced at once: k / (N + 1))."""

    def __init__(self, report=None, steps: int = 0):
        self.report = report
        self.fraction = 0.0
        self.left = max(int(steps), 0)

    def extend(self, steps: int) -> None:
        """``steps`` more to do."""
        self.left += max(int(steps), 0)

    def step(self) -> None:
        """One step done (beyond the steps announced: the fraction holds)."""
        if self.left > 0:
            self.fraction += (1.0 - self.fraction) / (self.left + 1)
            self.left -= 1
        self._report()

    def finish(self) -> None:
        """All done: 1."""
        self.fraction, self.left = 1.0, 0
        self._report()

    def _report(self) -> None:
        if self.report is not None:
            self.report(self.fraction, 1.0)
