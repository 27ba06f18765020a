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


def open_devices(rig: RigConfig, *, audio: bool) -> tuple[RigDevices | None, list[str]]:
    """Connect every device; ``(devices, [])`` or ``(None, one line per failure)``."""
    failures: list[str] = []
    opened: list[tuple[str, Device]] = []

    robot = UrRobot(replace(rig.ur, use_io=False))
    robot_info: dict[str, str] = {}
    try:
        robot.connect()
        opened.append(("robot", robot))
        robot_info = robot.controller_info()
    except AuscultError as err:
        failures.append(f"robot: {err}")

    camera = L515Camera(rig.camera)
    try:
        camera.connect()
        opened.append(("camera", camera))
    except AuscultError as err:
        failures.append(f"camera: {err}")

    netft = NetFTDriver(rig.netft)
    netft_calibration = None
    try:
        netft_calibration = netft.connect()
        opened.append(("netft", netft))
    except AuscultError as err:
        failures.append(f"F/T sensor: {err}")

    servo = MightyZap(rig.servo)
    servo_info = None
    try:
        servo_info = retry_on_timeout(servo.connect, what="servo")
        opened.append(("servo", servo))
    except AuscultError as err:
        failures.append(f"servo: {err}")

    spring = DistanceSensor(rig.daq)
    try:
        spring.connect()
        opened.append(("daq", spring))
        retry_on_timeout(spring.read, what="distance sensor")
    except AuscultError as err:
        failures.append(f"distance sensor (DAQ): {err}")

    stethoscope = None
    if audio:
        stethoscope = Stethoscope(rig.stethoscope)
        try:
            stethoscope.connect()
            opened.append(("stethoscope", stethoscope))
        except AuscultError as err:
            failures.append(f"stethoscope: {err}")

    if failures or netft_calibration is None or servo_info is None:
        for name, device in reversed(opened):
            with contextlib.suppress(AuscultError, OSError, RuntimeError):
                device.close()
            _log.debug("closed %s after a failed preflight", name)
        return None, failures
    return (
        RigDevices(
            robot=robot,
            camera=camera,
            netft=netft,
            netft_calibration=netft_calibration,
            servo=servo,
            servo_info=servo_info,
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
