"""Contract with ur_rtde 1.6.5: what it asks the controller for, and what its script contains.

The simulated controller emulates exactly this client. If a ur_rtde upgrade changes a recipe,
a recipe count or the uploaded script's command ids, these tests fail and name the difference:
update ``simulator/ur/control_script.py`` (and this data) before trusting the simulator again.
The data below was recorded from the 1.6.5 wheel on the wire (``reference/ur_rtde_protocol.md``).
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

import pytest
from virtual_rig import wait_until

from simulator.ur.control_script import HANDLED_COMMANDS, REALTIME_COMMANDS

if TYPE_CHECKING:
    from simulator.ur.process import SimulatorProcess

UR_RTDE_VERSION = "1.6.5"

RECEIVE_OUTPUTS = [
    "timestamp", "target_q", "target_qd", "target_qdd", "target_current", "target_moment",
    "actual_q", "actual_qd", "actual_current", "joint_control_output", "actual_TCP_pose",
    "actual_TCP_speed", "actual_TCP_force", "target_TCP_pose", "target_TCP_speed",
    "actual_digital_input_bits", "joint_temperatures", "actual_execution_time", "robot_mode",
    "joint_mode", "safety_mode", "actual_tool_accelerometer", "speed_scaling",
    "target_speed_fraction", "actual_momentum", "actual_main_voltage", "actual_robot_voltage",
    "actual_robot_current", "actual_joint_voltage", "actual_digital_output_bits",
    "runtime_state", "standard_analog_input0", "standard_analog_input1",
    "standard_analog_output0", "standard_analog_output1", "robot_status_bits",
    "safety_status_bits", "ft_raw_wrench", "payload", "payload_cog", "payload_inertia",
    "output_int_register_2",
    *[f"output_int_register_{i}" for i in range(12, 20)],
    *[f"output_double_register_{i}" for i in range(12, 20)],
]  # fmt: skip
CONTROL_OUTPUTS = [
    "timestamp", "robot_status_bits", "safety_status_bits", "runtime_state",
    *[f"output_int_register_{i}" for i in range(3)],
    *[f"output_double_register_{i}" for i in range(6)],
]  # fmt: skip
# Input recipes in compact form: i<N> / d<N> are input int / double registers, a-b a range.
CONTROL_INPUTS = [
    "i0,d0-d7,i1", "i0,d0-d10", "i0-i7,d0-d17", "i0", "i0,d0-d8", "i0,d0-d5", "i0,d0-d3",
    "i0,d0", "i0-i1", "i0,d0-d13", "i0", "i0,d0-d11", "i0,d0-d7", "i0,d0-d13", "i0-i1",
    "i0,d0-d12", "i0-i6,d0-d5", "i0-i1,d0-d6", "i0,d0,i1", "i0,d0-d9", "i0,d0-d5,i1",
    "i0,d0-d17", "i0,external_force_torque",
]  # fmt: skip
IO_INPUTS = [
    "i23",
    "i23,standard_digital_output_mask,standard_digital_output",
    "i23,tool_digital_output_mask,tool_digital_output",
    "i23,speed_slider_mask,speed_slider_fraction",
    (
        "i23,standard_analog_output_mask,standard_analog_output_type,standard_analog_output_0,"
        "standard_analog_output_1"
    ),
    "i23,configurable_digital_output_mask,configurable_digital_output",
    "i23,i18", "i23,i19", "i23,i20", "i23,i21", "i23,i22",
    "i23,d18", "i23,d19", "i23,d20", "i23,d21", "i23,d22",
]  # fmt: skip
SCRIPT_COMMANDS = {
    0, 1, 2, 3, 4, 6, 7, 8, 9, 10, 11, 12, 15, 16, 17, 18, 19, 20, 21, 24, 25, 26, 27, 28,
    29, 30, 31, 33, 34, 35, 36, 37, 38, 39, 40, 41, 42, 43, 44, 45, 46, 47, 51, 52, 53, 54,
    56, 57, 58, 59, 60, 61, 62, 63, 64, 65, 66, 67, 68, 69, 70, 71, 254, 255,
}  # fmt: skip
SCRIPT_REALTIME = {24, 11, 9, 10, 6, 25, 26, 27, 38, 58, 66, 67, 68, 69, 70, 71}


def _expand(compact: str) -> list[str]:
    names = []
    for part in compact.split(","):
        m = re.fullmatch(r"([id])(\d+)(?:-[id](\d+))?", part)
        if m is None:
            names.append(part)
            continue
        kind = "int" if m.group(1) == "i" else "double"
        first = int(m.group(2))
        last = int(m.group(3)) if m.group(3) else first
        names += [f"input_{kind}_register_{k}" for k in range(first, last + 1)]
    return names


@pytest.fixture(scope="module")
def recorded(ur_sim: SimulatorProcess) -> dict[str, object]:
    """Connect each 1.6.5 client and read back what it set up, and the script it uploaded."""
    from importlib.metadata import version

    import rtde_control
    import rtde_io
    import rtde_receive

    assert version("ur_rtde") == UR_RTDE_VERSION, "update the recorded contract for this version"
    before = {c["client"] for c in ur_sim.command("recipes")["clients"]}
    receive = rtde_receive.RTDEReceiveInterface(ur_sim.host)
    control = rtde_control.RTDEControlInterface(ur_sim.host)
    io = rtde_io.RTDEIOInterface(ur_sim.host)
    try:
        clients = [c for c in ur_sim.command("recipes")["clients"] if c["client"] not in before]
        scripts = sorted((ur_sim.workdir / "scripts").glob("*.script"))
        script = scripts[-1].read_text()
    finally:
        io.disconnect()
        control.stopScript()
        control.disconnect()
        receive.disconnect()
    # Leave the simulator as found: these clients gone from its connected ones.
    mine = {c["client"] for c in clients}
    wait_until(
        lambda: not mine & {c["client"] for c in ur_sim.command("recipes")["clients"]},
        10.0,
        "the contract's clients disconnected",
    )
    return {"clients": sorted(clients, key=lambda c: c["client"]), "script": script}


def test_receive_interface_output_recipe(recorded: dict[str, object]) -> None:
    receive = recorded["clients"][0]  # type: ignore[index]
    assert len(receive["outputs"]) == 58
    assert receive["outputs"] == RECEIVE_OUTPUTS
    assert receive["output_hz"] == 500.0  # e-Series (major version > 3)
    assert receive["inputs"] == []


def test_control_interface_recipes(recorded: dict[str, object]) -> None:
    control = recorded["clients"][1]  # type: ignore[index]
    assert control["outputs"] == CONTROL_OUTPUTS  # 13 fields below controller 5.23
    assert len(control["inputs"]) == 23
    for i, (got, want) in enumerate(zip(control["inputs"], CONTROL_INPUTS, strict=True), 1):
        assert got == _expand(want), f"control input recipe {i} changed"


def test_io_interface_recipes(recorded: dict[str, object]) -> None:
    io = recorded["clients"][2]  # type: ignore[index]
    assert io["outputs"] == []  # never starts streaming
    assert len(io["inputs"]) == 16
    for i, (got, want) in enumerate(zip(io["inputs"], IO_INPUTS, strict=True), 1):
        assert got == _expand(want), f"io input recipe {i} changed"


def test_uploaded_script_command_ids(recorded: dict[str, object]) -> None:
    script = str(recorded["script"])
    assert script.startswith("def rtde_control():")
    ids = {int(n) for n in re.findall(r"cmd == (\d+)", script)}
    assert ids == SCRIPT_COMMANDS
    loop = script[script.index("# NODE_CONTROL_LOOP_BEGINS") :]
    realtime_line = next(line for line in loop.splitlines() if "or cmd ==" in line)
    assert {int(n) for n in re.findall(r"cmd == (\d+)", realtime_line)} == SCRIPT_REALTIME
    assert 'rtde_set_watchdog("input_int_register_0", watchdog_min_frequency, "stop")' in script


def test_emulation_matches_the_script() -> None:
    # The simulator treats exactly the script's real-time commands as real-time, and every
    # command it emulates exists in the script.
    assert set(REALTIME_COMMANDS) == SCRIPT_REALTIME
    assert HANDLED_COMMANDS <= SCRIPT_COMMANDS
