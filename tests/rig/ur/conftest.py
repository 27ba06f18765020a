"""A simulated UR controller process for the driver tests, and a connected driver."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest
from virtual_rig import wait_until

from rig.ur.config import UrConfig
from rig.ur.driver import UrRobot
from simulator.ur.config import UrSimConfig
from simulator.ur.process import SimulatorProcess

if TYPE_CHECKING:
    from collections.abc import Iterator

HOME = np.array(UrSimConfig().initial_q)


@pytest.fixture(scope="session")
def ur_sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimulatorProcess]:
    """The simulator on a loopback address of its own (127.0.0.x derived from this process)."""
    # Unlocking is refused for 0.6 s after a protective stop (a real robot: 5 s), so recovery
    # always has to retry through a refusal.
    workdir = tmp_path_factory.mktemp("ur-driver-sim")
    with SimulatorProcess.start(workdir=workdir, unlock_refusal_s=0.6) as sim:
        yield sim


@pytest.fixture(scope="module")
def connected(ur_sim: SimulatorProcess) -> Iterator[UrRobot]:
    """One driver connection per module (connecting costs about half a second)."""
    with UrRobot(UrConfig(host=ur_sim.host, recovery_timeout_s=3.0)) as robot:
        yield robot


@pytest.fixture
def robot(connected: UrRobot, ur_sim: SimulatorProcess) -> UrRobot:
    """The driver with the robot ready: no stop, script running, slider 100 %, at home."""
    ur_sim.command("set_external_wrench", wrench=[0.0] * 6)
    if connected.is_protective_stopped():
        connected.recover_from_protective_stop()
    connected.set_speed_slider(1.0)
    if not connected.is_program_running():
        connected.restart_program()
    wait_until(connected.is_program_running, 5.0, "the control script running")
    if np.abs(connected.joints() - HOME).max() > 1e-9:
        connected.move_j_and_wait(HOME, speed=1.05, acceleration=1.4)
    return connected
