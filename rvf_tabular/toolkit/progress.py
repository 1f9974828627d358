"""Progress of long work on stderr: ``[prog] i/n message (elapsed, ETA)``."""
from __future__ import annotations

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Progress lines on stderr (or through ``log``): ``[prog] i/n message (elapsed, ETA)``.

    ``step(message, weight)`` counts finished work; ``update(done, total)`` reports a count given by
    the work itself (e.g. Monte Carlo rollouts), at most every ``every`` seconds and always at the end.
    """

    def __init__(self, prog: str, total: int = 1, *, log=None, every: float = 0.0):
        self.prog, self.total, self.done, self.t0 = prog, max(1, int(total)), 0, time.perf_counter()
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.every, self._last = float(every), -float("inf")

    def step(self, message: str, weight: int = 1) -> None:
        """``weight`` more units done; one line with ``message``."""
        self.done += weight
        el = self.elapsed
        eta = el / self.done * (self.total - self.done)
        self.log(f"[{self.prog}] {self.done}/{self.total} {message} ({el:.1f}s elapsed, ETA {eta:.0f}s)")

    def update(self, done: int, total: int) -> None:
        """``done`` of ``total`` units of one piece of work (a callback for long loops)."""
        now = self.elapsed
        if done < total and now - self._last < self.every:
            return
        self._last = now
        eta = now * (total - done) / done if done else float("nan")
        self.log(f"{self.prog}: {done}/{total} ({100.0 * done / total:.0f}%), elapsed {now:.1f} s, ETA {eta:.1f} s")

    __call__ = update

    @property
    def elapsed(self) -> float:
        """Seconds since the start."""
        return time.perf_counter() - self.t0
