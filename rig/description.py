"""The rig record (``auscult.rig``): every device as its driver read it, formatted one way.

The recorder, the replay and the offline sample sessions all write this record. Each driver's
``describe()`` calls the ``describe_*`` function of its kind here with what it read from the
device (the controller's dashboard answers, the camera's identity, the F/T calibration page,
the servo's registers) and its config; the sample-session generator calls the same functions
with what the virtual devices would report, so a sample session and a live recording on the
virtual rig carry the same record. Floats are written with ``repr`` (the shortest text that
reads back as the same float) so a record survives a round trip exactly; the camera's depth
unit, a C ``float`` in librealsense, as the shortest text of that float32.

:func:`describe_rig` puts the entries in one order and adds the distance sensor, which has no
driver of its own: the DAQ reads it, and the config holds its calibration.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Final

import numpy as np

from formats.metadata import DeviceInfo, DeviceRole, RigDescription

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping

    from rig.config import RigConfig
    from rig.daq.config import DaqConfig
    from rig.l515.frames import CameraIdentity
    from rig.mightyzap.config import MightyZapConfig
    from rig.mightyzap.driver import ServoInfo
    from rig.netft.calibration import Calibration
    from rig.netft.config import NetFTConfig
    from rig.stethoscope.config import StethoscopeConfig
    from rig.ur.config import UrConfig

ROLE_ORDER: Final = (
    DeviceRole.ROBOT,
    DeviceRole.CAMERA,
    DeviceRole.FORCE_TORQUE,
    DeviceRole.SERVO,
    DeviceRole.DAQ,
    DeviceRole.DISTANCE_SENSOR,
    DeviceRole.STETHOSCOPE,
)
"""The order of the record's entries, whatever order the devices were opened in."""


def _robot_model(info: Mapping[str, str]) -> str:
    model = info.get("robot_model", "UR")
    version = info.get("polyscope_version", "")
    # The dashboard of an e-Series (PolyScope 5) answers "UR5" for a UR5e.
    if version[:1].isdigit() and int(version.split(".")[0]) >= 5 and not model.endswith("e"):
        return f"{model}e"
    return model


def describe_robot(info: Mapping[str, str], config: UrConfig) -> DeviceInfo:
    """The arm, from the dashboard's answers (``UrConnection.controller_info``)."""
    version = info.get("polyscope_version", "")
    return DeviceInfo(
        role=DeviceRole.ROBOT,
        model=_robot_model(info),
        serial=info.get("serial", ""),
        firmware=".".join(version.split(".")[:3]),
        properties={
            "controller_version": version,
            "robot_model": info.get("robot_model", ""),
            "host": config.host,
        },
    )


def describe_camera(identity: CameraIdentity) -> DeviceInfo:
    """The camera, as the device (or the virtual rig's frame server) identifies itself."""
    return DeviceInfo(
        role=DeviceRole.CAMERA,
        model=identity.name,
        serial=identity.serial,
        firmware=identity.firmware,
        properties={
            # librealsense reports the depth scale as a C float: its shortest float32 text.
            "depth_units_m": str(np.float32(identity.depth_units_m)),
            "backend": identity.backend,
            "product_line": identity.product_line,
        },
    )


def describe_netft(calibration: Calibration, config: NetFTConfig) -> DeviceInfo:
    """The F/T sensor, from its calibration page (or the config's override of it)."""
    return DeviceInfo(
        role=DeviceRole.FORCE_TORQUE,
        model=calibration.product_name or "ATI Net F/T",
        serial=calibration.serial,
        firmware=calibration.firmware,
        properties={
            "counts_per_force": repr(calibration.counts_per_force),
            "counts_per_torque": repr(calibration.counts_per_torque),
            "force_units": calibration.force_unit,
            "torque_units": calibration.torque_unit,
            "rdt_rate_hz": "" if calibration.rdt_rate_hz is None else str(calibration.rdt_rate_hz),
            "calibration_from": "config override" if config.has_calibration_override else "device",
            "host": config.host,
        },
    )


def describe_servo(info: ServoInfo, config: MightyZapConfig) -> DeviceInfo:
    """The spring servo, from the registers read when it was opened."""
    return DeviceInfo(
        role=DeviceRole.SERVO,
        model=f"MightyZap 0x{info.model_number:04X}",
        firmware=str(info.firmware_version),
        properties={
            "servo_id": str(info.servo_id),
            "stroke_m": repr(config.stroke_mm / 1000.0),
            "feedback_mode": str(info.feedback_mode),
            "stroke_limits_raw": f"{info.short_stroke_limit_raw}..{info.long_stroke_limit_raw}",
            "port": config.port,
        },
    )


def describe_daq(config: DaqConfig) -> DeviceInfo:
    """The DAQ that reads the distance sensor (its sampling is the config's)."""
    virtual = config.backend == "virtual"
    return DeviceInfo(
        role=DeviceRole.DAQ,
        model="virtual DAQ" if virtual else "Digilent Analog Discovery 2",
        serial=config.device_serial,
        properties={
            "device": f"{config.host}:{config.port}" if virtual else config.backend,
            "channel": str(config.channel),
            "range_v": repr(config.range_v),
            "samples_per_read": str(config.samples_per_read),
            "sample_rate_hz": repr(config.sample_rate_hz),
        },
    )


def describe_distance_sensor(config: DaqConfig) -> DeviceInfo:
    """The optical distance sensor behind the DAQ, with the calibration the config gives it."""
    return DeviceInfo(
        role=DeviceRole.DISTANCE_SENSOR,
        model="Omron ZX-LD100L",
        properties={
            "volts_to_m": repr(config.mm_per_volt / 1000.0),
            "zero_compression_distance_mm": repr(config.zero_compression_distance_mm),
        },
    )


def describe_stethoscope(config: StethoscopeConfig) -> DeviceInfo:
    """The stethoscope's audio input."""
    return DeviceInfo(
        role=DeviceRole.STETHOSCOPE,
        model=f"stethoscope ({config.backend})",
        properties={"sample_rate_hz": str(config.sample_rate_hz)},
    )


def describe_rig(config: RigConfig, infos: Iterable[DeviceInfo]) -> RigDescription:
    """The rig record from the devices' ``describe()``, in :data:`ROLE_ORDER`.

    The distance sensor is added whenever the DAQ is among ``infos``; a role given twice keeps
    both entries (a rig with two of a kind), in the order given.
    """
    entries = list(infos)
    if any(e.role == DeviceRole.DAQ for e in entries) and not any(
        e.role == DeviceRole.DISTANCE_SENSOR for e in entries
    ):
        entries.append(describe_distance_sensor(config.daq))
    rank: dict[str, int] = {str(role): i for i, role in enumerate(ROLE_ORDER)}
    entries.sort(key=lambda e: rank.get(e.role, len(rank)))
    return RigDescription(name=config.name, devices=tuple(entries))
