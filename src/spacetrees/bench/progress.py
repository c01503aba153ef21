"""Progress of a bench run: a tqdm bar on a terminal, plain time-stamped lines on stderr otherwise (logs, CI)."""

from __future__ import annotations

import sys
import time


class Progress:
    """A tqdm bar on a terminal; plain time-stamped lines on stderr otherwise (logs, CI).

    Parameters
    ----------
    enabled : bool
        False shows nothing.
    total : int
        Steps expected (grown with :meth:`add`).
    """

    def __init__(self, enabled, total):
        self.bar = None
        self.lines = enabled and not sys.stderr.isatty()
        self.t0 = time.perf_counter()
        if enabled and not self.lines:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, file=sys.stderr, unit="step", dynamic_ncols=True)
            except ImportError:  # pragma: no cover
                self.lines = True

    def _line(self, text):
        if self.lines and text:
            print(f"[{time.perf_counter() - self.t0:7.1f} s] {text}", file=sys.stderr, flush=True)

    def step(self, text=None, n=1):
        """``n`` steps done, the last described by ``text``."""
        self._line(text)
        if self.bar is not None:
            if text:
                self.bar.set_description(text)
            self.bar.update(n)

    def say(self, text):
        """What is being done now."""
        self._line(text)
        if self.bar is not None:
            self.bar.set_description(text)

    def add(self, n):
        """``n`` more steps expected."""
        if self.bar is not None:
            self.bar.total += n
            self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()
