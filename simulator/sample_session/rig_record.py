"""The rig record and ``rig.toml`` attachment of a session recorded on the virtual rig.

A live recording takes both from the drivers: the serials and firmware each device reports and
the rig config pointed at the running simulator (``RigConfig.for_virtual_rig``). Offline there is
no running simulator, so the ready file it would write is composed from the ``SimConfig`` (the
configured ports and the servo's pseudo-terminal name) and handed to the same
``RigConfig.for_virtual_rig``; the device list is what each virtual device says about itself,
formatted by ``rig.description`` as the drivers' ``describe()`` formats it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Final

from rig.config import RigConfig
from rig.config_toml import rig_config_to_toml
from rig.description import (
    describe_camera,
    describe_daq,
    describe_netft,
    describe_rig,
    describe_robot,
    describe_servo,
    describe_stethoscope,
)
from rig.mightyzap.driver import ServoInfo
from rig.mightyzap.protocol import Register
from rig.ready_file import (
    CameraEndpoint,
    DaqEndpoint,
    NetFTEndpoint,
    ReadyFile,
    ServoEndpoint,
    SideChannelEndpoint,
    StethoscopeEndpoint,
    UrEndpoint,
)
from simulator.l515.server import virtual_device_info
from simulator.mightyzap.model import ServoModel
from simulator.netft.server import served_calibration

if TYPE_CHECKING:
    from formats.metadata import Calibration, RigDescription
    from simulator.config import SimConfig

SERVO_PTY: Final = "/dev/pts/virtual-servo"
"""Stands in for the pseudo-terminal ``auscult sim up`` would open for the servo."""


def _ready_file(config: SimConfig, calibration: Calibration, started_ns: int) -> ReadyFile:
    """What ``auscult sim up`` would announce for ``config`` (configured ports, no processes)."""
    host = config.host
    ur, cam = config.ur, config.camera
    major, minor, bugfix, build = ur.version
    return ReadyFile(
        host=host,
        pids={},
        started_wall_ns=started_ns,
        config=None,
        tick_hz=config.tick_hz,
        ur=UrEndpoint(
            host=host,
            rtde_port=ur.rtde_port,
            dashboard_port=ur.dashboard_port,
            script_port=ur.script_port,
            controller_version=f"{major}.{minor}.{bugfix}.{build}",
        ),
        netft=NetFTEndpoint(
            host=host, rdt_port=config.netft.rdt_port, http_port=config.netft.http_port
        ),
        servo=ServoEndpoint(
            port=SERVO_PTY, baud_rate=config.servo.baud_rate, servo_id=config.servo.servo_id
        ),
        daq=DaqEndpoint(host=host, port=config.daq.port, channel=0),
        stethoscope=StethoscopeEndpoint(
            host=host,
            port=config.stethoscope.port,
            sample_rate_hz=config.stethoscope.sample_rate_hz,
            chunk_frames=config.stethoscope.chunk_frames,
        ),
        camera=CameraEndpoint(
            endpoint=f"tcp://{host}:{cam.port}",
            serial=cam.serial,
            depth_resolution=cam.depth_resolution,
            color_resolution=cam.color_resolution,
            fps=cam.fps,
        ),
        side_channel=SideChannelEndpoint(host=host, port=config.side_channel_port),
        calibration=calibration,
    )


def virtual_rig_config(config: SimConfig, calibration: Calibration, started_ns: int) -> RigConfig:
    """The rig config a recorder would use on this virtual rig (the session's ``rig.toml``)."""
    return RigConfig.for_virtual_rig(_ready_file(config, calibration, started_ns))


def virtual_rig_toml(rig: RigConfig) -> str:
    """The ``rig.toml`` attachment text."""
    return rig_config_to_toml(
        rig, header="Rig config of the virtual rig (auscult sim session: no rig was running)."
    )


def virtual_rig_description(config: SimConfig, rig: RigConfig) -> RigDescription:
    """The rig record a recording on this virtual rig writes: each virtual device's answers.

    The values are what the drivers read from the running simulator (the dashboard's replies,
    the frame server's HELLO, the calibration page, the servo's registers), passed through the
    same ``rig.description`` functions as the drivers' ``describe()``.
    """
    ur = config.ur
    major, minor, bugfix, build = ur.version
    controller = {
        "polyscope_version": f"{major}.{minor}.{bugfix}.{build}",
        "serial": ur.serial_number,
        "robot_model": ur.robot_model,
    }
    servo = ServoModel(config.servo)
    registers = ServoInfo(
        servo_id=servo.servo_id,
        model_number=servo.register(Register.MODEL_NUMBER),
        firmware_version=servo.register(Register.FIRMWARE_VERSION),
        feedback_mode=servo.register(Register.FEEDBACK_MODE),
        short_stroke_limit_raw=servo.register(Register.SHORT_STROKE_LIMIT),
        long_stroke_limit_raw=servo.register(Register.LONG_STROKE_LIMIT),
    )
    return describe_rig(
        rig,
        (
            describe_robot(controller, rig.ur),
            describe_camera(virtual_device_info(config.camera.serial)),
            describe_netft(served_calibration(config.netft), rig.netft),
            describe_servo(registers, rig.servo),
            describe_daq(rig.daq),
            describe_stethoscope(rig.stethoscope),
        ),
    )
