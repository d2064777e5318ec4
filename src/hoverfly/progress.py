"""One progress line for long runs: done / total, rate, elapsed and ETA, on stderr.

On a terminal the line rewrites itself; elsewhere (logs, CI) a line is printed every
``every_s`` seconds so the output stays readable.
"""

from __future__ import annotations

import math
import sys
import time


def _clock(s: float) -> str:
    if not math.isfinite(s):
        return "--:--"
    s = max(0.0, s)
    h, rem = divmod(round(s), 3600)
    m, sec = divmod(rem, 60)
    return f"{h:d}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class Progress:
    """``update(done, detail)`` as work proceeds, ``close()`` at the end (prints the final line).

    ``unit`` names what is counted ("scans", "s simulated"); ``total`` may be NaN when unknown.
    """

    def __init__(self, total: float, unit: str, quiet: bool = False, every_s: float = 2.0) -> None:
        self.total = float(total)
        self.unit = unit
        self.quiet = quiet
        self.every_s = every_s
        self.tty = sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self._last = -math.inf
        self._done = 0.0
        self._detail = ""
        self._closed = False

    def line(self) -> str:
        el = time.perf_counter() - self.t0
        rate = self._done / el if el > 0 else math.nan
        left = (self.total - self._done) / rate if rate and rate > 0 and math.isfinite(self.total) else math.nan
        pct = f"{100.0 * self._done / self.total:5.1f}%" if self.total > 0 and math.isfinite(self.total) else ""
        total = f" / {self.total:.0f}" if math.isfinite(self.total) else ""
        msg = f"  {self._done:.0f}{total} {self.unit} {pct}  elapsed {_clock(el)}  ETA {_clock(left)}"
        return msg + (f"  {self._detail}" if self._detail else "")

    def update(self, done: float, detail: str = "") -> None:
        self._done = float(done)
        self._detail = detail
        now = time.perf_counter()
        if self.quiet or now - self._last < (0.2 if self.tty else self.every_s):
            return
        self._last = now
        self._emit(final=False)

    def close(self, detail: str | None = None) -> None:
        if self._closed:
            return
        self._closed = True
        if detail is not None:
            self._detail = detail
        if not self.quiet:
            self._emit(final=True)

    def _emit(self, final: bool) -> None:
        msg = self.line()
        end = "\n" if (final or not self.tty) else ""
        print(("\r" + msg + "\x1b[K") if self.tty else msg, end=end, file=sys.stderr, flush=True)
