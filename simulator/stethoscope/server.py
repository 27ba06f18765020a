"""Streams the virtual stethoscope's audio as AUD1 frames to every connected client.

A component the simulator composes: give it a :class:`StethoscopeModel` (whose inputs the world
sets each tick) and start it. A sender thread paced by ``RateLoop`` renders one chunk per slot
(1024 samples: 23 ms at 44.1 kHz) and pushes it to each client without blocking: a client that
does not keep up loses whole chunks, which its driver sees as a jump in the sample index. When
the host wakes the thread late, the chunks due meanwhile are rendered and sent at once (a sound
card never skips), up to ``catch_up_chunks``; longer stalls skip audio.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
from typing import TYPE_CHECKING

from rig.pacing import RateLoop
from rig.stethoscope.protocol import encode_frame
from simulator.server_base import Loop, ServerBase, bound_port, listen_tcp

if TYPE_CHECKING:
    from simulator.stethoscope.model import StethoscopeModel

logger = logging.getLogger(__name__)

_CLIENT_BACKLOG_BYTES = 1 << 18
"""Bytes queued for one slow client before its newest chunks are dropped (about 3 s of audio)."""


class _Client:
    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        self.sock = sock
        self.pending = bytearray()
        self.dropped_chunks = 0

    def push(self, frame: bytes) -> bool:
        """Queue and flush what the socket takes; False when the client is gone."""
        if len(self.pending) + len(frame) > _CLIENT_BACKLOG_BYTES:
            self.dropped_chunks += 1
        else:
            self.pending += frame
        try:
            while self.pending:
                sent = self.sock.send(self.pending)
                del self.pending[:sent]
        except BlockingIOError:
            return True
        except OSError:
            return False
        return True


class StethoscopeServer(ServerBase):
    """Serves one :class:`StethoscopeModel` to any number of clients."""

    def __init__(self, model: StethoscopeModel) -> None:
        super().__init__()
        self.model = model
        self.config = model.config
        self._listener: socket.socket | None = None
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self._index = 0
        self._loop: RateLoop | None = None
        self.skipped_chunks = 0

    def _bind(self) -> list[Loop]:
        cfg = self.config
        listener = listen_tcp(cfg.host, cfg.port, what="virtual stethoscope")
        listener.settimeout(0.1)
        self._listener = listener
        logger.info("virtual stethoscope on tcp://%s:%d", cfg.host, self.port)
        return [("sim-steth-accept", self._accept), ("sim-steth-tx", self._stream)]

    def _release(self) -> None:
        """Disconnect the clients and close the socket."""
        with self._lock:
            for client in self._clients:
                client.sock.close()
            self._clients = []
        if self._listener is not None:
            self._listener.close()
        self._listener = None

    @property
    def port(self) -> int:
        """The bound TCP port."""
        return bound_port(self._listener, self.config.port)

    def endpoints(self) -> dict[str, str | int]:
        """For a ready file: host and port."""
        return {"host": self.config.host, "port": self.port}

    def stats(self) -> dict[str, float | int]:
        """Samples streamed, clients, chunks dropped for slow clients, and the loop's timing."""
        loop = self._loop.stats() if self._loop is not None else None
        with self._lock:
            dropped = sum(c.dropped_chunks for c in self._clients)
            clients = len(self._clients)
        return {
            "samples": self._index,
            "clients": clients,
            "dropped_chunks": dropped,
            "skipped_chunks": self.skipped_chunks,
            "rate_hz": loop.rate_hz if loop else 0.0,
        }

    def _accept(self) -> None:
        listener = self._listener
        assert listener is not None
        while self._running.is_set():
            try:
                sock, peer = listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            logger.debug("stethoscope client %s connected", peer)
            with self._lock:
                self._clients.append(_Client(sock))

    def _stream(self) -> None:
        cfg = self.config
        frames = cfg.chunk_frames
        loop = RateLoop(cfg.sample_rate_hz / frames, name="sim-stethoscope")
        self._loop = loop
        first: int | None = None
        sent_slots = -1
        while self._running.is_set():
            slot = loop.sleep()
            first = slot if first is None else first
            index = round((slot - first) / loop.period_ns)
            missed = index - sent_slots - 1
            if missed > cfg.catch_up_chunks:
                skip = missed - cfg.catch_up_chunks
                self.skipped_chunks += skip
                self._index += skip * frames
                self.model.render(skip * frames)  # the heart keeps beating meanwhile
                missed = cfg.catch_up_chunks
            for _ in range(missed + 1):
                self._send(encode_frame(self._index, cfg.sample_rate_hz, self.model.render(frames)))
                self._index += frames
            sent_slots = index

    def _send(self, frame: bytes) -> None:
        with self._lock:
            alive = [c for c in self._clients if c.push(frame)]
            for gone in set(self._clients) - set(alive):
                with contextlib.suppress(OSError):
                    gone.sock.close()
            self._clients = alive
