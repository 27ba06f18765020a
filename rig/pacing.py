"""The one pacing helper for fixed-rate loops (recorder streams, spring loop, monitors, sim tick).

Periods are scheduled on an absolute grid (no drift from the loop body's duration) and measured,
so every loop can report its achieved rate and jitter. A loop that falls more than one period
behind skips the missed slots (counted as overruns) instead of bursting to catch up: a control
loop must never run several iterations back to back on stale sensor data.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from formats.errors import AuscultError


@dataclass(frozen=True, kw_only=True)
class LoopStats:
    """Measured timing of a paced loop since it started (or since ``reset_stats``)."""

    name: str
    target_hz: float
    iterations: int
    rate_hz: float
    """Iterations per second of wall time."""
    period_median_s: float
    period_p99_s: float
    jitter_p99_s: float
    """99th percentile of |period - target period|."""
    period_max_s: float
    overruns: int
    """Slots skipped because an iteration took longer than one period."""


class RateLoop:
    """Paces a loop at ``rate_hz``: call :meth:`sleep` once per iteration.

    Examples
    --------
    >>> loop = RateLoop(200.0, name="spring")
    >>> for _ in range(3):
    ...     loop.sleep()

    """

    def __init__(self, rate_hz: float, *, name: str, keep_periods: int = 100_000) -> None:
        if not (0.0 < rate_hz <= 20_000.0):
            raise AuscultError(f"loop {name!r}: rate {rate_hz} Hz outside (0, 20000]")
        self.name = name
        self.rate_hz = rate_hz
        self.period_ns = round(1e9 / rate_hz)
        self._keep = keep_periods
        self._next_ns: int | None = None
        self.reset_stats()

    def reset_stats(self) -> None:
        """Forget the measured periods (e.g. after a warm-up)."""
        self._periods_ns: list[int] = []
        self._last_ns: int | None = None
        self._start_ns: int | None = None
        self._iterations = 0
        self._overruns = 0

    def sleep(self) -> int:
        """Wait for the next slot on the grid; return the slot's time (``perf_counter_ns``)."""
        now = time.perf_counter_ns()
        if self._next_ns is None:
            self._next_ns = now
        else:
            self._next_ns += self.period_ns
            if now - self._next_ns > self.period_ns:
                missed = (now - self._next_ns) // self.period_ns
                self._overruns += int(missed)
                self._next_ns += int(missed) * self.period_ns
            remaining = self._next_ns - now
            if remaining > 0:
                time.sleep(remaining / 1e9)
        woke = time.perf_counter_ns()
        if self._last_ns is not None:
            self._periods_ns.append(woke - self._last_ns)
            if len(self._periods_ns) > self._keep:
                del self._periods_ns[: self._keep // 2]
        else:
            self._start_ns = woke
        self._last_ns = woke
        self._iterations += 1
        return self._next_ns

    def stats(self) -> LoopStats:
        """Achieved rate, median and p99 period, p99 jitter and overruns so far."""
        periods = np.asarray(self._periods_ns, dtype=np.float64) / 1e9
        elapsed = (
            (self._last_ns - self._start_ns) / 1e9
            if self._last_ns is not None and self._start_ns is not None
            else 0.0
        )
        target = 1.0 / self.rate_hz
        if periods.size == 0:
            return LoopStats(
                name=self.name,
                target_hz=self.rate_hz,
                iterations=self._iterations,
                rate_hz=0.0,
                period_median_s=0.0,
                period_p99_s=0.0,
                jitter_p99_s=0.0,
                period_max_s=0.0,
                overruns=self._overruns,
            )
        return LoopStats(
            name=self.name,
            target_hz=self.rate_hz,
            iterations=self._iterations,
            rate_hz=(self._iterations - 1) / elapsed if elapsed > 0 else 0.0,
            period_median_s=float(np.median(periods)),
            period_p99_s=float(np.percentile(periods, 99)),
            jitter_p99_s=float(np.percentile(np.abs(periods - target), 99)),
            period_max_s=float(periods.max()),
            overruns=self._overruns,
        )


def measure_pacing_baseline(duration_s: float) -> LoopStats:
    """A bare 500 Hz :class:`RateLoop` in this process: what the machine allows right now.

    On a loaded (or virtual) machine even an empty loop wakes late. The benchmarks print it next
    to their figures (figures near it point at the machine, not the code), and the tests scale
    their timing bounds by it (``tests/machine_baseline.py``).
    """
    loop = RateLoop(500.0, name="baseline")
    end = time.perf_counter() + duration_s
    while time.perf_counter() < end:
        loop.sleep()
    return loop.stats()
