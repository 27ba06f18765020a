"""The running threads of one recording, the external abort watcher, and the figures they leave.

Split from :mod:`recorder.session`, which starts and stops them: a :class:`Pipeline` is what
``_start_pipeline`` returns, and :func:`pipeline_figures` is what the session record keeps of
the recorder's own costs.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from formats.version import software_version

if TYPE_CHECKING:
    from recorder.acquisition import CameraReader, PolledStream, RobotPoller
    from recorder.capture import CaptureGate
    from recorder.encoding import EncoderPool
    from recorder.frames import FrameSink
    from recorder.preflight import PreflightReport
    from recorder.rtde_stream import RtdeStream
    from recorder.writer_loop import WriterLoop


@dataclass(frozen=True, kw_only=True)
class Pipeline:
    """The running threads of one recording."""

    writer_loop: WriterLoop
    encoder: EncoderPool
    gate: CaptureGate
    sink: FrameSink
    producers: list[threading.Thread]
    poller: RobotPoller | RtdeStream
    spring: PolledStream[Any]
    servo: PolledStream[Any]
    camera: CameraReader


class AbortWatcher:
    """Turns an external abort event into a stop request (no thread when there is none)."""

    def __init__(self, abort: threading.Event | None, loop: WriterLoop) -> None:
        self._abort = abort
        self._loop = loop
        self._done = threading.Event()
        self._thread = (
            threading.Thread(target=self._run, name="rec-abort", daemon=True) if abort else None
        )

    def start(self) -> None:
        """Start watching (nothing to do without an abort event)."""
        if self._thread is not None:
            self._thread.start()

    def _run(self) -> None:
        assert self._abort is not None
        while not self._done.is_set():
            if self._abort.wait(0.1):
                self._loop.request_stop("aborted")
                return

    def close(self) -> None:
        """Stop watching."""
        self._done.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)


def pipeline_drops(p: Pipeline) -> dict[str, int]:
    """Samples lost per stream (queue drops and device misses), for the session record."""
    counters = p.writer_loop.inputs.counters
    return {name: c.dropped + c.device_missed for name, c in counters.items()}


def pipeline_figures(
    p: Pipeline, *, cpu_s: float, wall_s: float, report: PreflightReport
) -> dict[str, str]:
    """The recorder's own figures (CPU, encoder, flushes, clocks, queues) for the session record."""
    loop = p.writer_loop
    counters = loop.inputs.counters
    figures: dict[str, str] = {
        "recorder": f"auscult {software_version()}",
        "wall_s": f"{wall_s:.3f}",
        "cpu_s": f"{cpu_s:.3f}",
        "cpu_cores": f"{cpu_s / wall_s:.3f}" if wall_s > 0 else "",
        "frames_encoded": str(p.encoder.encoded),
        "frames_not_kept": str(p.sink.skipped),
        "flushes": str(loop.flushes),
        "estimated_bytes": str(report.estimated_bytes),
    }
    times = list(p.encoder.encode_times_s)
    if times:
        figures["encode_ms_median"] = f"{1000 * float(np.median(times)):.2f}"
    if loop.flush_s:
        figures["flush_ms_max"] = f"{1000 * max(loop.flush_s):.2f}"
    for name, c in counters.items():
        figures[f"{name}.received"] = str(c.received)
        figures[f"{name}.queue_dropped"] = str(c.dropped)
        figures[f"{name}.device_missed"] = str(c.device_missed)
    for q in (p.poller.queue, p.spring.queue, p.servo.queue):
        figures[f"{q.counter.name}.queue_high_water"] = str(q.high_water)
    for mapper in (loop.rtde_clock, loop.netft_clock):
        st = mapper.stats()
        figures[f"clock.{st.name}.offset_ns"] = str(st.offset_ns)
        figures[f"clock.{st.name}.drift_ppm"] = (
            "" if st.drift_ppm is None else f"{st.drift_ppm:.3f}"
        )
        figures[f"clock.{st.name}.latency_median_ns"] = str(st.latency_median_ns)
    figures["netft.ft_sequence_step"] = str(loop.netft_sequence.step)
    figures["netft.stamps_carried"] = str(loop.netft_sequence.carried)
    figures["robot.reconnects"] = str(p.poller.reconnects)
    figures["robot.stream"] = type(p.poller).__name__
    for name, stream in (("spring", p.spring), ("servo", p.servo)):
        s = stream.stats()
        figures[f"{name}.read_errors"] = str(stream.errors)
        figures[f"{name}.rate_hz"] = f"{s.rate_hz:.2f}"
        figures[f"{name}.overruns"] = str(s.overruns)
    figures["camera.read_errors"] = str(p.camera.errors)
    return figures
