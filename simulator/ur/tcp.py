"""A small threaded TCP listener shared by the simulated controller's three servers.

Each accepted client gets a daemon thread running the server's handler. ``drop(refuse_s)``
closes every client socket and, for ``refuse_s``, answers new connections by closing them at
once: from the client's side, the controller has gone away.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from typing import TYPE_CHECKING

from simulator.server_base import Loop, ServerBase, listen_tcp

if TYPE_CHECKING:
    from collections.abc import Callable

_log = logging.getLogger(__name__)


class TcpListener(ServerBase):
    """Accepts connections on ``(host, port)`` and runs ``handler(conn, client_id)`` for each.

    Listens from construction (the controller's servers are up once built) until :meth:`stop`.
    """

    def __init__(
        self, name: str, host: str, port: int, handler: Callable[[socket.socket, int], None]
    ) -> None:
        super().__init__()
        self.name = name
        self._handler = handler
        self._requested = (host, port)
        self._sock: socket.socket | None = None
        self.address: tuple[str, int] = (host, port)
        self._clients: dict[int, socket.socket] = {}
        self._lock = threading.Lock()
        self._next_id = 0
        self._refuse_until = 0.0
        self.start()

    def _bind(self) -> list[Loop]:
        host, port = self._requested
        # ur_rtde cannot change the controller's ports: each rig needs its own address.
        advice = "pick another loopback address (127.0.0.x)"
        self._sock = listen_tcp(host, port, what=self.name, advice=advice)
        self.address = self._sock.getsockname()[:2]
        return [(f"{self.name}-accept", self._accept_loop)]

    def _interrupt(self) -> None:
        """Wake the accept loop and drop every client."""
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.shutdown(socket.SHUT_RDWR)
        self.drop()

    def _release(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
        self._sock = None

    def _accept_loop(self) -> None:
        sock = self._sock
        assert sock is not None
        while self._running.is_set():
            try:
                conn, peer = sock.accept()
            except OSError:
                return
            if time.monotonic() < self._refuse_until:
                _log.info("%s: refusing %s (connections dropped)", self.name, peer)
                conn.close()
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self._lock:
                self._next_id += 1
                client_id = self._next_id
                self._clients[client_id] = conn
            threading.Thread(
                target=self._run,
                args=(conn, client_id),
                name=f"{self.name}-{client_id}",
                daemon=True,
            ).start()

    def _run(self, conn: socket.socket, client_id: int) -> None:
        try:
            self._handler(conn, client_id)
        except OSError as err:
            _log.debug("%s client %d: %s", self.name, client_id, err)
        finally:
            with self._lock:
                self._clients.pop(client_id, None)
            with contextlib.suppress(OSError):
                conn.close()

    def drop(self, refuse_s: float = 0.0) -> None:
        """Close every client; refuse new connections for ``refuse_s`` seconds."""
        self._refuse_until = time.monotonic() + refuse_s
        with self._lock:
            clients = list(self._clients.values())
        for conn in clients:
            with contextlib.suppress(OSError):
                conn.shutdown(socket.SHUT_RDWR)
            with contextlib.suppress(OSError):
                conn.close()
