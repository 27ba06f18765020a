"""The RTDE server (port 30004) of the simulated controller, for the unmodified ur_rtde client.

What the client's way of reading imposes (``reference/ur_rtde_protocol.md``):

* exactly one reply per request, matched by type, and never a ``U`` or ``M`` before the reply
  to ``S`` (the client would wait 5 s and give up);
* the answer to ``P`` even though nothing streams (RTDEIOInterface.disconnect blocks on it);
* input recipe ids 1..N per connection in the order the ``I`` requests arrive, registers that
  keep their value between packages, and ``IN_USE`` for an input another connection owns;
* data at the tick rate (or the requested lower rate) without ever stalling: a client that
  stops reading loses packages rather than holding up the controller's tick.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from rig.ur import rtde_codec as codec
from rig.ur.rtde_codec import MessageType, Recipe
from simulator.ur.tcp import TcpListener

if TYPE_CHECKING:
    from rig.ur.rtde_codec import Value
    from simulator.ur.model import RobotModel

_log = logging.getLogger(__name__)
_MAX_PENDING = 1 << 16
"""Bytes of unsent data kept for a slow client before packages are dropped instead."""


@dataclass
class _Client:
    client_id: int
    sock: socket.socket
    send_lock: threading.Lock = field(default_factory=threading.Lock)
    output: Recipe | None = None
    output_fields: list[tuple[str, int]] = field(default_factory=list)
    decimation: int = 1
    inputs: list[Recipe] = field(default_factory=list)
    streaming: bool = False
    pending: bytes = b""
    ticks: int = 0
    sent: int = 0
    dropped: int = 0


class RtdeServer:
    """Serves RTDE on ``(host, port)`` from a :class:`~simulator.ur.model.RobotModel`."""

    def __init__(self, model: RobotModel, host: str, port: int) -> None:
        self.model = model
        self._clients: dict[int, _Client] = {}
        self._claims: dict[str, int] = {}
        self._lock = threading.Lock()
        self._tick_hz = model.config.tick_hz
        self._listener = TcpListener("rtde", host, port, self._serve)
        self.address = self._listener.address
        model.add_connection_dropper(self._listener.drop)

    # --- per-connection reader --------------------------------------------------------------

    def _serve(self, sock: socket.socket, client_id: int) -> None:
        client = _Client(client_id=client_id, sock=sock)
        with self._lock:
            self._clients[client_id] = client
        buffer = b""
        try:
            while True:
                chunk = sock.recv(65536)
                if not chunk:
                    return
                buffer += chunk
                messages, buffer = codec.split_messages(buffer)
                for kind, payload in messages:
                    self._handle(client, kind, payload)
        except codec.RtdeProtocolError as err:
            _log.warning("rtde client %d sent a malformed message (%s); closing", client_id, err)
        finally:
            with self._lock:
                self._clients.pop(client_id, None)
                for name in [n for n, owner in self._claims.items() if owner == client_id]:
                    del self._claims[name]

    def _reply(self, client: _Client, data: bytes) -> None:
        with client.send_lock:
            client.sock.sendall(client.pending + data)
            client.pending = b""

    def _handle(self, client: _Client, kind: int, payload: bytes) -> None:
        if kind == MessageType.DATA_PACKAGE:
            self._handle_data(client, payload)
        elif kind == MessageType.REQUEST_PROTOCOL_VERSION:
            version = codec.decode_protocol_version_request(payload)
            self._reply(
                client, codec.encode_accepted(MessageType.REQUEST_PROTOCOL_VERSION, version == 2)
            )
        elif kind == MessageType.GET_URCONTROL_VERSION:
            self._reply(client, codec.encode_controller_version(*self.model.config.version))
        elif kind == MessageType.CONTROL_PACKAGE_SETUP_OUTPUTS:
            self._setup_outputs(client, payload)
        elif kind == MessageType.CONTROL_PACKAGE_SETUP_INPUTS:
            self._setup_inputs(client, payload)
        elif kind == MessageType.CONTROL_PACKAGE_START:
            with client.send_lock:
                ok = client.output is not None
                client.sock.sendall(codec.encode_accepted(MessageType.CONTROL_PACKAGE_START, ok))
                client.streaming = ok
        elif kind == MessageType.CONTROL_PACKAGE_PAUSE:
            with client.send_lock:
                client.streaming = False
                client.pending = b""
                client.sock.sendall(codec.encode_accepted(MessageType.CONTROL_PACKAGE_PAUSE, True))
        else:
            _log.warning("rtde client %d: ignoring message type %d", client.client_id, kind)

    def _setup_outputs(self, client: _Client, payload: bytes) -> None:
        frequency, names = codec.decode_setup_outputs(payload)
        types = [codec.variable_type(n) for n in names]
        if codec.NOT_FOUND in types or not names or frequency <= 0:
            _log.warning("rtde client %d: output recipe refused: %s", client.client_id, types)
            client.output = None
        else:
            client.output = Recipe(1, tuple(names), tuple(types))
            client.output_fields = [
                (n, codec.TYPE_WIDTHS[t]) for n, t in zip(names, types, strict=True)
            ]
            client.decimation = max(1, round(self._tick_hz / min(frequency, self._tick_hz)))
        self._reply(
            client, codec.encode_setup_reply(MessageType.CONTROL_PACKAGE_SETUP_OUTPUTS, 1, types)
        )

    def _setup_inputs(self, client: _Client, payload: bytes) -> None:
        names = codec.decode_setup_inputs(payload)
        types = []
        with self._lock:
            for name in names:
                owner = self._claims.get(name)
                if owner is not None and owner != client.client_id:
                    types.append(codec.IN_USE)
                else:
                    types.append(codec.variable_type(name))
            ok = names and all(t not in (codec.IN_USE, codec.NOT_FOUND) for t in types)
            if ok:
                for name in names:
                    self._claims[name] = client.client_id
        recipe_id = len(client.inputs) + 1
        if ok:
            client.inputs.append(Recipe(recipe_id, tuple(names), tuple(types)))
        else:
            _log.warning("rtde client %d: input recipe refused: %s", client.client_id, types)
        self._reply(
            client,
            codec.encode_setup_reply(MessageType.CONTROL_PACKAGE_SETUP_INPUTS, recipe_id, types),
        )

    def _handle_data(self, client: _Client, payload: bytes) -> None:
        if not payload or not 1 <= payload[0] <= len(client.inputs):
            _log.warning(
                "rtde client %d: data package for unknown input recipe %s",
                client.client_id,
                payload[:1].hex(),
            )
            return
        values = client.inputs[payload[0] - 1].unpack(payload)
        self.model.write_inputs(values)

    # --- the tick's side --------------------------------------------------------------------

    def publish(self, snapshot: dict[str, Value]) -> None:
        """Send one data package to every streaming client (called once per control cycle)."""
        with self._lock:
            clients = list(self._clients.values())
        for client in clients:
            if not client.streaming or client.output is None:
                continue
            client.ticks += 1
            if client.ticks % client.decimation:
                continue
            values: list[bool | int | float] = []
            for name, width in client.output_fields:
                value = snapshot.get(name)
                if value is None:
                    value = self._fallback(name, width)
                if width == 1:
                    values.append(value)  # type: ignore[arg-type]
                else:
                    values.extend(value)  # type: ignore[arg-type]
            self._send_nonblocking(client, client.output.pack(values))

    def _fallback(self, name: str, width: int) -> Value:
        """Inputs read back as outputs (registers a client wrote), else zeros."""
        model = self.model
        if name.startswith("input_int_register_"):
            return model.input_int[int(name[19:])]
        if name.startswith("input_double_register_"):
            return model.input_double[int(name[22:])]
        known = model.inputs.get(name)
        if known is not None:
            return known
        return 0 if width == 1 else (0.0,) * width

    def _send_nonblocking(self, client: _Client, data: bytes) -> None:
        if not client.send_lock.acquire(blocking=False):
            client.dropped += 1
            return
        try:
            if len(client.pending) > _MAX_PENDING:
                client.dropped += 1
                data = b""
            out = client.pending + data
            try:
                n = client.sock.send(out, socket.MSG_DONTWAIT)
            except BlockingIOError:
                n = 0
            except OSError:
                client.streaming = False
                return
            client.pending = out[n:]
            client.sent += 1
        finally:
            client.send_lock.release()

    def recipes(self) -> list[dict[str, Any]]:
        """Per connected client: the output recipe's names and frequency, the input recipes."""
        with self._lock:
            clients = list(self._clients.values())
        return [
            {
                "client": c.client_id,
                "outputs": list(c.output.names) if c.output is not None else [],
                "output_hz": self._tick_hz / c.decimation if c.output is not None else 0.0,
                "inputs": [list(r.names) for r in c.inputs],
            }
            for c in clients
        ]

    def stats(self) -> dict[str, dict[str, int]]:
        """Packages sent and dropped per connected client."""
        with self._lock:
            return {
                str(c.client_id): {
                    "sent": c.sent,
                    "dropped": c.dropped,
                    "streaming": int(c.streaming),
                }
                for c in self._clients.values()
            }

    def close(self) -> None:
        """Stop serving and drop every client."""
        self._listener.stop()
        for client in list(self._clients.values()):
            with contextlib.suppress(OSError):
                client.sock.close()
