"""The rig's drivers, opened together for one recording, and what each says about itself.

:func:`open_devices` tries *every* device even when one fails, so the preflight can list all
problems at once (one line each, saying what to fix), and closes what it opened when anything
failed. :meth:`RigDevices.describe` collects what the drivers read from the hardware (models,
serials, firmware, calibration constants) for the session's rig record (``rig.description``).

The UR connection is opened without the RTDE IO interface: the recorder needs no speed slider,
and ur_rtde 1.6.5's IO client aborts the process from its destructor once the controller has
dropped the connection, which would turn a recoverable RTDE loss into a crash.
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, TypeVar

from formats.errors import AuscultError
from rig.daq.driver import DistanceSensor
from rig.errors import DeviceTimeoutError
from rig.l515.driver import L515Camera
from rig.mightyzap.driver import MightyZap
from rig.netft.driver import NetFTDriver
from rig.stethoscope.driver import Stethoscope
from rig.ur.driver import UrRobot

if TYPE_CHECKING:
    from collections.abc import Callable

    from formats.metadata import DeviceInfo
    from rig.config import RigConfig
    from rig.device import Device
    from rig.mightyzap.driver import ServoInfo
    from rig.netft.calibration import Calibration as NetFTCalibration

_log = logging.getLogger(__name__)
T = TypeVar("T")


@dataclass
class RigDevices:
    """Every driver of the rig, connected (the stethoscope only when audio is recorded)."""

    robot: UrRobot
    camera: L515Camera
    netft: NetFTDriver
    netft_calibration: NetFTCalibration
    servo: MightyZap
    servo_info: ServoInfo
    spring: DistanceSensor
    stethoscope: Stethoscope | None
    robot_info: dict[str, str]

    def connected(self) -> tuple[Device, ...]:
        """Every connected driver, the arm first."""
        devices: tuple[Device, ...] = (self.robot, self.camera, self.netft, self.servo, self.spring)
        return devices if self.stethoscope is None else (*devices, self.stethoscope)

    def describe(self) -> tuple[DeviceInfo, ...]:
        """What each driver read from its device, for ``rig.description.describe_rig``."""
        return tuple(device.describe() for device in self.connected())

    def close(self) -> None:
        """Close every driver (best effort, each on its own), the arm last."""
        for device in reversed(self.connected()):
            try:
                device.close()
            except (AuscultError, OSError, RuntimeError) as err:
                _log.warning("closing %s: %s", type(device).__name__, err)


@dataclass(frozen=True)
class _Step:
    """One device of the preflight: how to connect it, and what to ask it once connected."""

    label: str
    device: Device
    connect: Callable[[], object]
    check: Callable[[], object] | None = None


def _connect_each(steps: list[_Step]) -> tuple[list[Device], list[str]]:
    """Connect (and check) every device, whatever fails; the connected ones and the failures."""
    opened: list[Device] = []
    failures: list[str] = []
    for step in steps:
        try:
            step.connect()
        except AuscultError as err:
            failures.append(f"{step.label}: {err}")
            continue
        opened.append(step.device)
        try:
            if step.check is not None:
                step.check()
        except AuscultError as err:
            failures.append(f"{step.label}: {err}")
    return opened, failures


def open_devices(rig: RigConfig, *, audio: bool) -> tuple[RigDevices | None, list[str]]:
    """Connect every device; ``(devices, [])`` or ``(None, one line per failure)``."""
    robot = UrRobot(replace(rig.ur, use_io=False))
    camera = L515Camera(rig.camera)
    netft = NetFTDriver(rig.netft)
    servo = MightyZap(rig.servo)
    spring = DistanceSensor(rig.daq)
    stethoscope = Stethoscope(rig.stethoscope) if audio else None
    robot_info: dict[str, str] = {}
    steps = [
        _Step("robot", robot, robot.connect, lambda: robot_info.update(robot.controller_info())),
        _Step("camera", camera, camera.connect),
        _Step("F/T sensor", netft, netft.connect),
        _Step("servo", servo, lambda: retry_on_timeout(servo.connect, what="servo")),
        _Step(
            "distance sensor (DAQ)",
            spring,
            spring.connect,
            lambda: retry_on_timeout(spring.read, what="distance sensor"),
        ),
    ]
    if stethoscope is not None:
        steps.append(_Step("stethoscope", stethoscope, stethoscope.connect))
    opened, failures = _connect_each(steps)
    if failures:
        for device in reversed(opened):
            with contextlib.suppress(AuscultError, OSError, RuntimeError):
                device.close()
            _log.debug("closed %s after a failed preflight", type(device).__name__)
        return None, failures
    return (
        RigDevices(
            robot=robot,
            camera=camera,
            netft=netft,
            netft_calibration=netft.calibration,
            servo=servo,
            servo_info=servo.info,
            spring=spring,
            stethoscope=stethoscope,
            robot_info=robot_info,
        ),
        [],
    )


def retry_on_timeout(call: Callable[[], T], *, what: str, attempts: int = 3) -> T:
    """``call()``, tried again after a timeout (a serial or TCP answer that came too late).

    A real bus drops a reply now and then, and a busy host answers late; a device that does
    not answer three times in a row is a preflight failure.
    """
    for attempt in range(1, attempts + 1):
        try:
            return call()
        except DeviceTimeoutError as err:
            if attempt == attempts:
                raise
            _log.info("%s: %s; trying again (%d/%d)", what, err, attempt, attempts)
            time.sleep(0.2)
    raise AssertionError  # unreachable: the loop returns or raises
