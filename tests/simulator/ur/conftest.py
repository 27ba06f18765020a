"""One simulated UR controller process per test session, and ur_rtde clients connected to it."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import pytest
from virtual_rig import wait_until

from simulator.ur.config import UrSimConfig
from simulator.ur.process import SimulatorProcess

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path

HOME = list(UrSimConfig().initial_q)
UNLOCK_REFUSAL_S = 0.5
"""How long the session's simulator refuses to unlock a protective stop (its own time)."""


@pytest.fixture(scope="session")
def ur_sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimulatorProcess]:
    """The simulator, on a loopback address of its own (127.0.0.x from this process id)."""
    workdir: Path = tmp_path_factory.mktemp("ur-sim")
    # Unlocking is refused for 0.5 s after a protective stop (a real robot: 5 s); long enough
    # for a test to see the refusal even when this machine is busy.
    with SimulatorProcess.start(workdir=workdir, unlock_refusal_s=UNLOCK_REFUSAL_S) as sim:
        yield sim


@pytest.fixture(scope="module")
def clients(ur_sim: SimulatorProcess) -> Iterator[dict[str, Any]]:
    """Unmodified ur_rtde clients, shared by a module's tests (each connect costs ~0.5 s)."""
    import dashboard_client
    import rtde_control
    import rtde_io
    import rtde_receive

    host = ur_sim.host
    receive = rtde_receive.RTDEReceiveInterface(host)
    control = rtde_control.RTDEControlInterface(host)
    io = rtde_io.RTDEIOInterface(host)
    dashboard = dashboard_client.DashboardClient(host)
    dashboard.connect()
    yield {"receive": receive, "control": control, "io": io, "dashboard": dashboard}
    dashboard.disconnect()
    io.disconnect()
    control.stopScript()
    control.disconnect()
    receive.disconnect()


@pytest.fixture
def ur(clients: dict[str, Any], ur_sim: SimulatorProcess) -> dict[str, Any]:
    """The clients with the robot ready: no stop, script running, slider 100 %, at home."""
    receive, control, io, dashboard = (
        clients[k] for k in ("receive", "control", "io", "dashboard")
    )
    ur_sim.command("set_external_wrench", wrench=[0.0] * 6)
    if receive.isProtectiveStopped():
        # The unlock refusal window (0.5 s) is in the controller's time: the stop happened
        # before now, so 0.5 s more of its clock ends the window however busy this machine is.
        window_over = receive.getTimestamp() + UNLOCK_REFUSAL_S
        wait_until(lambda: receive.getTimestamp() >= window_over, 30.0, "the refusal window")
        dashboard.unlockProtectiveStop()
        wait_until(lambda: not receive.isProtectiveStopped(), 5.0, "the stop unlocked")
    io.setSpeedSlider(1.0)
    wait_until(lambda: receive.getTargetSpeedFraction() == 1.0, 5.0, "the speed slider at 1")
    if not control.isProgramRunning():
        assert control.reuploadScript()
        wait_until(control.isProgramRunning, 10.0, "the control script running")
    if max(abs(a - b) for a, b in zip(receive.getActualQ(), HOME, strict=True)) > 1e-9:
        assert control.moveJ(HOME, 3.0, 10.0, False)
    # The receive connection may be a package behind the control one: wait for "at rest".
    wait_until(lambda: max(abs(v) for v in receive.getActualQd()) == 0.0, 5.0, "at rest")
    return clients
