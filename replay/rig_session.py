"""The devices, threads and log of one replay, set up and torn down together (``replay.run``).

:class:`ReplayRig` connects the arm (without the RTDE IO client) and the end-effector, opens the
replay log and writes ``replay_start``, starts the servo bus, the arm sampler, the spring loop,
every monitor and the watchdog, each registered with an ``ExitStack`` so that leaving it stops
them in reverse order; :meth:`ReplayRig.preflight` runs both preflight stages.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from formats.events import EventKind
from formats.metadata import ClockAnchor, SessionInfo, SessionKind
from formats.reader import SessionReader
from formats.session_folder import APPROVAL_FILE, SESSION_FILE, replay_number
from formats.version import software_version
from replay.contact_monitors import ArmMotionMonitor, ContactMonitor
from replay.executor import Executor
from replay.force_loop import SpringForceLoop
from replay.log import ReplayLog
from replay.monitors import (
    CrossCheckMonitor,
    FtMonitor,
    Monitor,
    MonitorThread,
    RobotMonitor,
    ServoMonitor,
    SpringMonitor,
    StaleMonitor,
    WatchdogKicker,
)
from replay.preflight import check_devices, check_robot, check_sensors, subject_check
from replay.robot_stream import RobotStream
from replay.safety import SafetyStop, Trip
from replay.servo_bus import ServoBus
from rig.config_toml import rig_config_to_toml
from rig.daq.driver import DistanceSensor
from rig.description import describe_rig
from rig.errors import DeviceError
from rig.l515.driver import L515Camera
from rig.mightyzap.driver import MightyZap
from rig.netft.driver import NetFTDriver
from rig.stethoscope.driver import Stethoscope
from rig.ur.driver import UrRobot

if TYPE_CHECKING:
    from collections.abc import Callable
    from contextlib import ExitStack
    from pathlib import Path

    from replay.plan import ReplayPlan
    from replay.prepare import PreparedReplay, ReplayOptions
    from rig.config import RigConfig


def _session_record(
    session_dir: Path, prepared: PreparedReplay, operator: str
) -> Callable[[Path], SessionInfo]:
    approval = prepared.approval.approval
    try:
        with SessionReader(session_dir / SESSION_FILE, strict=False) as reader:
            source = reader.session
    except Exception:  # noqa: BLE001 - the approval's hash already vouches for the file
        source = None
    subject = source.subject_id if source is not None else "unknown"
    base_id = source.session_id if source is not None else (approval.session_id or "session")

    def make(path: Path) -> SessionInfo:
        n = replay_number(path)
        return SessionInfo(
            session_id=f"{base_id}-replay-{n}",
            subject_id=subject,
            operator=operator or approval.clinician,
            kind=SessionKind.REPLAY,
            created_ns=time.time_ns(),
            software_version=software_version(),
            derived_from={
                SESSION_FILE: approval.session.sha256,
                approval.targets.path: approval.targets.sha256,
                APPROVAL_FILE: prepared.approval.sha256,
            },
            notes=f"approved by {approval.clinician}",
        )

    return make


class ReplayRig:
    """The devices, threads and log of one replay (closed in reverse order by an ExitStack)."""

    def __init__(self, session_dir: Path, rig: RigConfig, prepared: PreparedReplay,
                 options: ReplayOptions, stack: ExitStack) -> None:  # fmt: skip
        self.session_dir = session_dir
        self.rig = rig
        self.prepared = prepared
        self.options = options
        self.config = options.config
        self.stack = stack
        self.plan: ReplayPlan | None = None
        self.log: ReplayLog | None = None
        self.subject_rms: float | None = None

    def connect_robot(self) -> UrRobot:
        """Connect the arm (TCP offset set to zero: the plan commands ``tool0``)."""
        # No RTDE IO client: replay needs no speed slider, and ur_rtde 1.6.5's IO interface
        # aborts the process from its destructor after a dropped connection.
        robot = self.stack.enter_context(
            UrRobot(replace(self.rig.ur, watchdog_hz=0.0, use_io=False))
        )
        robot.set_tcp_offset(np.eye(4))
        return robot

    def start(self, robot: UrRobot, plan: ReplayPlan) -> Executor:
        """The other devices, the log, every thread and monitor; the executor that uses them."""
        rig, cfg = self.rig, self.config
        self.robot = robot
        ft = self.stack.enter_context(NetFTDriver(rig.netft))
        ft.start_streaming()
        sensor = self.stack.enter_context(DistanceSensor(rig.daq))
        servo = self.stack.enter_context(MightyZap(rig.servo))
        steth = self.stack.enter_context(Stethoscope(rig.stethoscope))
        clock = ClockAnchor.now()
        calibration = rig.daq.calibration()
        spring_max_m = (calibration.zero_compression_distance_mm - 60.0) / 1000.0
        log = ReplayLog.open(
            self.session_dir,
            session=_session_record(self.session_dir, self.prepared, self.options.operator),
            clock=clock,
            rig=describe_rig(rig, [d.describe() for d in (robot, ft, servo, sensor, steth)]),
            calibration=rig.calibration,
            rig_toml=rig_config_to_toml(rig, header="rig config of this replay"),
            spring_max_m=spring_max_m,
        )
        self.log = log
        log.attach_stethoscope(steth)
        log.start()
        approval = self.prepared.approval
        log.event(
            EventKind.REPLAY_START,
            detail={
                "approval_sha256": approval.sha256,
                "session_sha256": approval.approval.session.sha256,
                "targets_sha256": approval.approval.targets.sha256,
                "approved_by": approval.approval.clinician,
                "signed_with_demo_key": approval.signed_with_demo_key,
                "plan": plan.to_json(),
            },
        )
        self.ft, self.steth, self.servo = ft, steth, servo
        self.bus = ServoBus(servo, state_hz=cfg.loop.servo_state_hz, on_state=log.servo)
        self.stream = RobotStream(
            robot,
            rate_hz=cfg.monitors.robot_sample_hz,
            T_tool0_stethoscope=rig.calibration.T_tool0_stethoscope,
            on_sample=log.robot,
        )
        k = rig.calibration.spring_constant_n_per_m / 1000.0
        self.loop = SpringForceLoop(
            sensor,
            self.bus,
            config=cfg.loop,
            spring_rate_n_per_mm=k,
            axial_speed_m_s=self.stream.axial_speed_m_s,
            on_sample=log.spring,
        )
        self.safety = SafetyStop(robot=robot, loop=self.loop, on_trip=self._log_trip)
        self.bus.start()
        self.stack.callback(self.bus.stop)
        self.stream.start()
        self.stack.callback(self.stream.stop)
        self.loop.start(_present_mm(servo))
        self.stack.callback(self.loop.stop)
        self.ft_monitor = FtMonitor(
            ft, ceiling_n=rig.safety.force_ceiling_n, rate_hz=cfg.monitors.rate_hz,
            on_sample=log.netft,
        )  # fmt: skip
        self._start_monitors(robot, sensor_stale=rig.safety.stale_after_s)
        watchdog = WatchdogKicker(
            robot, min_hz=cfg.monitors.watchdog_hz, kick_hz=cfg.monitors.watchdog_kick_hz
        )
        watchdog.start()
        self.stack.callback(watchdog.stop)
        return Executor(
            robot=robot,
            loop=self.loop,
            ft=self.ft_monitor,
            safety=self.safety,
            log=log,
            config=cfg,
            spring_rate_n_per_mm=k,
        )

    def _start_monitors(self, robot: UrRobot, *, sensor_stale: float) -> None:
        cfg, rig = self.config.monitors, self.rig
        monitors: list[Monitor] = [
            self.ft_monitor,
            CrossCheckMonitor(
                self.ft_monitor, self.loop, tolerance_n=cfg.crosscheck_tolerance_n,
                fraction=cfg.crosscheck_fraction, hold_s=cfg.crosscheck_hold_s,
                shift_n=cfg.crosscheck_shift_n, shift_hold_s=cfg.crosscheck_shift_hold_s,
                settle_s=cfg.crosscheck_settle_s, rate_hz=100.0,
            ),
            StaleMonitor(
                ft=self.ft, loop=self.loop, bus=self.bus, robot=self.stream,
                stethoscope=self.steth, stale_s=sensor_stale,
                ft_stale_s=max(rig.netft.stale_after_s, sensor_stale),
                servo_stale_s=max(0.5, 5.0 / self.config.loop.servo_state_hz),
                audio_stale_s=cfg.audio_stale_s, rate_hz=100.0,
            ),
            SpringMonitor(
                self.loop, max_compression_m=rig.safety.max_spring_compression_m,
                min_compression_m=-0.003, rate_hz=cfg.rate_hz,
            ),
            ServoMonitor(self.bus, max_failed_reads=3, rate_hz=50.0),
            RobotMonitor(robot, self.stream, rate_hz=100.0),
            ContactMonitor(self.loop, cfg, rate_hz=cfg.rate_hz),
            ArmMotionMonitor(self.loop, self.stream, cfg, rate_hz=100.0),
        ]  # fmt: skip
        for monitor in monitors:
            thread = MonitorThread(monitor, self.safety)
            thread.start()
            self.stack.callback(thread.stop)

    def _log_trip(self, trip: Trip) -> None:
        if self.log is not None:
            self.log.event(
                EventKind.MONITOR_TRIP,
                label=trip.monitor,
                measured_ns=trip.stamp_ns,
                detail={
                    "monitor": trip.monitor,
                    "value": trip.value if np.isfinite(trip.value) else None,
                    "limit": trip.limit if np.isfinite(trip.limit) else None,
                    "message": trip.message,
                },
            )

    def preflight(self, executor: Executor, plan: ReplayPlan) -> None:
        """Device checks at the start pose, the move to the check pose, the subject check."""
        rig, cfg = self.rig, self.config
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and (
            self.bus.state is None or self.steth.health().age_s is None
        ):
            time.sleep(0.02)  # first servo read, first audio chunk
        time.sleep(0.2)
        self.ft_monitor.take_bias()
        check_devices(
            check_robot(self.robot, plan.start_q),
            check_sensors(
                ft=self.ft, ft_monitor=self.ft_monitor, loop=self.loop, bus=self.bus,
                stethoscope=self.steth, stale_s=rig.safety.stale_after_s,
                ft_stale_s=max(rig.netft.stale_after_s, rig.safety.stale_after_s),
                audio_stale_s=cfg.monitors.audio_stale_s,
            ),
        )  # fmt: skip
        executor.move(plan.check)
        with L515Camera(rig.camera) as camera:
            result = subject_check(
                camera,
                self.robot.tcp_pose(),
                rig.calibration.T_tool0_camera,
                self.prepared.surface,
                limit_m=rig.safety.subject_moved_rms_m,
                frames=cfg.preflight.frames,
                attempts_s=cfg.preflight.attempts_s,
                abort=self.safety.tripped,
            )
        executor.raise_if_tripped()  # a monitor that tripped meanwhile says why
        self.subject_rms = result.rms_m
        assert self.log is not None
        self.log.event(
            EventKind.NOTE, label="preflight passed", detail={"subject_check": result.to_json()}
        )


def _present_mm(servo: MightyZap, attempts: int = 3) -> float:
    """The servo's position, retrying a read that got no reply (the loop starts from it)."""
    for attempt in range(attempts):
        try:
            return servo.present_mm()
        except DeviceError:
            if attempt == attempts - 1:
                raise
            time.sleep(0.05)
    raise AssertionError  # unreachable
