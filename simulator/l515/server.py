"""The virtual L515's frame server: frames to the camera driver's process over a local socket.

The simulator and the recorder run in different processes (``auscult sim up`` and ``auscult
record``). This server accepts connections on loopback TCP or a Unix socket, sends each client a
HELLO (device, rate, calibration) and then, at the frame rate, one FRAME per delivered frame
(protocol: :mod:`rig.l515.wire`, documented in ``docs/virtual-l515.md``). Frames are produced
only while a client is connected, once per period for all clients; each client has its own
sender thread and a queue of two frames, so a slow client loses frames (counted, and visible to
it as frame-counter gaps) instead of slowing the others or the pacing.

Loopback TCP at 30 fps x 4.3 MB (1024x768 Z16 + 1280x720 BGR) costs about 10 % of one core for
both ends together on this 2-core machine, so shared memory was not needed.
"""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rig.l515.frames import CameraIdentity
from rig.l515.modes import PRODUCT_LINE, PRODUCT_NAME
from rig.l515.wire import (
    BYE_MESSAGE,
    Endpoint,
    FrameMessage,
    Hello,
    encode_frame,
    encode_hello,
    parse_endpoint,
)
from rig.pacing import LoopStats, RateLoop
from simulator.server_base import JOIN_TIMEOUT_S, Loop, ServerBase, bind_error, listen_tcp

if TYPE_CHECKING:
    from simulator.l515.frames import NoisyFrame
    from simulator.l515.live import FrameSource

logger = logging.getLogger(__name__)

_CLIENT_QUEUE = 2
_SEND_BUFFER = 8 << 20


def virtual_device_info(serial: str = "f0515000") -> CameraIdentity:
    """How the virtual L515 describes itself (firmware marks it as simulated)."""
    return CameraIdentity(
        name=PRODUCT_NAME,
        serial=serial,
        firmware="1.5.8.1-virtual",
        product_line=PRODUCT_LINE,
        backend="virtual",
        depth_units_m=0.00025,
    )


def frame_annotations(frame: NoisyFrame) -> dict[str, object]:
    """The JSON annotations a FRAME carries: where the frame came from (for tests and logs)."""
    o = frame.origin
    return {
        "source": "fresh" if o.fresh else "derived",
        "render_id": o.render_id,
        "render_age_s": round(o.render_age_s, 6),
        "T_base_depth_render": [[float(v) for v in row] for row in o.T_base_depth_render],
        "world_time_s": frame.t_s,
    }


@dataclass(frozen=True, kw_only=True)
class ServerStats:
    """What the server has done since it started."""

    frames_produced: int
    frames_sent: int
    frames_dropped: int
    """Frames a slow client's queue had to discard."""
    clients: int
    loop: LoopStats


class _Client:
    def __init__(self, sock: socket.socket, hello: bytes, name: str) -> None:
        self.sock = sock
        self.name = name
        self.queue: deque[list[bytes | memoryview]] = deque()
        self.cond = threading.Condition()
        self.closed = False
        self.sent = 0
        self.dropped = 0
        self.hello = hello
        self.thread = threading.Thread(target=self._run, name=f"l515-tx-{name}", daemon=True)

    def offer(self, buffers: list[bytes | memoryview]) -> None:
        with self.cond:
            if len(self.queue) >= _CLIENT_QUEUE:
                self.queue.popleft()
                self.dropped += 1
            self.queue.append(buffers)
            self.cond.notify()

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify()

    def _run(self) -> None:
        try:
            self.sock.sendall(self.hello)
            while True:
                with self.cond:
                    while not self.queue and not self.closed:
                        self.cond.wait()
                    if self.closed and not self.queue:
                        break
                    buffers = self.queue.popleft()
                for buf in buffers:
                    self.sock.sendall(buf)
                self.sent += 1
            with contextlib.suppress(OSError):
                self.sock.sendall(BYE_MESSAGE)
        except OSError as err:
            logger.info("virtual L515 client %s left: %s", self.name, err)
        finally:
            self.closed = True
            with contextlib.suppress(OSError):
                self.sock.close()


class L515FrameServer(ServerBase):
    """Streams a :class:`FrameSource` to the camera drivers that connect.

    Parameters
    ----------
    source : FrameSource
        Produces one frame per call (``LiveL515`` or ``LoopedFrames``).
    endpoint : str
        ``tcp://127.0.0.1:0`` (port 0: any free port) or ``unix:PATH``.
    fps : int
        Delivery rate.
    device : CameraIdentity, optional
        What HELLO says about the device (default :func:`virtual_device_info`).

    """

    def __init__(
        self,
        source: FrameSource,
        *,
        endpoint: str = "tcp://127.0.0.1:0",
        fps: int = 30,
        device: CameraIdentity | None = None,
    ) -> None:
        super().__init__()
        self.source = source
        self._requested = parse_endpoint(endpoint)
        self.fps = fps
        self.device = device or virtual_device_info()
        self._listener: socket.socket | None = None
        self._clients: list[_Client] = []
        self._lock = threading.Lock()
        self._have_client = threading.Condition(self._lock)
        self._loop = RateLoop(float(fps), name="l515-frames")
        self._produced = 0
        self._sent_closed = 0
        self._dropped_closed = 0
        self.endpoint: Endpoint | None = None
        self.error: BaseException | None = None

    def _bind(self) -> list[Loop]:
        """Bind the endpoint (:attr:`endpoint` then says where clients connect)."""
        ep = self._requested
        if ep.scheme == "tcp":
            listener = listen_tcp(ep.host, ep.port, what="virtual L515", backlog=4)
            host, port = listener.getsockname()[:2]
            self.endpoint = Endpoint(scheme="tcp", host=host, port=port)
        else:
            Path(ep.path).unlink(missing_ok=True)
            listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                listener.bind(ep.path)
            except OSError as err:
                listener.close()
                raise bind_error("virtual L515", ep.path, err) from err
            listener.listen(4)
            self.endpoint = ep
        listener.settimeout(0.2)
        self._listener = listener
        hello = encode_hello(Hello(device=self.device, fps=self.fps, camera=self.source.camera))
        logger.info("virtual L515 frame server on %s", self.endpoint)
        return [
            ("l515-accept", lambda: self._accept_loop(hello)),
            ("l515-frames", self._frame_loop),
        ]

    def _interrupt(self) -> None:
        """Say BYE to every client and wait for their senders."""
        with self._lock:
            self._have_client.notify_all()
            clients = list(self._clients)
        for c in clients:
            c.close()
        for c in clients:
            c.thread.join(timeout=JOIN_TIMEOUT_S)

    def _release(self) -> None:
        if self._listener is not None:
            self._listener.close()
            self._listener = None
            if self.endpoint is not None and self.endpoint.scheme == "unix":
                Path(self.endpoint.path).unlink(missing_ok=True)

    @property
    def watched(self) -> bool:
        """Whether a client is connected (cheap: asked for every pose the camera follows)."""
        with self._lock:
            return any(not c.closed for c in self._clients)

    def stats(self) -> ServerStats:
        """Frames produced, sent and dropped, connected clients, and the pacing statistics."""
        with self._lock:
            live = [c for c in self._clients if not c.closed]
            return ServerStats(
                frames_produced=self._produced,
                frames_sent=self._sent_closed + sum(c.sent for c in self._clients),
                frames_dropped=self._dropped_closed + sum(c.dropped for c in self._clients),
                clients=len(live),
                loop=self._loop.stats(),
            )

    def _accept_loop(self, hello: bytes) -> None:
        n = 0
        while self._running.is_set():
            assert self._listener is not None
            try:
                sock, addr = self._listener.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._running.is_set():
                    logger.exception("virtual L515 frame server stopped accepting")
                return
            n += 1
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, _SEND_BUFFER)
            if self.endpoint is not None and self.endpoint.scheme == "tcp":
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = _Client(sock, hello, f"{n}:{addr}")
            client.thread.start()
            with self._lock:
                self._clients.append(client)
                self._have_client.notify_all()
            logger.info("virtual L515 client %s connected", client.name)

    def _frame_loop(self) -> None:
        idle = True
        try:
            while self._running.is_set():
                with self._lock:
                    self._reap()
                    if not self._clients:
                        self._have_client.wait(0.2)
                        idle = True
                        continue
                if idle:
                    # A fresh pacing grid: no burst of catch-up frames after an idle spell.
                    self._loop = RateLoop(float(self.fps), name="l515-frames")
                    idle = False
                self._loop.sleep()
                frame = self.source.next_frame()
                buffers = encode_frame(
                    FrameMessage(
                        frame_number=frame.frame_number,
                        stamp_ns=frame.stamp_ns,
                        depth_z16=frame.depth_z16,
                        color_bgr=frame.color_bgr,
                        annotations=frame_annotations(frame),
                    )
                )
                with self._lock:
                    self._produced += 1
                    clients = list(self._clients)
                for c in clients:
                    c.offer(buffers)
        except BaseException as err:
            self.error = err
            logger.exception("virtual L515 frame loop failed")

    def _reap(self) -> None:
        """Forget clients whose connection ended (caller holds the lock)."""
        gone = [c for c in self._clients if c.closed and not c.thread.is_alive()]
        for c in gone:
            self._sent_closed += c.sent
            self._dropped_closed += c.dropped
            self._clients.remove(c)
