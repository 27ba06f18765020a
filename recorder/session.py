"""``record_session``: preflight, then every stream into ``<out>/<session-id>/session.mcap``.

The order of a recording:

1. **Preflight** (:mod:`recorder.devices`, :mod:`recorder.preflight`, and the scan plan with
   the first chest guess): every device connected and delivering, what each reports recorded
   for the rig record, the robot ready to move, the disk big enough. Any failure: a
   :class:`~recorder.errors.PreflightError` listing each problem; nothing is written.
2. **Open** the session folder (never an existing one) and the file: session, clock, rig and
   calibration records and the ``rig.toml`` attachment first (they survive a crash), then the
   latched topics (camera infos from the device, depth-to-colour extrinsics, ``/tf_static``).
3. **Stream**: the acquisition threads, the encoder pool and the writer thread start together;
   ``session_start``.
4. **Routine**: the scan (:mod:`recorder.scan`) in this thread, or with ``motion=False`` simply
   the streams until ``duration_s`` or a stop.
5. **Finish**, whatever ended it (routine done, duration, Ctrl-C, SIGTERM through ``abort``, a
   device loss with the ``stop`` policy, an error): the robot is stopped, the producers end, the
   encoders finish their queue, ``session_end`` (``detail.reason``), the stats record (drops,
   clock estimates, queue high-water marks, CPU) and the summary are written. Ctrl-C is
   re-raised once the file is complete; other errors likewise.

The interpreter's thread switch interval is lowered for the duration (see
``RecordOptions.gil_switch_interval_s``) and restored afterwards.
"""

from __future__ import annotations

import contextlib
import logging
import resource
import sys
import threading
import time
from dataclasses import replace
from typing import TYPE_CHECKING, Final

from formats.errors import AuscultError
from formats.events import EventKind
from formats.metadata import ClockAnchor, SessionInfo, SessionKind
from formats.samples import CameraInfoSample, Event
from formats.session_folder import SESSION_FILE
from formats.topics import Frames
from formats.version import software_version
from formats.writer import SessionWriter, calibration_transforms
from recorder.acquisition import CameraReader, PolledStream, RobotPoller, SampleQueue
from recorder.capture import CaptureGate
from recorder.clock import SessionClock
from recorder.devices import open_devices
from recorder.encoding import EncoderPool
from recorder.errors import PreflightError, RecorderError, ScanError
from recorder.frames import FrameSink
from recorder.health import RecordStatus, StreamCounter
from recorder.messages import RobotMessages
from recorder.options import Device, LossPolicy
from recorder.pipeline import AbortWatcher, Pipeline, pipeline_drops, pipeline_figures
from recorder.preflight import run_preflight
from recorder.rtde_stream import RtdeStream
from recorder.scan import ScanRoutine
from recorder.writer_loop import Progress, WriterInputs, WriterLoop
from rig.config_toml import rig_config_to_toml
from rig.description import describe_rig

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path

    from recorder.capture import FrameSeen
    from recorder.devices import RigDevices
    from recorder.health import StatusCallback
    from recorder.options import RecordOptions
    from recorder.preflight import PreflightReport
    from rig.config import RigConfig
    from rig.daq.driver import DistanceReading
    from rig.mightyzap.driver import ServoState
    from rig.ur.connection import RtdeSample

_log = logging.getLogger(__name__)
_JOIN_S: Final = 5.0


def session_folder(options: RecordOptions, *, now_s: float | None = None) -> tuple[str, Path]:
    """``(session_id, folder)`` for a new session; never one that exists.

    A default id (``<subject>-<YYYYmmdd>-<HHMMSS>`` in UTC) gets ``-2``, ``-3``... when taken;
    an id given explicitly that exists is refused.
    """
    if options.session_id is not None:
        folder = options.out_dir / options.session_id
        if folder.exists():
            raise RecorderError(
                f"{folder} exists; a session is never overwritten: choose another "
                "--session-id or --out"
            )
        return options.session_id, folder
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime(time.time() if now_s is None else now_s))
    base = f"{options.subject_id}-{stamp}"
    candidate, n = base, 1
    while (options.out_dir / candidate).exists():
        n += 1
        candidate = f"{base}-{n}"
    return candidate, options.out_dir / candidate


def record_session(
    rig: RigConfig,
    options: RecordOptions,
    on_status: StatusCallback | None = None,
    *,
    abort: threading.Event | None = None,
    frame_listener: Callable[[FrameSeen], None] | None = None,
) -> Path:
    """Record one session on ``rig``; returns the path of its ``session.mcap``.

    Parameters
    ----------
    rig : RigConfig
        The rig (a real one's config, or ``RigConfig.for_virtual_rig``).
    options : RecordOptions
        Subject, routine, capture and pipeline settings.
    on_status : callable, optional
        Called about once a second from the writer thread with a :class:`RecordStatus`
        (per-stream rates, drops, queue depths, phase, notable events), and once at the end
        with ``end_reason`` set. Keep it quick (the CLI redraws a live table).
    abort : threading.Event, optional
        Set it (from any thread or a signal handler) to stop: the robot brakes, the file is
        finished with ``session_end`` reason ``aborted``.
    frame_listener : callable, optional
        Called in the camera thread with every frame pair and its session stamps (a live
        preview; tests use it to compare with the virtual rig's ground truth).

    Raises
    ------
    PreflightError
        Listing every failed check (nothing was written).
    KeyboardInterrupt
        Re-raised after the file was finished.

    """
    session_id, folder = session_folder(options)
    queue = options.camera_syncer_queue
    if queue is not None and queue > rig.camera.frame_queue_size:
        rig = replace(rig, camera=replace(rig.camera, frame_queue_size=queue))
    if on_status is not None:
        on_status(RecordStatus(session_id=session_id, path="", elapsed_s=0.0, phase="preflight"))
    devices, failures = open_devices(rig, audio=options.record_audio)
    if devices is None:
        raise PreflightError(failures)
    try:
        report = run_preflight(devices, rig, options, failures)
        if options.motion:
            try:
                _routine_placeholder(rig, options, devices).check_plan()
            except ScanError as err:
                failures.append(f"scan plan: {err}")
        recording = _Recording(
            rig, options, devices=devices, path=folder / SESSION_FILE, session_id=session_id
        )
        try:
            recording.connect_robot_stream()
        except AuscultError as err:
            failures.append(f"robot: {err}")
        if failures or report is None:
            recording.close_robot_stream()
            raise PreflightError(failures)
        for warning in report.warnings:
            _log.warning("preflight: %s", warning)
        folder.mkdir(parents=True, exist_ok=False)
        return recording.run(report, on_status, abort, frame_listener)
    finally:
        devices.close()


def _routine_placeholder(
    rig: RigConfig, options: RecordOptions, devices: RigDevices
) -> ScanRoutine:
    """A routine for the plan check only (no gate, no events)."""
    return ScanRoutine(
        robot=devices.robot,
        rig=rig,
        options=options,
        gate=CaptureGate(lambda _e: None),
        depth_intrinsics=devices.camera.camera_model.depth,
        emit=lambda _e: None,
        now_ns=time.time_ns,
        progress=Progress(),
        stop=threading.Event(),
    )


class _Recording:
    """One recording from open to close (see the module docstring)."""

    def __init__(
        self,
        rig: RigConfig,
        options: RecordOptions,
        *,
        devices: RigDevices,
        path: Path,
        session_id: str,
    ) -> None:
        self.rig = rig
        self.options = options
        self.devices = devices
        self.path = path
        self.session_id = session_id
        self.stop = threading.Event()
        self.progress = Progress()
        self.counters = self._counters()
        size = options.sample_queue
        self.robot_q: SampleQueue[RtdeSample] = SampleQueue(size, self.counters["robot"])
        self.spring_q: SampleQueue[DistanceReading] = SampleQueue(size, self.counters["spring"])
        self.servo_q: SampleQueue[ServoState] = SampleQueue(size, self.counters["servo"])
        period_s = 0.002 if _e_series(devices.robot_info) else 0.008
        reconnect = options.loss_policy[Device.ROBOT] is LossPolicy.CONTINUE
        self.robot_source: RobotPoller | RtdeStream
        if options.robot_stream == "rtde":
            self.robot_source = RtdeStream(
                rig.ur.host,
                self.robot_q,
                stop=self.stop,
                frequency_hz=1.0 / period_s,
                package_period_s=period_s,
                reconnect=reconnect,
            )
        else:
            self.robot_source = RobotPoller(
                devices.robot,
                self.robot_q,
                poll_s=options.robot_poll_s,
                package_period_s=period_s,
                reconnect=reconnect,
                stop=self.stop,
            )

    def connect_robot_stream(self) -> None:
        """Open the RTDE recording connection (part of the preflight)."""
        if isinstance(self.robot_source, RtdeStream):
            self.robot_source.connect()

    def close_robot_stream(self) -> None:
        """Close it again after a failed preflight."""
        if isinstance(self.robot_source, RtdeStream):
            self.robot_source.close()

    def _counters(self) -> dict[str, StreamCounter]:
        rate = self.devices.netft_calibration.rdt_rate_hz or 1000
        counters = {
            "robot": StreamCounter(name="robot", device=Device.ROBOT, nominal_hz=500.0),
            "camera": StreamCounter(
                name="camera", device=Device.CAMERA, nominal_hz=float(self.rig.camera.fps)
            ),
            "netft": StreamCounter(name="netft", device=Device.NETFT, nominal_hz=float(rate)),
            "spring": StreamCounter(
                name="spring", device=Device.SPRING, nominal_hz=self.options.spring_rate_hz
            ),
            "servo": StreamCounter(
                name="servo", device=Device.SERVO, nominal_hz=self.options.servo_rate_hz
            ),
        }
        if self.devices.stethoscope is not None:
            steth = self.rig.stethoscope
            counters["audio"] = StreamCounter(
                name="audio",
                device=Device.STETHOSCOPE,
                nominal_hz=steth.sample_rate_hz / steth.chunk_frames,
            )
        return counters

    def run(
        self,
        report: PreflightReport,
        on_status: StatusCallback | None,
        abort: threading.Event | None,
        frame_listener: Callable[[FrameSeen], None] | None,
    ) -> Path:
        self.report = report
        opts, devices = self.options, self.devices
        anchor = ClockAnchor.now()
        clock = SessionClock(anchor)
        info = SessionInfo(
            session_id=self.session_id,
            subject_id=opts.subject_id,
            operator=opts.operator,
            kind=SessionKind.SCAN,
            created_ns=anchor.wall_time_ns,
            software_version=software_version(),
            notes=opts.notes,
        )
        writer = SessionWriter(
            self.path,
            session=info,
            clock=anchor,
            rig=describe_rig(self.rig, devices.describe()),
            calibration=self.rig.calibration,
            rig_toml=rig_config_to_toml(
                self.rig, header=f"Rig config of session {self.session_id}"
            ),
            compression=opts.compression,
            chunk_size=opts.chunk_size,
        )
        reason = ""
        interrupted: BaseException | None = None
        cpu_start = resource.getrusage(resource.RUSAGE_SELF)
        wall_start = time.perf_counter()
        previous_switch = sys.getswitchinterval()
        try:
            self._write_latched(writer, clock)
            pipeline = self._start_pipeline(writer, clock, on_status, frame_listener)
            sys.setswitchinterval(opts.gil_switch_interval_s)
            watcher = AbortWatcher(abort, pipeline.writer_loop)
            watcher.start()
            try:
                reason = self._routine(pipeline, clock)
            except KeyboardInterrupt as err:
                interrupted = err
                reason = "interrupted (Ctrl-C)"
            except (AuscultError, OSError) as err:
                reason = f"error: {err}"
                interrupted = err
            finally:
                self.stop.set()
                if interrupted is not None:
                    self._stop_robot()
                watcher.close()
                self._finish(
                    pipeline,
                    writer,
                    clock,
                    reason=reason,
                    cpu_start=cpu_start,
                    wall_start=wall_start,
                )
        finally:
            sys.setswitchinterval(previous_switch)
            clean = reason in ("completed", "duration")
            writer.close(abort_reason="" if clean else reason)
            if on_status is not None:
                on_status(
                    RecordStatus(
                        session_id=self.session_id,
                        path=str(self.path),
                        elapsed_s=time.perf_counter() - wall_start,
                        phase="finished",
                        end_reason=reason,
                        bytes_written=self.path.stat().st_size if self.path.exists() else 0,
                    )
                )
        _log.info("session %s finished: %s", self.path, reason)
        if isinstance(interrupted, KeyboardInterrupt):
            raise interrupted
        if interrupted is not None:
            raise interrupted
        return self.path

    # -- pieces ----------------------------------------------------------------------------

    def _write_latched(self, writer: SessionWriter, clock: SessionClock) -> None:
        t = clock.now_ns()
        model = self.devices.camera.camera_model
        writer.write_color_info(
            CameraInfoSample(
                stamp_ns=t, log_time_ns=t, frame_id=Frames.COLOR_OPTICAL, intrinsics=model.color
            )
        )
        writer.write_depth_info(
            CameraInfoSample(
                stamp_ns=t, log_time_ns=t, frame_id=Frames.DEPTH_OPTICAL, intrinsics=model.depth
            )
        )
        writer.write_depth_to_color(model.depth_to_color, stamp_ns=t, log_time_ns=t)
        writer.write_static_transforms(
            calibration_transforms(
                self.rig.calibration, model.depth_to_color, stamp_ns=t, log_time_ns=t
            )
        )

    def _start_pipeline(
        self,
        writer: SessionWriter,
        clock: SessionClock,
        on_status: StatusCallback | None,
        frame_listener: Callable[[FrameSeen], None] | None,
    ) -> Pipeline:
        opts, devices = self.options, self.devices
        counters = self.counters
        robot_q, spring_q, servo_q = self.robot_q, self.spring_q, self.servo_q
        poller = self.robot_source
        encoder = EncoderPool(
            threads=opts.encoder_threads, capacity=opts.camera_queue, jpeg_quality=opts.jpeg_quality
        )
        counters["camera"].queue_capacity = opts.camera_queue
        counters["camera"].queue_depth = lambda: encoder.waiting
        counters["netft"].queue_capacity = self.rig.netft.queue_capacity
        rate = devices.netft_calibration.rdt_rate_hz or 1000
        daq = self.rig.daq.calibration()
        span = (0.0, (daq.zero_compression_distance_mm - daq.distance_mm(daq.min_volts)) / 1000)
        inputs = WriterInputs(
            robot=robot_q,
            spring=spring_q,
            servo=servo_q,
            netft=devices.netft,
            stethoscope=devices.stethoscope,
            encoder=encoder,
            robot_source=poller,
            counters=counters,
        )
        writer_loop = WriterLoop(
            writer,
            clock,
            inputs,
            opts,
            robot_messages=RobotMessages(
                writer, T_tool0_tcp=self.report.T_tool0_tcp, tf_every=opts.tf_every
            ),
            netft_rate_hz=float(rate),
            spring_span_m=span,
            progress=self.progress,
            stop=self.stop,
            session_id=self.session_id,
            on_status=on_status,
        )
        gate = CaptureGate(writer_loop.emit)
        sink = FrameSink(
            clock, gate, encoder, keep_all=opts.keep_all_frames, listener=frame_listener
        )
        camera = CameraReader(devices.camera, counters["camera"], sink, stop=self.stop)
        spring = PolledStream(
            "spring", devices.spring.read, spring_q, rate_hz=opts.spring_rate_hz, stop=self.stop
        )
        servo = PolledStream(
            "servo", devices.servo.read_state, servo_q, rate_hz=opts.servo_rate_hz, stop=self.stop
        )
        # Records queued since the preflight started the stream predate the session.
        devices.netft.drain()
        if devices.stethoscope is not None:
            devices.stethoscope.drain()
        t = clock.now_ns()
        writer_loop.emit(
            Event(
                stamp_ns=t,
                log_time_ns=t,
                kind=EventKind.SESSION_START,
                source="recorder",
                detail={
                    "routine": "scan" if opts.motion else "in place",
                    "rig": self.rig.name,
                    "backend": devices.camera.identity.backend,
                },
            )
        )
        writer_loop.start()
        encoder.start()
        for thread in (poller, spring, servo, camera):
            thread.start()
        return Pipeline(
            writer_loop=writer_loop,
            encoder=encoder,
            gate=gate,
            sink=sink,
            producers=[poller, spring, servo, camera],
            poller=poller,
            spring=spring,
            servo=servo,
            camera=camera,
        )

    def _routine(self, pipeline: Pipeline, clock: SessionClock) -> str:
        opts = self.options
        if opts.motion:
            routine = ScanRoutine(
                robot=self.devices.robot,
                rig=self.rig,
                options=opts,
                gate=pipeline.gate,
                depth_intrinsics=self.devices.camera.camera_model.depth,
                emit=pipeline.writer_loop.emit,
                now_ns=clock.now_ns,
                progress=self.progress,
                stop=self.stop,
            )
            try:
                routine.run()
            except (ScanError, AuscultError) as err:
                t = clock.now_ns()
                pipeline.writer_loop.emit(
                    Event(
                        stamp_ns=t,
                        log_time_ns=t,
                        kind=EventKind.FAULT,
                        source="recorder",
                        detail={"message": str(err), "code": type(err).__name__},
                    )
                )
                if self.stop.is_set():  # the device loss (or abort) came first
                    return pipeline.writer_loop.stop_reason or "aborted"
                self._stop_robot()
                return f"scan failed: {err}"
        else:
            self.progress.phase = "recording"
            while not self.stop.wait(0.2):
                pass
            return pipeline.writer_loop.stop_reason or "aborted"
        if self.stop.is_set():
            return pipeline.writer_loop.stop_reason or "aborted"
        self.progress.phase = "finishing"
        self.stop.wait(opts.end_dwell_s)
        return pipeline.writer_loop.stop_reason or "completed"

    def _stop_robot(self) -> None:
        with contextlib.suppress(AuscultError, RuntimeError):
            self.devices.robot.stop()

    def _finish(
        self,
        pipeline: Pipeline,
        writer: SessionWriter,
        clock: SessionClock,
        *,
        reason: str,
        cpu_start: resource.struct_rusage,
        wall_start: float,
    ) -> None:
        self.progress.phase = "finishing"
        for thread in pipeline.producers:
            thread.join(timeout=_JOIN_S)
        pipeline.encoder.close()
        t = clock.now_ns()
        pipeline.writer_loop.emit(
            Event(
                stamp_ns=t,
                log_time_ns=t,
                kind=EventKind.SESSION_END,
                source="recorder",
                detail={"reason": reason},
            )
        )
        pipeline.writer_loop.finish()
        pipeline.writer_loop.join(timeout=60.0)
        if pipeline.writer_loop.is_alive():
            _log.error("the writer thread did not finish within 60 s; closing the file anyway")
        cpu_end = resource.getrusage(resource.RUSAGE_SELF)
        cpu = (cpu_end.ru_utime - cpu_start.ru_utime) + (cpu_end.ru_stime - cpu_start.ru_stime)
        wall = time.perf_counter() - wall_start
        writer.set_recorder_stats(
            dropped=pipeline_drops(pipeline),
            recorder=pipeline_figures(pipeline, cpu_s=cpu, wall_s=wall, report=self.report),
        )


def _e_series(info: dict[str, str]) -> bool:
    version_text = info.get("polyscope_version", "5")
    return not version_text[:1].isdigit() or int(version_text.split(".")[0]) >= 5
