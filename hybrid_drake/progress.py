"""Progress on the terminal for long runs (stderr, so stdout stays clean)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Reports ``done/total`` for a named task: a rewritten line on a terminal
    (at most every ``tty_interval`` s), otherwise a line per tenth and at
    least every ``interval`` s, with the time taken and, once under way, an
    estimate of the time left.  Call ``start(total)`` when the work begins,
    so that a long run speaks from its first second, then
    ``progress(done, total)`` as it goes."""

    def __init__(self, label: str, stream=None, enabled: bool = True, interval: float = 10.0,
                 tty_interval: float = 0.2, clock=time.perf_counter):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.interval = interval
        self.tty_interval = tty_interval
        self.clock = clock
        self.start_time = clock()
        self._last_decile = -1
        self._last_write = None
        self._tty = getattr(self.stream, "isatty", lambda: False)()

    def start(self, total: float) -> None:
        """Restarts the clock and reports 0 %."""
        self.start_time = self.clock()
        self._last_decile = -1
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
            self._last_decile = int(fraction * 10)
            return True
        if self._tty:
            return now - self._last_write >= self.tty_interval
        decile = int(fraction * 10)
        if decile > self._last_decile or now - self._last_write >= self.interval:
            self._last_decile = decile
            return True
        return False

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
