"""``auscult sim up`` as a process: two instances side by side, the contact-driven protective
stop, and Ctrl-C releasing everything (threads, sockets, pty, the camera processes).
"""

from __future__ import annotations

import socket
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pytest
from virtual_rig import HOME_Q, start_virtual_rig, wait_until
from world_poses import flange_for_tip, joints_for

from rig.config import RigConfig
from rig.errors import MotionError
from rig.ur.config import UrConfig
from rig.ur.driver import UrRobot
from simulator.ground_truth import ground_truth_from_dict
from simulator.ur.process import ports_free

if TYPE_CHECKING:
    from simulator.rig_process import VirtualRigProcess

SECOND_SIM_TOML = """\
[body]
front_edge_mm = 5.0           # starts faster; contact does not need a marker-fine mesh
[camera]
depth_resolution = [640, 480]
color_resolution = [960, 540]
[ur]
protective_stop_force_n = 10.0
unlock_refusal_s = 0.2
"""


def _alive(pid: int) -> bool:
    return (
        Path(f"/proc/{pid}").exists()
        and "zombie" not in Path(f"/proc/{pid}/status").read_text().lower()
    )


def _udp_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def _children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def test_a_second_instance_a_contact_stop_and_a_clean_ctrl_c(
    virtual_rig: VirtualRigProcess, tmp_path: Path
) -> None:
    second = start_virtual_rig(tmp_path, SECOND_SIM_TOML)
    ready = second.ready
    camera_pid = ready.pids["camera"]
    render_pids = _children(camera_pid)  # the camera's own render process
    try:
        assert second.host != virtual_rig.host
        config = RigConfig.for_virtual_rig(second.ready_file)
        assert config.camera.depth_resolution == (640, 480)
        first = virtual_rig.side.state()["robot"]["q"]
        site = ground_truth_from_dict(second.side.ground_truth()).site("mitral")
        steth = config.calibration.T_tool0_stethoscope
        with UrRobot(UrConfig(host=second.host, use_io=False)) as robot:
            robot.move_j_and_wait(
                joints_for(flange_for_tip(site.position, site.normal, 0.01, steth))
            )
            # The first instance's robot did not move: two independent rigs.
            np.testing.assert_allclose(virtual_rig.side.state()["robot"]["q"], first, atol=1e-9)
            assert not np.allclose(robot.joints(), HOME_Q, atol=1e-3)
            # Aiming 25 mm into the chest (~17 N of springs in series with tissue, +-3 N of
            # breathing): past ~14 mm the force exceeds this controller's 10 N limit, and the
            # contact itself protective-stops the robot on the way in.
            pressed = flange_for_tip(site.position, site.normal, -0.025, steth)
            with pytest.raises(MotionError):
                robot.move_l_and_wait(pressed, speed=0.02)
            # The control interface saw the program stop; the receive interface's next package
            # brings the safety mode.
            wait_until(robot.is_protective_stopped, 1.0, "the protective stop through ur_rtde")
            contact = second.side.state()["contact"]["force_n"]
            assert contact > 10.0
            assert float(np.linalg.norm(robot.tcp_force()[:3])) == pytest.approx(contact, abs=0.5)
            robot.close()
    finally:
        code = second.stop()
    assert code == 0
    # Everything let go: the ready file, the processes, every port, the pty.
    assert not second.ready_file.exists()
    for pid in (second.pid, camera_pid, *render_pids):
        assert not _alive(pid), f"process {pid} outlived sim up"
    assert ports_free(second.host)
    for port in (ready.daq.port, ready.stethoscope.port, ready.side_channel.port, 50515):
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((second.host, port))
    assert _udp_free(second.host, ready.netft.rdt_port)
    assert not Path(ready.servo.port).exists()
    assert "virtual rig stopped: tick" in second.log_file.read_text()
    # The session's rig is untouched.
    assert virtual_rig.side.call("ping")["ok"]
