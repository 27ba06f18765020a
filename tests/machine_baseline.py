"""The machine baseline for tests that need real time: measured once per test session.

A test whose bound depends on how promptly this machine wakes a thread (a reaction time, a
deadline for a stream to resume) scales that bound by :func:`load_factor` instead of hard-coding
a slack that holds on a quiet machine only. The baseline is the benchmarks' own
(``rig.pacing.measure_pacing_baseline``: a bare 500 Hz loop in this process), so a test bound
and a benchmark figure are read against the same yardstick. Wall-clock *speed* is never asserted
here: that is the benchmarks' job (``auscult bench ...``).
"""

from __future__ import annotations

import functools

from rig.pacing import LoopStats, measure_pacing_baseline

QUIET_JITTER_P99_S = 0.001
"""The bare 500 Hz loop's p99 jitter on a quiet 2-core machine (0.1-0.6 ms measured on the
project's machine with nothing else running); bounds written for a quiet machine hold up to it."""

MEASURE_S = 1.0
"""500 periods: enough for a p99 of the loop's wake-up lateness."""


@functools.cache
def baseline() -> LoopStats:
    """The bare 500 Hz loop's figures, measured on first use and kept for the session."""
    return measure_pacing_baseline(MEASURE_S)


def load_factor() -> float:
    """How much later than on a quiet machine this machine wakes a thread (at least 1)."""
    return max(1.0, baseline().jitter_p99_s / QUIET_JITTER_P99_S)


def scaled(bound_s: float) -> float:
    """A timing bound written for a quiet machine, stretched by :func:`load_factor`."""
    return bound_s * load_factor()
