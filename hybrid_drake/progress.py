"""Progress on the terminal for long runs (stderr, so stdout stays clean)."""

from __future__ import annotations

import sys
import time


class Progress:
    """Reports ``done/total`` for a named task: a rewritten line on a terminal,
    a line per tenth otherwise.  Call it as ``progress(done, total)``."""

    def __init__(self, label: str, stream=None, enabled: bool = True):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.start = time.perf_counter()
        self._last_decile = -1
        self._tty = getattr(self.stream, "isatty", lambda: False)()

    def __call__(self, done: float, total: float) -> None:
        if not self.enabled or total <= 0:
            return
        fraction = min(max(done / total, 0.0), 1.0)
        elapsed = time.perf_counter() - self.start
        text = f"{self.label}: {fraction:4.0%} ({elapsed:.1f} s)"
        if self._tty:
            self.stream.write("\r" + text + ("\n" if fraction >= 1.0 else ""))
            self.stream.flush()
        else:
            decile = int(fraction * 10)
            if decile > self._last_decile:
                self._last_decile = decile
                self.stream.write(text + "\n")
                self.stream.flush()
