"""The capture gate: which frames are a pose's capture, and the pose events it writes."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from machine_baseline import scaled
from virtual_rig import wait_until

from formats.events import EventKind
from recorder.capture import CaptureGate, CaptureRequest, FrameSeen
from recorder.errors import ScanError
from rig.l515.frames import FramePair


def _pair(n: int) -> FramePair:
    return FramePair(
        depth_mm=np.full((4, 4), n, dtype=np.uint16),
        color_bgr=np.zeros((4, 4, 3), dtype=np.uint8),
        depth_frame_number=n,
        color_frame_number=n,
        depth_timestamp_ms=0.0,
        color_timestamp_ms=0.0,
        timestamp_domain="global_time",
        receive_ns=0,
        receive_wall_ns=0,
    )


def _frame(n: int, *, view_lag_ns: int = 0) -> FrameSeen:
    stamp = 1_000_000_000 + n * 33_000_000
    return FrameSeen(
        stamp_ns=stamp, view_ns=stamp - view_lag_ns, log_ns=stamp + 40_000_000, pair=_pair(n)
    )


def _feed(gate: CaptureGate, frames: list[FrameSeen], kept: list[bool]) -> threading.Thread:
    def run() -> None:
        wait_until(
            lambda: gate._request is not None or gate._grab is not None,
            5.0,
            "capture() or grab() opened the gate",
        )
        kept.extend(gate.offer(f) for f in frames)

    thread = threading.Thread(target=run)
    thread.start()
    return thread


def test_capture_takes_the_first_frames_viewed_after_settling() -> None:
    events = []
    gate = CaptureGate(events.append)
    # Frames 0-9 show a view older than the settle time (a render still in progress), 10.. do.
    frames = [_frame(n, view_lag_ns=2_000_000_000 if n < 10 else 0) for n in range(20)]
    min_view = frames[10].stamp_ns - 1
    request = CaptureRequest(
        index=3, label="x=0mm h=300mm", detail={"a": 1}, count=4, min_view_ns=min_view
    )
    kept: list[bool] = []
    feeder = _feed(gate, frames, kept)
    result = gate.capture(request, timeout_s=5.0, abort=threading.Event(), now_ns=time.time_ns)
    feeder.join()
    assert result.complete
    assert result.frames == 4
    assert kept[:10] == [False] * 10
    assert kept[10:14] == [True] * 4
    assert not any(kept[14:])
    begin, end = events
    assert begin.kind == EventKind.SCAN_POSE_BEGIN
    assert (begin.index, begin.label, begin.detail) == (3, "x=0mm h=300mm", {"a": 1})
    assert begin.stamp_ns == frames[10].stamp_ns  # the reader's window starts at the first frame
    assert end.kind == EventKind.SCAN_POSE_END
    assert end.stamp_ns == frames[13].stamp_ns  # ... and ends at the last
    assert end.detail == {"frames": 4}


def test_capture_times_out_incomplete_with_an_end_event() -> None:
    events = []
    gate = CaptureGate(events.append)
    frames = [_frame(n) for n in range(2)]
    request = CaptureRequest(index=0, label="p", detail={}, count=5, min_view_ns=0)
    kept: list[bool] = []
    feeder = _feed(gate, frames, kept)
    timeout = scaled(0.5)  # the feeder offers both frames within it
    result = gate.capture(request, timeout_s=timeout, abort=threading.Event(), now_ns=time.time_ns)
    feeder.join()
    assert not result.complete
    assert result.frames == 2
    assert [e.kind for e in events] == [EventKind.SCAN_POSE_BEGIN, EventKind.SCAN_POSE_END]
    assert events[1].detail == {"frames": 2, "complete": False}
    assert gate.offer(_frame(5)) is False  # closed again


def test_abort_ends_a_capture_at_once() -> None:
    gate = CaptureGate(lambda e: None)
    abort = threading.Event()
    abort.set()
    started = time.monotonic()
    result = gate.capture(
        CaptureRequest(index=0, label="", detail={}, count=3, min_view_ns=0),
        timeout_s=30.0,
        abort=abort,
        now_ns=time.time_ns,
    )
    assert not result.complete
    assert time.monotonic() - started < scaled(1.0)  # at once, not after the 30 s


def test_grab_hands_over_fresh_frames_and_fails_clearly_without_them() -> None:
    gate = CaptureGate(lambda e: None)
    frames = [_frame(n) for n in range(6)]
    kept: list[bool] = []
    feeder = _feed(gate, frames, kept)
    got = gate.grab(3, min_view_ns=frames[2].stamp_ns, timeout_s=5.0, abort=threading.Event())
    feeder.join()
    assert [int(p.depth_mm[0, 0]) for p in got] == [2, 3, 4]
    with pytest.raises(ScanError, match="0 of 2 frames"):
        gate.grab(2, min_view_ns=0, timeout_s=0.3, abort=threading.Event())
