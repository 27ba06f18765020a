"""``auscult sim up`` as the session's virtual rig: the ready file, and every device answering
its real client (ur_rtde through our UR driver, our RDT client and pynetft, pyserial on the pty,
the DAQ and stethoscope virtual backends, pyrealsense2's software device over the frame channel).
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from virtual_rig import HOME_Q, TEST_SIM_TOML, restore_rig, wait_until

from rig.config import RigConfig
from rig.daq.driver import DistanceSensor
from rig.description import describe_rig
from rig.l515.driver import L515Camera
from rig.mightyzap.driver import MightyZap
from rig.netft.driver import NetFTDriver
from rig.ready_file import ReadyFile
from rig.stethoscope.driver import Stethoscope
from rig.ur.driver import UrRobot
from simulator.config import SimConfig
from simulator.sample_session.rig_record import virtual_rig_description

if TYPE_CHECKING:
    from formats.metadata import DeviceInfo
    from simulator.rig_process import VirtualRigProcess

REPO = Path(__file__).resolve().parents[2]


def test_the_ready_file_lists_every_server(virtual_rig: VirtualRigProcess) -> None:
    on_disk = json.loads(virtual_rig.ready_file.read_text())
    ready = ReadyFile.from_dict(on_disk)
    assert ready == virtual_rig.ready
    assert on_disk["schema"] == "auscult-virtual-rig"
    host = ready.host
    assert host.startswith("127.0.0.")
    # ur_rtde cannot change these ports: each instance has its own address instead.
    assert (ready.ur.rtde_port, ready.ur.dashboard_port, ready.ur.script_port) == (
        30004,
        29999,
        30003,
    )
    assert ready.ur.controller_version.startswith("5.15.")
    for ends in (ready.ur, ready.netft, ready.daq, ready.stethoscope, ready.side_channel):
        assert ends.host == host
    assert ready.camera.endpoint == f"tcp://{host}:50515"
    assert Path(ready.servo.port).exists()
    assert ready.pids["main"] == virtual_rig.pid
    assert ready.pids["camera"] != virtual_rig.pid
    # The nominal calibration, not the true one (only the side channel knows that).
    gt = virtual_rig.side.ground_truth()
    nominal = np.array(gt["virtual_rig"]["T_tool0_camera_nominal"])
    np.testing.assert_allclose(ready.calibration.T_tool0_camera, nominal, atol=1e-15)
    assert not np.allclose(np.array(gt["T_tool0_camera"]), nominal, atol=1e-4)


def test_the_rig_config_differs_from_a_real_one_only_in_the_endpoints(
    virtual_rig: VirtualRigProcess,
) -> None:
    real = RigConfig.load(REPO / "examples" / "rig.toml")
    virtual = RigConfig.for_virtual_rig(virtual_rig.ready_file, template=real)
    ready = virtual_rig.ready
    assert virtual.ur == replace(real.ur, host=ready.ur.host)
    assert virtual.netft == replace(
        real.netft,
        host=ready.netft.host,
        rdt_port=ready.netft.rdt_port,
        http_port=ready.netft.http_port,
    )
    assert virtual.servo == replace(real.servo, port=ready.servo.port)
    assert virtual.camera == replace(
        real.camera, backend="virtual", endpoint=ready.camera.endpoint, serial=ready.camera.serial
    )
    assert virtual.daq == replace(
        real.daq, backend="virtual", host=ready.daq.host, port=ready.daq.port
    )
    assert virtual.stethoscope == replace(
        real.stethoscope,
        backend="virtual",
        host=ready.stethoscope.host,
        port=ready.stethoscope.port,
    )
    assert virtual.calibration == real.calibration
    assert virtual.safety == real.safety
    assert virtual.name == real.name


def test_every_device_answers_its_real_client(
    virtual_rig: VirtualRigProcess, virtual_rig_config: RigConfig
) -> None:
    cfg = virtual_rig_config
    infos: list[DeviceInfo] = []
    with UrRobot(cfg.ur) as robot:
        infos.append(robot.describe())
        assert robot.is_connected
        restore_rig(virtual_rig, robot)  # earlier tests may have moved it; home is a joint move
        np.testing.assert_allclose(robot.joints(), HOME_Q, atol=1e-6)
    with NetFTDriver(cfg.netft) as ft:
        infos.append(ft.describe())
        assert ft.calibration.counts_per_force == 1_000_000.0  # from the HTTP page
        sample = ft.wait_for_sample(2.0, after_seq=ft.start_streaming())
        # Nothing touches the stethoscope: the F/T reads the payload's weight (0.35 kg) along
        # +z with the tool pointing down, plus bias drift (0.1 N sd) and noise.
        assert sample.wrench[2] == pytest.approx(0.35 * 9.80665, abs=0.5)
    with MightyZap(cfg.servo) as servo:
        infos.append(servo.describe())
        servo.set_force(enabled=True)
        servo.set_goal_raw(2048)  # the reference position: 13.5 mm
        wait_until(lambda: abs(servo.present_raw() - 2048) <= 2, what="servo at its reference")
        assert servo.present_mm() == pytest.approx(13.5, abs=0.05)
        truth = virtual_rig.side.state()["servo"]["position_mm"]
        assert truth == pytest.approx(13.5, abs=0.05)
    with DistanceSensor(cfg.daq) as distance:
        infos.append(distance.describe())
        reading = distance.read()
        assert reading.in_range
        assert reading.compression_m == pytest.approx(0.0, abs=1e-4)  # springs at rest
    with Stethoscope(cfg.stethoscope) as steth:
        infos.append(steth.describe())
        chunk = steth.read()
        assert chunk.samples.dtype == np.int16
    with L515Camera(cfg.camera) as camera:
        pair = camera.read(timeout_s=10.0)
        info = camera.identity
        infos.append(camera.describe())
    assert info.serial == virtual_rig.ready.camera.serial
    assert pair.depth_mm.shape == (768, 1024)
    assert pair.color_bgr.shape == (720, 1280, 3)
    assert (pair.depth_mm > 0).mean() > 0.5  # most pixels see the chest or the bed
    assert virtual_rig.side.call("ping") == {"ok": True}
    # A sample session written offline carries the rig record these drivers wrote.
    sim_config = SimConfig.from_toml(tomllib.loads(TEST_SIM_TOML))
    assert describe_rig(cfg, infos).devices == virtual_rig_description(sim_config, cfg).devices


def test_the_side_channel_answers_errors_without_closing(virtual_rig: VirtualRigProcess) -> None:
    from simulator.errors import SimulationError

    with pytest.raises(SimulationError, match="unknown side-channel command"):
        virtual_rig.side.call("explode")
    with pytest.raises(SimulationError, match="duration_s"):
        virtual_rig.side.call("netft_dropout", duration_s=-1)
    assert "patient_shift" in virtual_rig.side.call("help")["commands"]
    state = virtual_rig.side.state()
    assert state["tick"]["target_hz"] == 500.0
    assert state["robot"]["safety_mode"] == "NORMAL"
