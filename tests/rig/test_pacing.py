import itertools
import time

import pytest

from formats.errors import AuscultError
from rig.pacing import RateLoop


def test_loop_keeps_rate_without_drift_despite_body_time() -> None:
    # The slots sleep() returns are the grid itself: checking them (and that no iteration wakes
    # before its slot) proves the no-drift rule without asserting how fast this machine is.
    loop = RateLoop(200.0, name="t")
    slots = []
    for _ in range(101):
        slots.append(loop.sleep())
        assert time.perf_counter_ns() >= slots[-1]  # never early
        time.sleep(0.002)  # body takes 40 % of the 5 ms period: the grid must absorb it
    steps = [(b - a) / loop.period_ns for a, b in itertools.pairwise(slots)]
    assert all(step == int(step) and step >= 1 for step in steps)  # on the grid, no drift
    stats = loop.stats()
    assert sum(steps) == 100 + stats.overruns  # a late wake skips whole slots, counted
    assert stats.iterations == 101


def test_overrun_skips_slots_instead_of_bursting() -> None:
    loop = RateLoop(100.0, name="t")
    first = loop.sleep()
    time.sleep(0.055)  # miss at least four 10 ms slots
    late = loop.sleep()
    skipped = loop.stats().overruns
    assert skipped >= 4
    assert late - first == (1 + skipped) * loop.period_ns
    following = loop.sleep()
    # The next iteration waits for its own slot on the grid, it does not fire at once (more
    # slots are skipped only if this process was descheduled in between).
    assert following - late == (1 + loop.stats().overruns - skipped) * loop.period_ns
    assert time.perf_counter_ns() >= following


def test_rejects_bad_rate() -> None:
    with pytest.raises(AuscultError, match="rate"):
        RateLoop(0.0, name="bad")
