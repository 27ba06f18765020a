"""The lifecycle every virtual device's server shares: bind, serve on threads, stop in time."""

from __future__ import annotations

import socket
import threading
import time

import pytest

import simulator.server_base as base
from simulator.errors import SimulationError
from simulator.server_base import Loop, ServerBase, bound_port, listen_tcp


class _Echo(ServerBase):
    """Accepts one connection at a time and echoes one message back."""

    def __init__(self, port: int = 0) -> None:
        super().__init__()
        self.requested = port
        self.listener: socket.socket | None = None
        self.released = 0

    def _bind(self) -> list[Loop]:
        self.listener = listen_tcp("127.0.0.1", self.requested, what="echo")
        self.listener.settimeout(0.05)
        return [("echo-accept", self._serve)]

    def _serve(self) -> None:
        assert self.listener is not None
        while self._running.is_set():
            try:
                conn, _ = self.listener.accept()
            except TimeoutError:
                continue
            with conn:
                conn.sendall(conn.recv(64))

    def _release(self) -> None:
        self.released += 1
        if self.listener is not None:
            self.listener.close()
        self.listener = None

    @property
    def port(self) -> int:
        return bound_port(self.listener, self.requested)


def test_port_zero_binds_a_free_port_and_reports_it() -> None:
    with _Echo() as server:
        assert server.port > 0
        with socket.create_connection(("127.0.0.1", server.port), timeout=2.0) as client:
            client.sendall(b"ping")
            assert client.recv(64) == b"ping"
    assert server.port == 0  # released: back to the configured port
    assert server.released == 1


def test_a_taken_port_says_what_to_change() -> None:
    with _Echo() as first:
        second = _Echo(first.port)
        with pytest.raises(SimulationError, match=r"echo cannot listen on 127\.0\.0\.1:\d+.*port"):
            second.start()


def test_start_twice_is_refused_and_stop_twice_is_harmless() -> None:
    server = _Echo()
    server.start()
    with pytest.raises(SimulationError, match="already serving"):
        server.start()
    server.stop()
    server.stop()
    assert server.released == 2
    server.start()  # a stopped server starts again
    server.stop()


WEDGED_LOOPS = 10


class _Wedged(ServerBase):
    """Loops that ignore the stop flag until released."""

    def __init__(self) -> None:
        super().__init__()
        self.gate = threading.Event()

    def _bind(self) -> list[Loop]:
        return [(f"wedged-{i}", self.gate.wait) for i in range(WEDGED_LOOPS)]

    def _release(self) -> None:
        self.gate.set()


def test_stop_waits_for_all_loops_against_one_deadline(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(base, "JOIN_TIMEOUT_S", 0.2)
    server = _Wedged()
    server.start()
    begin = time.monotonic()
    server.stop()
    # One deadline (0.2 s), not 0.2 s per loop (2 s): the margin between is for a busy machine.
    assert time.monotonic() - begin < 0.2 * WEDGED_LOOPS / 2
