"""Start, stop and port handling shared by every server of the virtual rig.

Each virtual device serves its real protocol from threads of the simulator's process: the UR
controller's three TCP servers, the Net F/T's UDP stream and HTTP page, the servo's
pseudo-terminal, the DAQ, the stethoscope, the camera's frame channel and the side channel.
They differ in what they serve; they share how they come and go, written here once:

* ``start()`` binds first (port 0 asks the kernel for a free port; a taken port is one
  :class:`~simulator.errors.SimulationError` that says what to change), then runs the server's
  loops, each on a named daemon thread. A loop runs while ``self._running`` is set.
* ``stop()`` clears the flag, wakes loops that block (``_interrupt``), joins every thread
  against one deadline (a wedged loop costs :data:`JOIN_TIMEOUT_S` in total, not per thread,
  and is logged), then releases what ``_bind`` opened. It is safe to call twice.
* The context manager starts and stops.

:func:`listen_tcp` and :func:`bound_port` are the port handling: bind a listening socket with
a helpful error, and report the port actually bound (the configured one before binding).
:class:`LineServer` is the request/reply server of the line protocols (the DAQ, the side
channel): one reply per request line, on a thread per client.
"""

from __future__ import annotations

import logging
import socket
import socketserver
import threading
import time
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Final, Self

from simulator.errors import SimulationError

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence
    from types import TracebackType

_log = logging.getLogger(__name__)

JOIN_TIMEOUT_S: Final = 2.0
"""How long ``stop()`` waits for all of a server's loops together."""

Loop = tuple[str, "Callable[[], None]"]
"""A thread name and the function the thread runs."""


ADVICE: Final = "pick another port (0: any free one) or loopback address (127.0.0.x)"
"""What to change when a port is taken, for a server whose port is configurable."""


def bind_error(what: str, address: object, err: OSError, advice: str = ADVICE) -> SimulationError:
    """The error for a port that cannot be bound, saying what to change."""
    return SimulationError(
        f"{what} cannot listen on {address} ({err}); another simulator may be serving this "
        f"address: {advice}"
    )


def listen_tcp(
    host: str, port: int, *, what: str, backlog: int = 8, advice: str = ADVICE
) -> socket.socket:
    """A listening TCP socket on ``(host, port)`` (``SO_REUSEADDR``; port 0: a free one)."""
    try:
        return socket.create_server((host, port), backlog=backlog)
    except OSError as err:
        raise bind_error(what, f"{host}:{port}", err, advice) from err


def bound_port(bound: socket.socket | socketserver.BaseServer | None, configured: int) -> int:
    """The port ``bound`` listens on, or ``configured`` while nothing is bound."""
    if bound is None:
        return configured
    if isinstance(bound, socket.socket):
        return int(bound.getsockname()[1])
    return int(bound.server_address[1])  # type: ignore[index]


class _LineHandler(socketserver.StreamRequestHandler):
    server: LineServer

    def setup(self) -> None:
        super().setup()
        self.connection.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # no Nagle delay

    def handle(self) -> None:
        limit = self.server.max_line
        while True:
            line = self.rfile.readline(limit + 1)
            if not line:
                return
            reply = self.server.answer(line)
            try:
                if reply is not None:
                    self.wfile.write(reply)
            except OSError:
                return
            if len(line) > limit:
                return  # the rest of an overlong line cannot be framed: hang up


class LineServer(socketserver.ThreadingTCPServer):
    """Answers each request line with ``answer(line)`` (``None``: stay silent).

    A line longer than ``max_line`` bytes reaches ``answer`` cut at ``max_line + 1`` bytes
    (so it can refuse it by its length) and ends the connection after the reply.
    """

    daemon_threads = True
    allow_reuse_address = True

    def __init__(
        self, address: tuple[str, int], answer: Callable[[bytes], bytes | None], *, max_line: int
    ) -> None:
        super().__init__(address, _LineHandler)
        self.answer = answer
        self.max_line = max_line


class Serving(ABC):
    """Started and stopped as a whole (a server, or a group of them): ``with`` pairs the two."""

    @abstractmethod
    def start(self) -> None:
        """Start serving."""

    @abstractmethod
    def stop(self) -> None:
        """Stop serving and release the ports (safe to call twice)."""

    def __enter__(self) -> Self:
        """Start serving."""
        self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Stop serving."""
        self.stop()


class ServerBase(Serving):
    """A simulator server's lifecycle: bind, run loops on threads, stop against a deadline."""

    def __init__(self) -> None:
        self._running = threading.Event()
        """Set by ``start``, cleared by ``stop``: the loops run while it is set."""
        self._threads: list[threading.Thread] = []

    @abstractmethod
    def _bind(self) -> Sequence[Loop]:
        """Open the sockets (or pty) and return the loops to run; raise if a port is taken."""

    def _interrupt(self) -> None:
        """Wake loops that block on something other than ``_running`` (default: none)."""
        return

    @abstractmethod
    def _release(self) -> None:
        """Close what ``_bind`` opened, once the loops have ended; safe when nothing is open."""

    def start(self) -> None:
        """Bind, then run every loop on its own daemon thread."""
        if self._threads:
            raise SimulationError(f"{type(self).__name__} is already serving; stop() it first")
        loops = self._bind()
        self._running.set()
        self._threads = [
            threading.Thread(target=target, name=name, daemon=True) for name, target in loops
        ]
        for thread in self._threads:
            thread.start()

    def stop(self) -> None:
        """Stop the loops, wait for them (one deadline for all), release the ports."""
        self._running.clear()
        self._interrupt()
        deadline = time.monotonic() + JOIN_TIMEOUT_S
        for thread in self._threads:
            thread.join(timeout=max(0.0, deadline - time.monotonic()))
            if thread.is_alive():
                _log.warning("%s did not stop within %.1f s", thread.name, JOIN_TIMEOUT_S)
        self._threads = []
        self._release()


class LineServerBase(ServerBase):
    """A :class:`ServerBase` answering a line protocol on ``(host, port)`` (port 0: a free one)."""

    def __init__(self, host: str, port: int, *, name: str, what: str, max_line: int) -> None:
        super().__init__()
        self._host = host
        self._port = port
        self._name = name
        self._what = what
        self._max_line = max_line
        self._server: LineServer | None = None

    @abstractmethod
    def reply(self, line: bytes) -> bytes | None:
        """The reply to one request line (``None``: stay silent)."""

    @property
    def port(self) -> int:
        """The bound TCP port (the configured one before ``start``)."""
        return bound_port(self._server, self._port)

    @property
    def address(self) -> tuple[str, int]:
        """Host and bound port."""
        return self._host, self.port

    def _bind(self) -> list[Loop]:
        try:
            server = LineServer((self._host, self._port), self.reply, max_line=self._max_line)
        except OSError as err:
            raise bind_error(self._what, f"{self._host}:{self._port}", err) from err
        self._server = server
        _log.info("%s on tcp://%s:%d", self._what, self._host, self.port)
        return [(self._name, lambda: server.serve_forever(0.05))]

    def _interrupt(self) -> None:
        if self._server is not None:
            self._server.shutdown()

    def _release(self) -> None:
        if self._server is not None:
            self._server.server_close()
        self._server = None
