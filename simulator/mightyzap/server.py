"""The virtual MightyZap's serial port: a pseudo-terminal that pyserial opens by path.

``os.openpty`` gives a master end (ours) and a slave device such as ``/dev/pts/7`` that the driver
opens exactly like ``/dev/ttyUSB0``. A pty has no baud rate of its own, so this server makes the
bytes take the time they take on a 57600-baud UART (10 bits per byte, 174 µs): a request counts
as received when its last byte would have arrived, and a reply's bytes become readable one by
one at the line rate after the servo's return delay. A read of the present position therefore
takes about 3 ms, as on the real bus. If the host configured its port at another baud rate the
packet is garbled (dropped), as a real UART would garble it.

Faults for tests and the side channel: :meth:`MightyZapServer.inject_silence` (the servo stops
answering: the driver times out) and the model's overload and voltage faults.
"""

from __future__ import annotations

import contextlib
import logging
import os
import select
import termios
import time
import tty
from typing import TYPE_CHECKING

from formats.errors import AuscultError
from rig.mightyzap.protocol import (
    PacketSplitter,
    ZapProtocolError,
    byte_time_s,
    decode_command,
    encode_feedback,
)
from simulator.server_base import Loop, ServerBase

if TYPE_CHECKING:
    from pathlib import Path

    from simulator.mightyzap.model import ServoModel

logger = logging.getLogger(__name__)

PROCESSING_S = 50e-6
"""Time the servo's firmware takes to act on a packet before replying (a guess; small)."""


class MightyZapServer(ServerBase):
    """Serves one :class:`ServoModel` on a pseudo-terminal until stopped."""

    def __init__(self, model: ServoModel, *, link: Path | None = None) -> None:
        super().__init__()
        self.model = model
        self._link = link
        self._byte_time = byte_time_s(model.config.baud_rate)
        self._baud_code = getattr(termios, f"B{model.config.baud_rate}", None)
        self._master: int | None = None
        self._slave: int | None = None
        self._path = ""
        self._silent_until = 0.0
        self._line_free = 0.0
        self.garbled = 0
        """Packets dropped because the host's baud rate was wrong."""
        self.bad_packets = 0
        """Packets with a bad checksum or unknown instruction (ignored, as by the servo)."""
        self.replies = 0

    def _bind(self) -> list[Loop]:
        """Create the pty (and the optional symlink)."""
        master, slave = os.openpty()
        tty.setraw(slave)
        attrs = termios.tcgetattr(slave)
        if self._baud_code is not None:
            attrs[4] = attrs[5] = self._baud_code
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        self._master, self._slave = master, slave
        self._path = os.ttyname(slave)
        if self._link is not None:
            with contextlib.suppress(FileNotFoundError):
                self._link.unlink()
            try:
                self._link.symlink_to(self._path)
            except OSError as err:
                self._release()
                raise AuscultError(
                    f"cannot link {self._link} to the virtual servo's {self._path}: {err}"
                ) from err
        logger.info("virtual MightyZap %d on %s", self.model.servo_id, self.port)
        return [("sim-mightyzap", self._serve)]

    def _release(self) -> None:
        """Close the pty: an open client sees the port vanish."""
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        if self._link is not None and self._link.is_symlink():
            self._link.unlink()

    @property
    def port(self) -> str:
        """The device path to give the driver (the symlink when one was asked for)."""
        return str(self._link) if self._link is not None else self._path

    def endpoints(self) -> dict[str, str | int]:
        """For a ready file: the serial path, baud rate and servo ID."""
        return {
            "port": self.port,
            "baud_rate": self.model.config.baud_rate,
            "servo_id": self.model.servo_id,
        }

    def inject_silence(self, duration_s: float) -> None:
        """Ignore everything the host sends for ``duration_s`` (a serial timeout on its side)."""
        self._silent_until = time.perf_counter() + duration_s

    # -- serving --------------------------------------------------------------------------------

    def _baud_matches(self) -> bool:
        if not self.model.config.check_baud_rate or self._baud_code is None or self._slave is None:
            return True
        try:
            attrs = termios.tcgetattr(self._slave)
        except termios.error:
            return True
        return bool(attrs[5] == self._baud_code)

    def _serve(self) -> None:
        master = self._master
        assert master is not None
        splitter = PacketSplitter()
        while self._running.is_set():
            ready, _, _ = select.select([master], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(master, 4096)
            except OSError:
                time.sleep(0.01)
                continue
            now = time.perf_counter()
            start = max(now, self._line_free)
            self._line_free = start + len(data) * self._byte_time
            if now < self._silent_until:
                splitter.clear()
                continue
            if not self._baud_matches():
                self.garbled += 1
                splitter.clear()
                continue
            for packet in splitter.feed(data):
                self._answer(master, packet)

    def _answer(self, master: int, packet: bytes) -> None:
        try:
            command = decode_command(packet)
        except ZapProtocolError as err:
            self.bad_packets += 1
            logger.debug("virtual servo ignores %s", err)
            return
        feedback = self.model.handle(command)
        if feedback is None:
            return
        ready = self._line_free + PROCESSING_S + self.model.return_delay_s
        self._transmit(master, encode_feedback(feedback), ready)
        self.replies += 1

    def _transmit(self, master: int, reply: bytes, ready: float) -> None:
        """Write ``reply`` so byte i is readable no earlier than ``ready + (i + 1)`` byte times."""
        sent = 0
        while sent < len(reply):
            now = time.perf_counter()
            due = min(len(reply), int((now - ready) / self._byte_time))
            if due > sent:
                try:
                    os.write(master, reply[sent:due])
                except OSError as err:
                    logger.debug("virtual servo write failed: %s", err)
                    return
                sent = due
                continue
            time.sleep(max(0.0, ready + (sent + 1) * self._byte_time - now))
        self._line_free = max(self._line_free, ready + len(reply) * self._byte_time)
