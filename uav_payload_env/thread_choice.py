"""Choosing numba's thread count for a repeated compiled call by timing it (`num_threads="adaptive"`).

Whether a parallel kernel gains from several threads depends on the work per call and on what else
the machine runs: on the idle 2-core development host the native vector env at N = 1024 stepped
1.9x as fast on two threads as on one, and with four other jobs running two threads were slower at
every size up to 32,768 (`vector_env.select_num_threads`). No fixed rule is right on both, so
`ThreadChooser` measures: it runs the count that has been fastest, and now and then a few calls
with the other count, and switches when the other was clearly faster (by `margin`). A probe that
loses doubles the interval to the next one (up to `max_interval` calls), so on a busy host the
cost of probing stays a few percent of the calls; a probe that wins resets it.

The results of the kernels do not depend on the thread count (each environment is computed by one
thread alone), so the choice changes speed only, never an episode.
"""

from __future__ import annotations

import time

import numba
import numpy as np

__all__ = ["FixedThreads", "ThreadChooser"]


class ThreadChooser:
    """Picks between 1 and `threads` numba threads by the measured seconds per call.

    Use it around every call of the kernel: ``n = chooser.next()``, run the call with n threads,
    ``chooser.record(n, seconds)``; or ``with chooser.timed(): ...`` which does both and restores
    the caller's thread count.

    Args:
        threads: the larger count (default: numba.config.NUMBA_NUM_THREADS); with 1 there is no choice.
        first_interval, max_interval: calls between probes of the other count (doubling from the
            first after each probe it loses).
        probe_calls: calls per probe; the first is not counted (it pays the threads' wake-up).
        margin: the other count must be at least this much faster (0.1: 10 %) to be chosen.
        window: the calls of the chosen count that its median is taken over.
        abort_factor, first_call_slack: a probe is lost at once when a call takes more than
            this many times the chosen count's median (the first call: first_call_slack times).
    """

    def __init__(
        self,
        threads: int | None = None,
        first_interval: int = 32,
        max_interval: int = 4096,
        probe_calls: int = 5,
        margin: float = 0.1,
        window: int = 15,
        abort_factor: float = 1.5,
        first_call_slack: float = 10.0,
    ) -> None:
        self.threads = int(numba.config.NUMBA_NUM_THREADS if threads is None else threads)
        if self.threads < 1:
            raise ValueError(f"threads must be >= 1, got {threads!r}")
        if probe_calls < 2:
            raise ValueError(f"probe_calls must be >= 2, got {probe_calls!r}")
        self.first_interval = int(first_interval)
        self.max_interval = int(max_interval)
        self.probe_calls = int(probe_calls)
        self.margin = float(margin)
        self.window = int(window)
        self.abort_factor = float(abort_factor)
        self.first_call_slack = float(first_call_slack)
        self.current = 1  # the count in use between probes
        self.switches = 0
        self.probes = 0
        self._interval = self.first_interval
        self._countdown = self.first_interval
        self._recent: list[float] = []  # seconds per call of `current`
        self._probe: list[float] = []  # seconds per call of the probe in progress
        self._timed: _TimedCall | None = None

    @property
    def other(self) -> int:
        return self.threads if self.current == 1 else 1

    def next(self) -> int:
        """The thread count for the next call."""
        if self.threads == 1 or self._countdown > 0:
            return self.current
        return self.other

    def record(self, threads: int, seconds: float) -> None:
        """Report the call just made with `threads` threads and its duration [s]."""
        if self.threads == 1:
            return
        if threads == self.current:
            self._recent.append(seconds)
            if len(self._recent) > self.window:
                del self._recent[0]
            self._countdown -= 1
            return
        self._probe.append(seconds)
        mine = float(np.median(self._recent)) if self._recent else np.inf
        # A probe far behind is given up at once: on a busy host a call on two threads can take
        # 100x one on one thread (12 ms against 0.1 ms at N = 16), so each probe call is costly.
        hopeless = seconds > (self.first_call_slack if len(self._probe) == 1 else self.abort_factor) * mine
        if not hopeless and len(self._probe) < self.probe_calls:
            return
        self.probes += 1
        probe = float(np.median(self._probe[1:])) if len(self._probe) > 1 else np.inf
        self._probe = []
        if not hopeless and probe < (1.0 - self.margin) * mine:
            self.current = threads
            self.switches += 1
            self._recent = [probe]
            self._interval = self.first_interval
        else:
            self._interval = min(2 * self._interval, self.max_interval)
        self._countdown = self._interval

    def timed(self) -> _TimedCall:
        """Context manager: set the chosen count, time the block, record it, restore the caller's
        (one object per chooser, reused: the blocks of one chooser do not nest)."""
        if self._timed is None:
            self._timed = _TimedCall(self)
        return self._timed


class _TimedCall:
    def __init__(self, chooser: ThreadChooser) -> None:
        self.chooser = chooser

    def __enter__(self) -> int:
        self.threads = self.chooser.next()
        self.caller = numba.get_num_threads()  # thread-local: restored for the caller's kernels
        if self.caller != self.threads:  # setting it takes a lock: only when it changes
            numba.set_num_threads(self.threads)
        self.start = time.perf_counter()
        return self.threads

    def __exit__(self, exc_type, exc, tb) -> None:
        seconds = time.perf_counter() - self.start
        if self.caller != self.threads:
            numba.set_num_threads(self.caller)
        if exc_type is None:
            self.chooser.record(self.threads, seconds)


class FixedThreads:
    """`ThreadChooser`'s interface for a fixed count (no timing)."""

    def __init__(self, threads: int) -> None:
        self.threads = self.current = int(threads)
        self.switches = self.probes = 0
        self._timed: _TimedCall | None = None

    def next(self) -> int:
        return self.current

    def record(self, threads: int, seconds: float) -> None:
        pass

    timed = ThreadChooser.timed
