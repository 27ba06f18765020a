"""DAQ backend that reads the virtual rig's DAQ server over a local TCP socket (auscult-daq/1)."""

from __future__ import annotations

import socket
import time
from typing import TYPE_CHECKING

from rig.daq.protocol import (
    MAX_LINE,
    DaqIdentity,
    ReadRequest,
    decode_data,
    decode_info,
    encode_info_request,
    encode_read,
)
from rig.daq.reader import VoltageBlock
from rig.errors import DeviceConnectionError, DeviceError, DeviceTimeoutError

if TYPE_CHECKING:
    from rig.daq.config import DaqConfig


class SimDaqReader:
    """Client of ``simulator.daq.DaqServer``; one persistent connection."""

    def __init__(self, config: DaqConfig) -> None:
        self.config = config
        self._sock: socket.socket | None = None
        self._buffer = b""
        self._opened = False
        self.info: DaqIdentity | None = None

    def open(self) -> None:
        """Connect and check that the server speaks our protocol version."""
        self._connect()
        self._opened = True

    def _connect(self) -> None:
        cfg = self.config
        try:
            sock = socket.create_connection((cfg.host, cfg.port), timeout=cfg.timeout_s)
        except OSError as err:
            raise DeviceConnectionError(
                f"cannot connect to the virtual DAQ at {cfg.host}:{cfg.port}: {err}; is the "
                "simulator running (auscult sim up) and daq.port right?"
            ) from err
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        self.info = decode_info(self._exchange(encode_info_request(), 0.0))
        if cfg.channel >= self.info.channels:
            self.close()
            raise DeviceError(
                f"daq.channel {cfg.channel} does not exist: the virtual DAQ has "
                f"{self.info.channels} channel(s)"
            )

    def read(self, count: int, rate_hz: float) -> VoltageBlock:
        """Acquire ``count`` samples at ``rate_hz``."""
        request = ReadRequest(channel=self.config.channel, count=count, rate_hz=rate_hz)
        start = time.monotonic_ns()
        samples = decode_data(self._exchange(encode_read(request), count / rate_hz))
        return VoltageBlock(samples=samples, rate_hz=rate_hz, start_ns=start)

    def close(self) -> None:
        """Close the connection."""
        self._opened = False
        self._disconnect()

    def _disconnect(self) -> None:
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        self._buffer = b""

    def _exchange(self, line: bytes, acquisition_s: float) -> bytes:
        if self._sock is None:
            if not self._opened:
                raise DeviceError("DAQ is not open; call open() first")
            self._connect()  # after a timeout: a fresh connection, no late reply in the way
        sock = self._sock
        assert sock is not None
        cfg = self.config
        allowed = cfg.timeout_s + acquisition_s
        deadline = time.monotonic() + allowed
        try:
            sock.sendall(line)
            while b"\n" not in self._buffer:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                sock.settimeout(remaining)
                chunk = sock.recv(MAX_LINE)
                if not chunk:
                    raise DeviceConnectionError(
                        f"the virtual DAQ at {cfg.host}:{cfg.port} closed the connection"
                    )
                self._buffer += chunk
                if len(self._buffer) > MAX_LINE:
                    raise DeviceError("virtual DAQ reply exceeds 64 KiB; wrong server?")
        except TimeoutError:
            pass
        except OSError as err:
            raise DeviceConnectionError(
                f"lost the virtual DAQ at {cfg.host}:{cfg.port}: {err}"
            ) from err
        if b"\n" not in self._buffer:
            self._disconnect()  # a late reply would desynchronise the next one: reconnect then
            raise DeviceTimeoutError(
                f"the virtual DAQ at {cfg.host}:{cfg.port} did not answer within "
                f"{allowed:.3f} s; is the simulator stalled?"
            )
        reply, _, self._buffer = self._buffer.partition(b"\n")
        return reply
