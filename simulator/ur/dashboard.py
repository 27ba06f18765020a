"""The dashboard server (port 29999): one text line per request, one per reply.

Replies are those of a PolyScope 5 controller where ``ur_rtde``'s ``DashboardClient`` checks
them (``Stopped``, ``Starting program``, ``Pausing program``, ``Protective stop releasing``,
``Loading program: ...``, the version string with four dotted numbers, a digits-only serial);
elsewhere they follow UR's dashboard server documentation.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from rig.ur.states import RuntimeState, SafetyMode
from simulator.ur.tcp import TcpListener

if TYPE_CHECKING:
    import socket
    from collections.abc import Callable

    from simulator.ur.model import RobotModel

_log = logging.getLogger(__name__)
GREETING = "Connected: Universal Robots Dashboard Server"


class DashboardServer:
    """Serves the dashboard protocol for a :class:`~simulator.ur.model.RobotModel`."""

    def __init__(self, model: RobotModel, host: str, port: int) -> None:
        self.model = model
        self.loaded_program = ""
        self.commands: list[str] = []
        self._exact: dict[str, Callable[[], str]] = {
            "PolyscopeVersion": lambda: model.config.polyscope_version,
            "version": lambda: ".".join(str(v) for v in model.config.version),
            "get serial number": lambda: model.config.serial_number,
            "get robot model": lambda: model.config.robot_model,
            "is in remote control": lambda: "true",
            "robotmode": lambda: f"Robotmode: {model.robot_mode.name}",
            "safetymode": lambda: f"Safetymode: {model.safety_mode.name}",
            "safetystatus": lambda: f"Safetystatus: {model.safety_mode.name}",
            "programState": model.program_state_text,
            "running": lambda: (
                f"Program running: {str(model.runtime_state == RuntimeState.PLAYING).lower()}"
            ),
            "play": self._play,
            "pause": self._pause,
            "stop": self._stop,
            "unlock protective stop": lambda: model.unlock_protective_stop()[1],
            "close safety popup": lambda: "closing safety popup",
            "close popup": lambda: "closing popup",
            "power on": self._power_on,
            "power off": self._power_off,
            "brake release": self._brake_release,
            "restart safety": self._restart_safety,
            "get loaded program": self._loaded,
            "isProgramSaved": lambda: f"true {self.loaded_program or '<unnamed>'}",
            "get operational mode": lambda: "NONE",
            "clear operational mode": lambda: "No longer controlling the operational mode.",
            "shutdown": lambda: "Shutting down",
            "quit": lambda: "Disconnected",
        }
        self._prefixed: dict[str, Callable[[str], str]] = {
            "load ": self._load,
            "popup ": lambda _: "showing popup",
            "addToLog ": lambda _: "Added log message",
            "setUserRole ": lambda role: f"Setting user role: {role}",
            "set operational mode ": lambda mode: f"Operational mode '{mode}' is set",
        }
        self._listener = TcpListener("dashboard", host, port, self._serve)
        self.address = self._listener.address
        model.add_connection_dropper(self._listener.drop)

    def _serve(self, sock: socket.socket, client_id: int) -> None:
        del client_id
        sock.sendall((GREETING + "\n").encode())
        reader = sock.makefile("rb")
        for raw in reader:
            line = raw.decode("utf-8", "replace").strip()
            if not line:
                continue
            reply = self.reply(line)
            sock.sendall((reply + "\n").encode())
            if line == "quit":
                return

    def reply(self, line: str) -> str:
        """The reply to one request line."""
        self.commands.append(line)
        del self.commands[:-500]
        handler = self._exact.get(line)
        if handler is not None:
            return handler()
        for prefix, prefixed in self._prefixed.items():
            if line.startswith(prefix):
                return prefixed(line[len(prefix) :].strip())
        _log.info("dashboard: unknown command %r", line)
        return f"could not understand: '{line}'"

    def _play(self) -> str:
        return "Starting program" if self.model.play_program() else "Failed to execute: play"

    def _pause(self) -> str:
        return "Pausing program" if self.model.pause_program() else "Failed to execute: pause"

    def _stop(self) -> str:
        self.model.stop_program("dashboard stop")
        return "Stopped"

    def _power_on(self) -> str:
        self.model.power_on()
        return "Powering on"

    def _power_off(self) -> str:
        self.model.power_off()
        return "Powering off"

    def _brake_release(self) -> str:
        self.model.brake_release()
        return "Brake releasing"

    def _restart_safety(self) -> str:
        model = self.model
        with model.lock:
            if model.safety_mode in (SafetyMode.FAULT, SafetyMode.VIOLATION):
                model.safety_mode = SafetyMode.NORMAL
        return "Restarting safety"

    def _load(self, name: str) -> str:
        self.loaded_program = name
        return f"Loading program: {name}"

    def _loaded(self) -> str:
        if not self.loaded_program:
            return "No program loaded"
        return f"Loaded program: {self.loaded_program}"

    def close(self) -> None:
        """Stop serving."""
        self._listener.stop()
