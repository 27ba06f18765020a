"""The one writer thread: drains every queue onto the session clock into the file.

Every few milliseconds it takes whatever the acquisition threads queued (RTDE packages, spring
and servo reads), what the Net F/T and stethoscope drivers queued, the encoded frame pairs
(restored to camera order) and the events, maps device times onto the session clock and writes
the messages. Once per ``health_interval_s`` it writes ``/auscult/health`` (one message per
stream), checks each stream's age against its ``stale_after_s`` (``device_lost`` /
``device_restored`` events, and the device's loss policy) and hands a :class:`RecordStatus` to
the caller. At least once per ``flush_interval_s`` it writes out the chunk in progress and
fsyncs, so a crash or power loss costs at most about that much of the recording.

The thread runs until :meth:`WriterLoop.finish` has been called *and* everything queued before
has been written (encoder pool drained included); the caller then closes the writer.
"""

from __future__ import annotations

import heapq
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

from formats.events import EventKind
from formats.samples import EncodedImage, Event, StreamHealth
from formats.topics import COLOR_JPEG_FORMAT, COMPRESSED_DEPTH_FORMAT, Frames, Topics
from recorder.clock import ClockMapper, SequenceClock
from recorder.health import RecordStatus, StreamCounter, StreamStatus
from recorder.options import Device, LossPolicy
from rig import session_messages

if TYPE_CHECKING:
    from formats.writer import SessionWriter
    from recorder.acquisition import RobotPoller, SampleQueue
    from recorder.clock import SessionClock
    from recorder.encoding import EncodedPair, EncoderPool
    from recorder.health import StatusCallback
    from recorder.messages import RobotMessages
    from recorder.options import RecordOptions
    from recorder.rtde_stream import RtdeStream
    from rig.daq.driver import DistanceReading
    from rig.mightyzap.driver import ServoState
    from rig.netft.driver import NetFTDriver
    from rig.stethoscope.driver import Stethoscope
    from rig.ur.connection import RtdeSample

_log = logging.getLogger(__name__)
_IDLE_S = 0.003
_START_GRACE_NS = 3_000_000_000
_EVENT_HOLD_NS = 2_000_000_000
"""Events wait this long before they are written, so later-emitted earlier-stamped ones
(a pose's first frame, seen after its exposure) still go first."""
"""A stream that has never delivered counts as lost only this long after the start."""
TOPIC_OF: dict[str, str] = {
    "robot": Topics.JOINT_STATES.topic,
    "camera": Topics.DEPTH_IMAGE.topic,
    "netft": Topics.NETFT_WRENCH.topic,
    "spring": Topics.SPRING_COMPRESSION.topic,
    "servo": Topics.SERVO_STATE.topic,
    "audio": Topics.AUDIO.topic,
}


@dataclass
class Progress:
    """What the scan routine is doing (set from the main thread, read by the writer)."""

    phase: str = "starting"
    pose: int | None = None
    poses: int = 0
    messages: deque[str] = field(default_factory=deque)

    def note(self, text: str) -> None:
        """A message for the next status (also logged)."""
        self.messages.append(text)


@dataclass
class WriterInputs:
    """Everything the writer drains."""

    robot: SampleQueue[RtdeSample]
    spring: SampleQueue[DistanceReading]
    servo: SampleQueue[ServoState]
    netft: NetFTDriver
    stethoscope: Stethoscope | None
    encoder: EncoderPool
    robot_source: RobotPoller | RtdeStream
    counters: dict[str, StreamCounter]
    events: deque[Event] = field(default_factory=deque)


class WriterLoop(threading.Thread):
    """See the module docstring."""

    def __init__(
        self,
        writer: SessionWriter,
        clock: SessionClock,
        inputs: WriterInputs,
        options: RecordOptions,
        *,
        robot_messages: RobotMessages,
        netft_rate_hz: float,
        spring_span_m: tuple[float, float],
        progress: Progress,
        stop: threading.Event,
        session_id: str,
        on_status: StatusCallback | None,
    ) -> None:
        super().__init__(name="rec-writer", daemon=True)
        self.writer = writer
        self.clock = clock
        self.inputs = inputs
        self.options = options
        self.robot_messages = robot_messages
        self.netft_sequence = SequenceClock(netft_rate_hz)
        self.spring_span_m = spring_span_m
        self.progress = progress
        self.stop_event = stop
        self.session_id = session_id
        self.on_status = on_status
        self.rtde_clock = ClockMapper("robot")
        self.netft_clock = ClockMapper("netft")
        self.audio_clock = ClockMapper("audio")
        self.stop_reason = ""
        self.failure: BaseException | None = None
        self._finish = threading.Event()
        self._pending: dict[int, EncodedPair] = {}
        self._event_heap: list[tuple[int, int, Event]] = []
        self._event_count = 0
        self._last_event = (0, 0)
        self._next_seq = 0
        self._netft_lost = 0
        self._netft_queue_dropped = 0
        self._audio_missed = 0
        self._dropped_reported: dict[str, int] = {}
        self._start_mono = time.monotonic_ns()
        self._last_stamp: dict[str, int] = {}
        self.flushes = 0
        self.flush_s: deque[float] = deque(maxlen=1000)
        self.loop_s: deque[float] = deque(maxlen=5000)
        self.bytes_written = 0

    # -- control ---------------------------------------------------------------------------

    def emit(self, event: Event) -> None:
        """Queue an event (any thread)."""
        self.inputs.events.append(event)

    def request_stop(self, reason: str) -> None:
        """Ask the recording to end (first reason wins)."""
        if not self.stop_reason:
            self.stop_reason = reason
        self.stop_event.set()

    def finish(self) -> None:
        """Write what is queued, then end the thread."""
        self._finish.set()

    # -- loop ------------------------------------------------------------------------------

    def run(self) -> None:
        """Drain and write until finished (see the module docstring)."""
        opts = self.options
        next_health = time.monotonic() + opts.health_interval_s
        next_flush = time.monotonic() + opts.flush_interval_s
        try:
            while True:
                began = time.perf_counter()
                finishing = self._finish.is_set()
                wrote = self._drain()
                now = time.monotonic()
                if now >= next_health:
                    next_health = now + opts.health_interval_s
                    self._health()
                if now >= next_flush:
                    next_flush = now + opts.flush_interval_s
                    self._flush()
                self._check_duration()
                if wrote:
                    self.loop_s.append(time.perf_counter() - began)
                if (
                    finishing
                    and not wrote
                    and self.inputs.encoder.pending == 0
                    and not self._drain()
                ):
                    break
                if not wrote:
                    time.sleep(_IDLE_S)
            self._health()
            self._drain_events(everything=True)  # the last tick's drop events
        except BaseException as err:  # noqa: BLE001 - ends the recording with the reason
            self.failure = err
            self.request_stop(f"writer failed: {err}")
            _log.exception("session writer thread failed")

    def _drain(self) -> bool:
        inputs = self.inputs
        wrote = 0
        robot = inputs.robot.drain()
        if robot:
            logs = [self.clock.from_monotonic(r) for r, _ in robot]
            stamps = self.rtde_clock.map_many(
                [round(s.controller_time_s * 1e9) for _, s in robot], logs
            )
            for (_, s), stamp, log in zip(robot, stamps, logs, strict=True):
                self.robot_messages.write(s, stamp_ns=stamp, log_ns=log)
            wrote += len(robot)
        netft = inputs.netft.drain()
        if netft:
            inputs.counters["netft"].arrived(netft[-1].receive_ns, len(netft))
            logs = [self.clock.from_monotonic(r.receive_ns) for r in netft]
            devices = [self.netft_sequence.device_ns(r.rdt_sequence, r.ft_sequence) for r in netft]
            stamps = self.netft_clock.map_many(devices, logs)
            for record, stamp, log in zip(netft, stamps, logs, strict=True):
                session_messages.write_netft(self.writer, record, stamp_ns=stamp, log_ns=log)
            wrote += len(netft)
        for receive_ns, r in inputs.spring.drain():
            log = self.clock.from_monotonic(receive_ns)
            stamp = self._monotonic_stamp("spring", self.clock.from_monotonic(r.stamp_ns), log)
            session_messages.write_spring(
                self.writer, r.compression_m, stamp_ns=stamp, log_ns=log, span_m=self.spring_span_m
            )
            wrote += 1
        for receive_ns, sv in inputs.servo.drain():
            log = self.clock.from_monotonic(receive_ns)
            stamp = self._monotonic_stamp("servo", self.clock.from_monotonic(sv.stamp_ns), log)
            session_messages.write_servo(self.writer, sv, stamp_ns=stamp, log_ns=log)
            wrote += 1
        if inputs.stethoscope is not None:
            wrote += self._drain_audio(inputs.stethoscope)
        wrote += self._drain_frames()
        wrote += self._drain_events(everything=self._finish.is_set())
        return wrote > 0

    def _drain_events(self, *, everything: bool) -> int:
        """Write events in stamp order, each once it is ``_EVENT_HOLD_NS`` old.

        A pose's events carry frame exposures, which reach the recorder tens of ms after
        the fact, while a device loss is stamped when noticed: holding events briefly and
        writing them sorted keeps ``/auscult/events`` in stamp order, as readers expect.
        """
        events = self.inputs.events
        while events:
            event = events.popleft()
            heapq.heappush(self._event_heap, (event.stamp_ns, self._event_count, event))
            self._event_count += 1
        limit = self.clock.now_ns() - _EVENT_HOLD_NS
        wrote = 0
        while self._event_heap and (everything or self._event_heap[0][0] <= limit):
            _, _, event = heapq.heappop(self._event_heap)
            stamp = max(event.stamp_ns, self._last_event[0])
            log = max(event.log_time_ns, self._last_event[1], stamp)
            if stamp != event.stamp_ns:
                _log.warning(
                    "event %s came %d ms late; stamped in order",
                    event.kind,
                    (stamp - event.stamp_ns) // 1_000_000,
                )
            if (stamp, log) != (event.stamp_ns, event.log_time_ns):
                event = replace(event, stamp_ns=stamp, log_time_ns=log)
            self.writer.write_event(event)
            self._last_event = (stamp, log)
            wrote += 1
        return wrote

    def _drain_audio(self, steth: Stethoscope) -> int:
        chunks = steth.drain()
        if not chunks:
            return 0
        counter = self.inputs.counters["audio"]
        now = time.monotonic_ns()
        counter.arrived(now, len(chunks))
        logs = [self.clock.from_monotonic(c.stamp_ns) for c in chunks]
        devices = [round(c.first_sample_index * 1e9 / c.sample_rate_hz) for c in chunks]
        for c, stamp, log in zip(
            chunks, self.audio_clock.map_many(devices, logs), logs, strict=True
        ):
            session_messages.write_audio(self.writer, c, stamp_ns=stamp, log_ns=log)
        return len(chunks)

    def _drain_frames(self) -> int:
        done = self.inputs.encoder.done
        while done:
            pair = done.popleft()
            self._pending[pair.job.seq] = pair
        wrote = 0
        failed = self.inputs.encoder.failed
        while self._next_seq in self._pending or self._next_seq in failed:
            if self._next_seq in failed:
                self._next_seq += 1
                continue
            pair = self._pending.pop(self._next_seq)
            self._next_seq += 1
            self._write_pair(pair)
            wrote += 1
        return wrote

    def _write_pair(self, pair: EncodedPair) -> None:
        job = pair.job
        self.writer.write_encoded_color(
            EncodedImage(
                stamp_ns=job.color_stamp_ns,
                log_time_ns=job.log_time_ns,
                frame_id=Frames.COLOR_OPTICAL,
                format=COLOR_JPEG_FORMAT,
                data=pair.color,
                frame_number=job.color_frame_number,
                metadata=job.metadata,
            )
        )
        self.writer.write_encoded_depth(
            EncodedImage(
                stamp_ns=job.depth_stamp_ns,
                log_time_ns=job.log_time_ns,
                frame_id=Frames.DEPTH_OPTICAL,
                format=COMPRESSED_DEPTH_FORMAT,
                data=pair.depth,
                frame_number=job.depth_frame_number,
                metadata=job.metadata,
            )
        )
        self.bytes_written += len(pair.color) + len(pair.depth)

    def _monotonic_stamp(self, stream: str, stamp: int, log: int) -> int:
        stamp = min(stamp, log)
        last = self._last_stamp.get(stream, -1)
        if stamp <= last:
            stamp = last + 1
        self._last_stamp[stream] = stamp
        return stamp

    # -- periodic --------------------------------------------------------------------------

    def _flush(self) -> None:
        began = time.perf_counter()
        self.writer.flush(fsync=self.options.fsync)
        self.flush_s.append(time.perf_counter() - began)
        self.flushes += 1

    def _check_duration(self) -> None:
        limit = self.options.duration_s
        if (
            limit is not None
            and not self.stop_event.is_set()
            and (time.monotonic_ns() - self._start_mono) / 1e9 >= limit
        ):
            self.request_stop("duration")

    def _update_device_counters(self) -> None:
        counters = self.inputs.counters
        health = self.inputs.netft.health()
        counters["netft"].device_missed = health.lost
        counters["netft"].dropped = health.queue_dropped
        counters["camera"].dropped = self.inputs.encoder.dropped
        steth = self.inputs.stethoscope
        if steth is not None:
            h = steth.health()
            counters["audio"].device_missed = h.dropped_samples
            counters["audio"].dropped = h.queue_dropped

    def _health(self) -> None:
        now_mono = time.monotonic_ns()
        now = self.clock.from_monotonic(now_mono)
        self._update_device_counters()
        statuses = []
        for name, counter in self.inputs.counters.items():
            if not self.stop_event.is_set():  # once stopping, the producers end on purpose
                self._check_loss(name, counter, now_mono, now)
            self._report_drops(name, counter, now)
            status = counter.tick(now_mono)
            statuses.append(status)
            self.writer.write_health(
                StreamHealth(
                    stamp_ns=now,
                    log_time_ns=now,
                    stream=name,
                    rate_hz=status.rate_hz,
                    received=status.received,
                    dropped=status.dropped + status.device_missed,
                    queue_depth=status.queue_depth,
                    queue_capacity=status.queue_capacity,
                )
            )
        self._check_threads()
        if self.on_status is not None:
            self._report(now_mono, statuses)

    def _report(self, now_mono: int, statuses: list[StreamStatus]) -> None:
        """Hand the caller a status; a failing callback is logged, never fatal."""
        if self.on_status is not None:
            notes = []
            while self.progress.messages:
                notes.append(self.progress.messages.popleft())
            status = RecordStatus(
                session_id=self.session_id,
                path=str(self.writer.path),
                elapsed_s=(now_mono - self._start_mono) / 1e9,
                phase=self.progress.phase,
                pose=self.progress.pose,
                poses=self.progress.poses,
                streams=tuple(statuses),
                bytes_written=self._file_size(),
                messages=tuple(notes),
            )
            try:
                self.on_status(status)
            except Exception:  # noqa: BLE001 - a display bug must not end a recording
                _log.exception("the status callback failed (the recording goes on)")

    def _file_size(self) -> int:
        try:
            return self.writer.path.stat().st_size
        except OSError:
            return 0

    def _check_loss(self, name: str, counter: StreamCounter, now_mono: int, now: int) -> None:
        device = counter.device
        stale_ns = round(self.options.stale_after_s[device] * 1e9)
        age = None if counter.last_arrival_ns is None else now_mono - counter.last_arrival_ns
        if name == "robot" and not self.inputs.robot_source.connected:
            age = max(age or 0, stale_ns + 1)
        if not counter.lost:
            never = age is None and now_mono - self._start_mono > _START_GRACE_NS
            if never or (age is not None and age > stale_ns):
                counter.lost = True
                counter.lost_at_ns = counter.last_arrival_ns or now_mono
                self._device_lost(name, device, age, now)
        elif age is not None and age <= stale_ns and counter.last_arrival_ns is not None:
            counter.lost = False
            gap = counter.last_arrival_ns - counter.lost_at_ns
            self.emit(
                Event(
                    stamp_ns=now,
                    log_time_ns=now,
                    kind=EventKind.DEVICE_RESTORED,
                    source=str(device),
                    detail={"stream": TOPIC_OF[name], "gap_ns": int(gap)},
                )
            )
            self.progress.note(f"{device} is back after {gap / 1e9:.2f} s")
            _log.warning("%s delivers again after %.2f s", device, gap / 1e9)

    def _report_drops(self, name: str, counter: StreamCounter, now: int) -> None:
        """A ``fault`` event (code ``dropped``) for what the recorder discarded since last time.

        A drop is never silent, and the events add up to the final count.
        """
        new = counter.dropped - self._dropped_reported.get(name, 0)
        if new <= 0:
            return
        self._dropped_reported[name] = counter.dropped
        message = (
            f"the recorder dropped {new} {name} sample(s) ({counter.dropped} in all): its queue "
            "was full; the host is too busy for the recorder or its encoders"
        )
        self.emit(
            Event(
                stamp_ns=now,
                log_time_ns=now,
                kind=EventKind.FAULT,
                source=str(counter.device),
                detail={
                    "message": message,
                    "code": "dropped",
                    "stream": TOPIC_OF[name],
                    "dropped": new,
                    "total": counter.dropped,
                },
            )
        )
        self.progress.note(f"{name}: {new} dropped by the recorder (queue full)")
        _log.warning("%s", message)

    def _device_lost(self, name: str, device: Device, age_ns: int | None, now: int) -> None:
        policy = self.options.loss_policy[device]
        detail: dict[str, Any] = {
            "stream": TOPIC_OF[name],
            "policy": str(policy),
            "age_s": None if age_ns is None else round(age_ns / 1e9, 3),
        }
        if name == "robot" and self.inputs.robot_source.last_error:
            detail["error"] = self.inputs.robot_source.last_error
        self.emit(
            Event(
                stamp_ns=now,
                log_time_ns=now,
                kind=EventKind.DEVICE_LOST,
                source=str(device),
                detail=detail,
            )
        )
        age_text = "never delivered" if age_ns is None else f"nothing for {age_ns / 1e9:.2f} s"
        action = "stopping the recording" if policy is LossPolicy.STOP else "recording goes on"
        self.progress.note(f"{device} lost ({age_text}); {action}")
        _log.warning("%s lost (%s); %s", device, age_text, action)
        if policy is LossPolicy.STOP:
            self.request_stop(f"device lost: {device}")

    def _check_threads(self) -> None:
        for what, failure in (("frame encoder", self.inputs.encoder.failure),):
            if failure is not None and not self.stop_reason:
                self.emit(
                    Event(
                        stamp_ns=self.clock.now_ns(),
                        log_time_ns=self.clock.now_ns(),
                        kind=EventKind.FAULT,
                        source="recorder",
                        detail={"message": f"{what} failed: {failure}"},
                    )
                )
                self.request_stop(f"{what} failed: {failure}")
