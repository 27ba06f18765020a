"""The replay log: ``SESSION/replay-<n>.mcap``, every stream of the run, written by one thread.

A session file has one writer thread (``formats.writer``), while a replay produces samples on
many: the spring loop (250 Hz), the F/T monitor (every record, ~1 kHz), the robot sampler, the
servo bus, the stethoscope, and the executor's events. Producers put samples on a queue (cheap,
never blocking the loop); the writer thread converts them to ``formats.samples`` types on the
session clock and writes them. Audio is pumped from the stethoscope by the writer thread too,
and kept in memory for the per-site SNR.

``n`` is one more than the highest existing ``replay-<k>.mcap``; the file is created
exclusively, so a replay never overwrites one. Closing (also after an abort or an exception)
drains the queue and writes the stats, summary and footer, so an aborted replay leaves an
intact file that ``auscult inspect`` and ``export`` read.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

from formats import fast_cdr
from formats.errors import SessionExistsError
from formats.geometry import matrix_to_quaternion
from formats.samples import Event
from formats.session_folder import SessionFolder, claim_next
from formats.topics import Frames, Topics
from formats.writer import SessionWriter, calibration_transforms
from rig import session_messages

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path

    from formats.events import EventKind
    from formats.metadata import Calibration, ClockAnchor, RigDescription, SessionInfo
    from replay.force_loop import LoopSample
    from replay.robot_stream import RobotSample
    from rig.mightyzap.driver import ServoState
    from rig.netft.driver import NetFTSample
    from rig.stethoscope.chunks import AudioChunk as RigAudioChunk
    from rig.stethoscope.driver import Stethoscope

_log = logging.getLogger(__name__)
_CHUNK_BYTES: Final = 512 * 1024
"""Small chunks: a crash loses at most a few seconds of the run."""
_AUDIO_KEEP_S: Final = 120.0


@dataclass(frozen=True)
class _Item:
    kind: str
    value: Any


class ReplayLog:
    """See the module docstring. Use :meth:`open` (it picks the file name)."""

    def __init__(
        self,
        writer: SessionWriter,
        clock: ClockAnchor,
        calibration: Calibration,
        *,
        spring_max_m: float,
    ) -> None:
        self.writer = writer
        self.path = writer.path
        self.clock = clock
        self._k = calibration.spring_constant_n_per_m
        self._spring_max_m = spring_max_m
        self._queue: queue.SimpleQueue[_Item | None] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._stethoscope: Stethoscope | None = None
        self._audio: deque[RigAudioChunk] = deque()
        self._audio_lock = threading.Lock()
        self._event_lock = threading.Lock()
        self.written = 0
        self.errors: list[str] = []
        t = clock.session_ns(time.monotonic_ns())
        writer.write_static_transforms(
            calibration_transforms(calibration, None, stamp_ns=t, log_time_ns=t)
        )

    @classmethod
    def open(
        cls,
        session_dir: Path,
        *,
        session: Callable[[Path], SessionInfo],
        clock: ClockAnchor,
        rig: RigDescription,
        calibration: Calibration,
        rig_toml: str,
        spring_max_m: float,
    ) -> ReplayLog:
        """Create the next ``replay-<n>.mcap``; ``session(path)`` makes its session record."""
        writer = claim_next(
            SessionFolder(session_dir).next_replay,
            lambda path: SessionWriter(
                path,
                session=session(path),
                clock=clock,
                rig=rig,
                calibration=calibration,
                rig_toml=rig_toml,
                chunk_size=_CHUNK_BYTES,
            ),
        )
        if writer is not None:
            return cls(writer, clock, calibration, spring_max_m=spring_max_m)
        raise SessionExistsError(f"cannot find a free replay-<n>.mcap name in {session_dir}")

    # --- producers (any thread) -------------------------------------------------------------

    def spring(self, sample: LoopSample) -> None:
        """A spring-loop sample."""
        self._queue.put(_Item("spring", sample))

    def netft(self, sample: NetFTSample) -> None:
        """An F/T record."""
        self._queue.put(_Item("netft", sample))

    def robot(self, sample: RobotSample) -> None:
        """An arm state sample."""
        self._queue.put(_Item("robot", sample))

    def servo(self, state: ServoState) -> None:
        """A servo register read."""
        self._queue.put(_Item("servo", state))

    def event(
        self,
        kind: EventKind,
        *,
        index: int = 0,
        label: str = "",
        detail: dict[str, Any] | None = None,
        source: str = "replay",
        measured_ns: int | None = None,
    ) -> int:
        """Log an event now; returns its time (host monotonic ns).

        Events are stamped when logged, under a lock, so their stamps never go backwards
        whatever thread logs them; ``measured_ns`` (the time of the measurement the event
        reports, host monotonic) goes into ``detail.measured_ns`` on the session clock.
        """
        extra = dict(detail or {})
        if measured_ns is not None:
            extra["measured_ns"] = self._t(measured_ns)
        with self._event_lock:
            t = time.monotonic_ns()
            self._queue.put(_Item("event", (t, kind, index, label, extra, source)))
        return t

    # --- audio ------------------------------------------------------------------------------

    def attach_stethoscope(self, stethoscope: Stethoscope) -> None:
        """Pump this stethoscope's chunks into the log from now on."""
        self._stethoscope = stethoscope

    def audio_between(self, start_ns: int, end_ns: int) -> list[RigAudioChunk]:
        """Chunks kept in memory whose first sample lies in ``[start_ns, end_ns)`` (monotonic)."""
        with self._audio_lock:
            return [c for c in self._audio if start_ns <= c.stamp_ns < end_ns]

    # --- the writer thread ------------------------------------------------------------------

    def start(self) -> None:
        """Start writing."""
        self._thread = threading.Thread(target=self._run, name="replay-log", daemon=True)
        self._thread.start()

    def close(self, *, abort_reason: str = "", recorder: dict[str, str] | None = None) -> None:
        """Drain everything queued, then write stats, summary and footer."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join(timeout=30.0)
            self._thread = None
        self._pump_audio()
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                break
            if item is not None:
                self._write(item)
        if recorder is not None:
            self.writer.set_recorder_stats(recorder=recorder)
        self.writer.close(abort_reason=abort_reason)

    def _run(self) -> None:
        while True:
            try:
                item = self._queue.get(timeout=0.05)
            except queue.Empty:
                self._pump_audio()
                continue
            if item is None:
                return
            self._write(item)
            if self.written % 64 == 0:
                self._pump_audio()

    def _pump_audio(self) -> None:
        steth = self._stethoscope
        if steth is None:
            return
        for chunk in steth.drain():
            self._write(_Item("audio", chunk))
            with self._audio_lock:
                self._audio.append(chunk)
                while self._audio and (
                    (chunk.stamp_ns - self._audio[0].stamp_ns) / 1e9 > _AUDIO_KEEP_S
                ):
                    self._audio.popleft()

    def _write(self, item: _Item) -> None:
        try:
            _WRITERS[item.kind](self, item.value)
            self.written += 1
        except Exception as err:  # noqa: BLE001 - a bad sample must never stop a running log
            if len(self.errors) < 20:
                self.errors.append(f"{item.kind}: {err}")
            _log.warning("replay log could not write a %s sample: %s", item.kind, err)

    def _t(self, monotonic_ns: int) -> int:
        return self.clock.session_ns(monotonic_ns)

    def _spring(self, s: LoopSample) -> None:
        t = self._t(s.stamp_ns)
        session_messages.write_spring(
            self.writer, s.compression_m, stamp_ns=t, log_ns=t, span_m=(0.0, self._spring_max_m)
        )

    def _netft(self, s: NetFTSample) -> None:
        t = self._t(s.receive_ns)
        session_messages.write_netft(self.writer, s, stamp_ns=t, log_ns=t)

    def _robot(self, s: RobotSample) -> None:
        t = self._t(s.stamp_ns)
        st = s.rtde
        self.writer.write_serialized(
            Topics.JOINT_STATES,
            fast_cdr.joint_state(t, st.q, st.qd, st.target_moment),
            stamp_ns=t,
            log_time_ns=t,
        )
        T = s.T_base_tcp
        qx, qy, qz, qw = (float(v) for v in matrix_to_quaternion(T[:3, :3]))
        self.writer.write_serialized(
            Topics.TCP_POSE,
            fast_cdr.pose_stamped(
                t, (float(T[0, 3]), float(T[1, 3]), float(T[2, 3])), (qx, qy, qz, qw)
            ),
            stamp_ns=t,
            log_time_ns=t,
        )
        self.writer.write_serialized(
            Topics.ROBOT_STATE,
            fast_cdr.robot_state(
                t,
                controller_time_s=st.controller_time_s,
                robot_mode=st.robot_mode,
                safety_mode=st.safety_mode,
                runtime_state=st.runtime_state,
                robot_status_bits=st.robot_status_bits,
                safety_status_bits=st.safety_status_bits,
                speed_scaling=st.speed_scaling,
                target_q=st.target_q,
                actual_tcp_speed=st.tcp_speed,
            ),
            stamp_ns=t,
            log_time_ns=t,
        )
        f = st.tcp_force
        self.writer.write_serialized(
            Topics.UR_WRENCH,
            fast_cdr.wrench_stamped(t, f[:3], f[3:6], Frames.BASE),
            stamp_ns=t,
            log_time_ns=t,
        )

    def _servo(self, s: ServoState) -> None:
        t = self._t(s.stamp_ns)
        session_messages.write_servo(self.writer, s, stamp_ns=t, log_ns=t)

    def _audio_chunk(self, c: RigAudioChunk) -> None:
        t = self._t(c.stamp_ns)
        session_messages.write_audio(self.writer, c, stamp_ns=t, log_ns=t)

    def _event(self, value: tuple[int, EventKind, int, str, dict[str, Any], str]) -> None:
        stamp, kind, index, label, detail, source = value
        t = self._t(stamp)
        self.writer.write_event(
            Event(
                stamp_ns=t,
                log_time_ns=t,
                kind=kind,
                source=source,
                index=index,
                label=label,
                detail=detail,
            )
        )


_WRITERS: Final[dict[str, Callable[[ReplayLog, Any], None]]] = {
    "spring": ReplayLog._spring,  # noqa: SLF001 - the class's own table
    "netft": ReplayLog._netft,  # noqa: SLF001
    "robot": ReplayLog._robot,  # noqa: SLF001
    "servo": ReplayLog._servo,  # noqa: SLF001
    "audio": ReplayLog._audio_chunk,  # noqa: SLF001
    "event": ReplayLog._event,  # noqa: SLF001
}
"""Sample kind -> how the writer thread writes it (an explicit map)."""
