"""Preflight: every device delivering, the robot ready to move, the plan reachable, disk enough.

Runs after :func:`recorder.devices.open_devices` connected everything (reachability, versions,
serials and calibration are read there) and before anything is written. Each failed check is
one line saying what to fix; all of them are collected and raised together as a
:class:`~recorder.errors.PreflightError`, so one run shows every problem.

The disk estimate encodes the first frame pair exactly as the recording will and scales its
size by the frames the recording will keep, plus ~0.5 MB/s for the sensor streams, doubled for
safety. A scan's duration is estimated from its poses (a generous 8 s each: move, settle,
render on the virtual rig, capture).
"""

from __future__ import annotations

import logging
import shutil
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final

import numpy as np

from formats.errors import AuscultError
from formats.images import encode_color, encode_depth
from recorder.devices import retry_on_timeout
from rig.ur.states import RobotMode, RuntimeState, SafetyMode

if TYPE_CHECKING:
    from pathlib import Path

    from formats.geometry import Matrix
    from recorder.devices import RigDevices
    from recorder.options import RecordOptions
    from rig.config import RigConfig
    from rig.l515.frames import FramePair

_log = logging.getLogger(__name__)
SENSOR_BYTES_PER_S: Final = 500_000
"""RTDE (500 Hz x 5 messages), F/T (1 kHz x 2), spring, servo, health, chunk overhead."""
SECONDS_PER_POSE: Final = 8.0
UNBOUNDED_RECORDING_S: Final = 600.0
"""The disk check's assumption for a ``--no-motion`` recording without ``--duration``."""
MARGIN: Final = 2.0
RESERVE_BYTES: Final = 200_000_000


@dataclass(frozen=True, kw_only=True)
class PreflightReport:
    """What the checks found (the first frame pair is reused for the disk estimate)."""

    first_pair: FramePair
    T_tool0_tcp: Matrix | None
    """The controller's TCP offset when it is not identity (the recorder corrects for it)."""
    estimated_bytes: int
    free_bytes: int
    warnings: list[str] = field(default_factory=list)


def _robot_checks(devices: RigDevices, motion: bool, failures: list[str]) -> Matrix | None:
    robot = devices.robot
    try:
        state = robot.state()
        offset = robot.tcp_offset()
        running = robot.is_program_running()
    except AuscultError as err:
        failures.append(f"robot: cannot read its state ({err})")
        return None
    if state.emergency_stopped:
        failures.append("robot: emergency stop is active; release it, then power on the arm")
    elif state.protective_stopped or state.safety_mode is SafetyMode.PROTECTIVE_STOP:
        failures.append("robot: protective stop; find the cause, then unlock it on the pendant")
    elif motion and state.safety_mode is not SafetyMode.NORMAL:
        failures.append(
            f"robot: safety mode {state.safety_mode.name}; it must be NORMAL to scan "
            "(or record with --no-motion)"
        )
    if motion and state.robot_mode is not RobotMode.RUNNING:
        failures.append(
            f"robot: mode {state.robot_mode.name}; power it on and release the brakes "
            "(or record with --no-motion)"
        )
    if motion and (not running or state.runtime_state is not RuntimeState.PLAYING):
        failures.append(
            "robot: the control script is not running; put the robot in remote control and "
            "check the program state on the pendant"
        )
    if motion and state.speed_scaling < 0.999:
        _log.warning(
            "robot speed slider at %.0f %%: the scan moves slower", 100 * state.speed_scaling
        )
    if np.allclose(offset, np.eye(4), atol=1e-9):
        return None
    return offset


def _camera_checks(devices: RigDevices, rig: RigConfig, failures: list[str]) -> FramePair | None:
    camera = devices.camera
    try:
        pair = camera.read(timeout_s=max(rig.camera.connect_timeout_s, 10.0))
    except AuscultError as err:
        failures.append(f"camera: no frame pair ({err})")
        return None
    model = camera.camera_model
    want_d, want_c = rig.camera.depth_resolution, rig.camera.color_resolution
    if (
        pair.depth_mm.shape != (want_d[1], want_d[0])
        or (model.depth.width, model.depth.height) != want_d
    ):
        failures.append(
            f"camera: depth frames are {pair.depth_mm.shape[1]}x{pair.depth_mm.shape[0]}, the "
            f"rig config asks {want_d[0]}x{want_d[1]}; fix camera.depth_resolution"
        )
    if pair.color_bgr.shape[:2] != (want_c[1], want_c[0]):
        failures.append(
            f"camera: colour frames are {pair.color_bgr.shape[1]}x{pair.color_bgr.shape[0]}, "
            f"the rig config asks {want_c[0]}x{want_c[1]}; fix camera.color_resolution"
        )
    return pair


def _sensor_checks(devices: RigDevices, failures: list[str]) -> None:
    ft = devices.netft
    try:
        sample = ft.wait_for_sample(2.0, after_seq=ft.start_streaming())
        if sample.status:
            failures.append(
                f"F/T sensor: status word 0x{sample.status:08x} (bit 31 error, 30 F/T out of "
                "range, 27 gage out of range); check the sensor and its cable"
            )
    except AuscultError as err:
        failures.append(f"F/T sensor: not streaming ({err})")
    try:
        state = retry_on_timeout(devices.servo.read_state, what="servo")
        if state.overload:
            failures.append(
                "servo: in overload shutdown; restart it (power-cycle the end-effector)"
            )
        if state.error_bits & 0x01:
            failures.append(
                f"servo: input voltage {state.voltage_v:.1f} V out of range; check 12 V"
            )
    except AuscultError as err:
        failures.append(f"servo: cannot read its state ({err})")
    try:
        reading = retry_on_timeout(devices.spring.read, what="distance sensor")
        if not reading.in_range:
            failures.append(
                f"distance sensor: reads {reading.volts:+.2f} V, at the end of its range; check "
                "that the stethoscope hangs free and the sensor faces its target"
            )
    except AuscultError as err:
        failures.append(f"distance sensor (DAQ): cannot read ({err})")
    steth = devices.stethoscope
    if steth is not None:
        time.sleep(0.3)
        if steth.health().chunks == 0:
            failures.append("stethoscope: no audio arrived; check the input device")


def expected_duration_s(options: RecordOptions) -> float:
    """How long the recording will probably take (for the disk estimate)."""
    if not options.motion:
        return options.duration_s or UNBOUNDED_RECORDING_S
    scan = 30.0 + SECONDS_PER_POSE * options.pose_count
    return min(scan, options.duration_s) if options.duration_s else scan


def _disk_check(
    pair: FramePair | None, options: RecordOptions, fps: int, failures: list[str]
) -> tuple[int, int]:
    per_pair = 2_500_000
    if pair is not None:
        per_pair = len(encode_depth(pair.depth_mm)) + len(
            encode_color(pair.color_bgr, options.jpeg_quality)
        )
    duration = expected_duration_s(options)
    frames = (
        fps * duration
        if options.keep_all_frames
        else options.frames_per_pose * max(options.pose_count, 1)
    )
    estimate = int(MARGIN * (per_pair * frames + SENSOR_BYTES_PER_S * duration)) + RESERVE_BYTES
    folder: Path = options.out_dir
    probe = folder
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if free < estimate:
        failures.append(
            f"disk: {free / 1e9:.1f} GB free at {probe}, the recording needs about "
            f"{estimate / 1e9:.1f} GB ({duration:.0f} s, {per_pair / 1e6:.2f} MB per frame pair); "
            "free space or choose another --out"
        )
    return estimate, free


def run_preflight(
    devices: RigDevices, rig: RigConfig, options: RecordOptions, failures: list[str]
) -> PreflightReport | None:
    """Run every check, appending failures; the report, or ``None`` if any check failed."""
    offset = _robot_checks(devices, options.motion, failures)
    pair = _camera_checks(devices, rig, failures)
    _sensor_checks(devices, failures)
    estimate, free = _disk_check(pair, options, rig.camera.fps, failures)
    if failures or pair is None:
        return None
    warnings = []
    if offset is not None:
        warnings.append(
            "the controller has a TCP offset; the recorded flange pose is corrected for it"
        )
    return PreflightReport(
        first_pair=pair,
        T_tool0_tcp=offset,
        estimated_bytes=estimate,
        free_bytes=free,
        warnings=warnings,
    )
