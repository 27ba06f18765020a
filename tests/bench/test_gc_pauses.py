"""The garbage-collection meter sees a full collection and names its generation."""

from __future__ import annotations

import gc

import pytest

from bench.gc_pauses import GcPauses

pytestmark = pytest.mark.offline  # no device server, no real-time loop: runs beside others


def test_a_full_collection_is_measured_and_reset_forgets_it() -> None:
    with GcPauses() as pauses:
        assert pauses.describe() == "no garbage collection"
        garbage = [[i] for i in range(200_000)]
        del garbage
        gc.collect(2)
        assert pauses.generation == 2
        assert 0.0 < pauses.longest_s < 5.0
        assert "generation 2" in pauses.describe()
        pauses.reset()
        assert pauses.describe() == "no garbage collection"
    assert pauses._callback not in gc.callbacks  # leaves no hook behind
