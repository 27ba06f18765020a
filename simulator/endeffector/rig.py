"""The end-effector's devices as one component: servo (pty), F/T (UDP+HTTP), DAQ, stethoscope.

``EndEffectorRig`` wires the physics to the device servers so that every server reports the
same contact: the F/T server's wrench source is the physics' wrench, the DAQ serves the distance
sensor's voltage, the servo server and the physics share one ``ServoModel``, and each tick hands
the contact force to the stethoscope model. The world (``auscult sim up``) owns the clock and
calls :meth:`EndEffectorRig.tick` at 500 Hz with what it knows: where the body surface is along
the tool axis, what the stethoscope hears where it touches, and the gravity direction in the
sensor frame.
It feeds ``state.tool_force_n`` to the UR simulator's external-wrench hook, so the robot's
protective stop sees this same force. Run on its own, ``python -m simulator.endeffector`` ticks
it against a fixed (optionally breathing) surface.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from simulator.daq.server import DaqServer
from simulator.endeffector.physics import EndEffectorModel
from simulator.mightyzap.model import ServoModel
from simulator.mightyzap.server import MightyZapServer
from simulator.netft.server import NetFTServer
from simulator.server_base import ServerBase, Serving
from simulator.stethoscope.listening import SILENT
from simulator.stethoscope.model import StethoscopeModel
from simulator.stethoscope.server import StethoscopeServer

if TYPE_CHECKING:
    from pathlib import Path

    import numpy as np
    import numpy.typing as npt

    from simulator.daq.config import DaqSimConfig
    from simulator.endeffector.config import EndEffectorConfig
    from simulator.endeffector.physics import EndEffectorState
    from simulator.mightyzap.config import MightyZapSimConfig
    from simulator.netft.config import NetFTSimConfig
    from simulator.stethoscope.config import StethoscopeSimConfig
    from simulator.stethoscope.listening import Listening

DISTANCE_CHANNEL = 0
"""DAQ channel that carries the distance sensor."""


class EndEffectorRig(Serving):
    """Physics plus the four device servers; start it, tick it, stop it."""

    def __init__(
        self,
        *,
        physics: EndEffectorConfig,
        servo: MightyZapSimConfig,
        netft: NetFTSimConfig,
        daq: DaqSimConfig,
        stethoscope: StethoscopeSimConfig,
        servo_link: Path | None = None,
    ) -> None:
        self.servo_model = ServoModel(servo)
        self.physics = EndEffectorModel(physics, self.servo_model)
        self.stethoscope_model = StethoscopeModel(stethoscope)
        self.netft = NetFTServer(netft, self.physics.wrench)
        self.servo_server = MightyZapServer(self.servo_model, link=servo_link)
        self.daq = DaqServer(daq, {DISTANCE_CHANNEL: self.physics.sensor_volts})
        self.stethoscope = StethoscopeServer(self.stethoscope_model)
        self._started: list[ServerBase] = []

    def start(self) -> None:
        """Start every server; on failure, stop the ones already started."""
        try:
            for server in (self.servo_server, self.netft, self.daq, self.stethoscope):
                server.start()
                self._started.append(server)
        except BaseException:
            self.stop()
            raise

    def stop(self) -> None:
        """Stop every server that was started, in reverse order."""
        while self._started:
            self._started.pop().stop()

    def tick(
        self,
        dt_s: float,
        free_gap_m: float,
        *,
        listening: Listening = SILENT,
        gravity_netft: npt.NDArray[np.float64] | None = None,
    ) -> EndEffectorState:
        """One world tick: servo motion, contact, and the stethoscope's inputs."""
        state = self.physics.step(dt_s, free_gap_m, gravity_netft=gravity_netft)
        self.stethoscope_model.set_contact(state.contact_force_n, listening)
        return state

    def endpoints(self) -> dict[str, dict[str, str | int]]:
        """Where each device listens, for the ready file the drivers' configs are made from."""
        return {
            "netft": self.netft.endpoints(),
            "servo": self.servo_server.endpoints(),
            "daq": self.daq.endpoints(),
            "stethoscope": self.stethoscope.endpoints(),
        }
