"""The longest pause Python's garbage collector took: a suspect when a replay stalls.

The safety benchmark runs hundreds of replays in one long-lived process, and one run in 31
stalled for 0.46-0.8 s during the approach (a sensor reported stale, or the controller's
watchdog expired) with exact regularity, which fits a full collection of a growing heap better
than the machine's load. The meter records every collection's duration through ``gc.callbacks``
so a run's note can say whether a collection was the stall.
"""

from __future__ import annotations

import gc
import time
from typing import Any, Self


class GcPauses:
    """Records the longest garbage collection (and its generation) since :meth:`reset`."""

    def __init__(self) -> None:
        self.longest_s = 0.0
        self.generation = -1
        self._start_ns = 0

    def __enter__(self) -> Self:
        gc.callbacks.append(self._callback)
        return self

    def __exit__(self, *exc: object) -> None:
        gc.callbacks.remove(self._callback)

    def reset(self) -> None:
        """Start a new window."""
        self.longest_s = 0.0
        self.generation = -1

    def describe(self) -> str:
        """``"longest garbage collection 0.62 s (generation 2)"``, or that there was none."""
        if self.generation < 0:
            return "no garbage collection"
        return f"longest garbage collection {self.longest_s:.3f} s (generation {self.generation})"

    def _callback(self, phase: str, info: dict[str, Any]) -> None:
        now = time.perf_counter_ns()
        if phase == "start":
            self._start_ns = now
            return
        seconds = (now - self._start_ns) / 1e9
        if seconds >= self.longest_s:
            self.longest_s = seconds
            self.generation = int(info.get("generation", -1))
