"""The virtual L515 in a child process of ``auscult sim up``, fed the robot's current camera pose.

Why a process of its own: a 1024x768 + 1280x720 raycast holds the interpreter for hundreds of
milliseconds and deriving each 30 fps frame costs ~30 ms of mostly GIL-holding numpy. Measured
in one process with a 500 Hz loop, renders stretched single ticks to 229 ms and derived frames
alone cut the loop to 471 Hz with a 7 ms p99 period; the world's tick (and with it RTDE) cannot
share an interpreter with the camera. So the child runs ``LiveL515`` + ``L515FrameServer`` and
the world hands it, every tick, the camera pose ``T_base_depth = FK(q) @ T_tool0_camera_true``
and the world time through a seqlocked shared-memory block (:class:`SharedPose`). Commands
(stall, patient shift, statistics, stop) go over a pipe; the child exits when the pipe closes,
so it never outlives ``sim up``. ``LiveL515`` itself renders in a grandchild process (Open3D
holds the GIL while it casts), so the camera child only derives and sends frames.

While no camera client is connected, the child keeps rendering from the last pose a client saw
(no background renders for nobody): a robot moving without a camera client costs no CPU here.
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing as mp
import signal
import threading
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from formats.errors import AuscultError
from simulator.errors import SimulationError
from simulator.l515.live import LiveL515
from simulator.l515.noise import DepthNoise
from simulator.l515.sensors import l515_camera_model
from simulator.l515.server import L515FrameServer, virtual_device_info
from simulator.l515.simulator import L515Simulator

if TYPE_CHECKING:
    from collections.abc import Sequence
    from multiprocessing.connection import Connection

    from formats.camera import CameraModel
    from formats.geometry import Matrix
    from simulator.config import CameraSimConfig
    from simulator.l515.frames import NoisyFrame
    from simulator.scene import DisplacementField, SceneMesh, TexturedQuad

_log = logging.getLogger(__name__)
_SLOTS = 18  # sequence, world time, T_base_depth (16, row-major)


class SharedPose:
    """Camera pose and world time in shared memory: one writer (the tick), readers elsewhere.

    A seqlock: the writer makes the sequence odd, writes, makes it even; a reader retries while
    the sequence is odd or changed under it. Writing costs a few microseconds per tick.
    """

    def __init__(self, array: Any | None = None) -> None:
        self.array = array if array is not None else mp.get_context("spawn").RawArray("d", _SLOTS)
        self._view = np.frombuffer(self.array, dtype=np.float64)

    def write(self, T_base_depth: Matrix, world_time_s: float) -> None:
        """Publish a new pose (tick thread only)."""
        v = self._view
        seq = v[0]
        v[0] = seq + 1.0
        v[1] = world_time_s
        v[2:] = T_base_depth.reshape(16)
        v[0] = seq + 2.0

    def read(self) -> tuple[Matrix, float]:
        """The latest consistent (pose, world time)."""
        v = self._view
        while True:
            seq = v[0]
            if seq % 2.0 == 0.0:
                values = v[1:].copy()
                if v[0] == seq:
                    return values[1:].reshape(4, 4), float(values[0])
            time.sleep(0)


@dataclass(frozen=True, kw_only=True)
class CameraScene:
    """What the camera sees: the scene in ``base`` and its motion (picklable, sent to the child)."""

    scene: SceneMesh
    breathing: DisplacementField


class CameraFeed:
    """The frame server's source: a ``LiveL515`` that can be swapped (shift) or stalled.

    Frame numbers are the feed's own and keep counting through a stall (the frames a stalled
    camera did not deliver show as a counter gap) and across a swap of the live source.
    """

    def __init__(self, live: LiveL515, fps: int) -> None:
        self._live = live
        self._period_s = 1.0 / fps
        self._lock = threading.Lock()
        self._stall_until = 0.0
        self._stop = threading.Event()
        self._count = 0
        self.stalls = 0

    @property
    def camera(self) -> CameraModel:
        """The unit's calibration (the same for every swapped-in source)."""
        return self._live.camera

    @property
    def live(self) -> LiveL515:
        """The current live source."""
        with self._lock:
            return self._live

    def swap(self, live: LiveL515) -> LiveL515:
        """Deliver from ``live`` from now on; returns the previous source (still running)."""
        with self._lock:
            old, self._live = self._live, live
        return old

    def stall(self, duration_s: float) -> None:
        """Deliver nothing for ``duration_s`` (a camera that hangs, then recovers)."""
        with self._lock:
            self._stall_until = max(self._stall_until, time.monotonic() + duration_s)
            self.stalls += 1

    @property
    def stalled(self) -> bool:
        """Whether a stall is in progress."""
        return time.monotonic() < self._stall_until

    def stop(self) -> None:
        """Release a frame request blocked in a stall."""
        self._stop.set()

    def next_frame(self) -> NoisyFrame:
        """The next frame (blocks through a stall)."""
        wait = self._stall_until - time.monotonic()
        if wait > 0.0:
            self._count += math.ceil(wait / self._period_s)
            self._stop.wait(wait)
        frame = self.live.next_frame()
        self._count += 1
        return replace(frame, frame_number=self._count)


def camera_model_of(config: CameraSimConfig) -> CameraModel:
    """The configured unit's factory calibration (shared by the live camera and sample sessions)."""
    return l515_camera_model(
        depth_resolution=config.depth_resolution,
        color_resolution=config.color_resolution,
        seed=config.seed,
    )


def camera_simulator(
    config: CameraSimConfig,
    camera: CameraModel,
    scene: SceneMesh,
    *,
    quads: Sequence[TexturedQuad] = (),
) -> L515Simulator:
    """The configured virtual L515 looking at ``scene`` (live camera and sample sessions alike)."""
    return L515Simulator(
        scene,
        camera,
        seed=config.seed,
        quads=quads,
        depth_noise=DepthNoise(noise_scale=config.noise_scale),
    )


def _make_live(
    config: CameraSimConfig, camera: CameraModel, view: CameraScene, pose: Any
) -> LiveL515:
    sim = camera_simulator(config, camera, view.scene)
    return LiveL515(sim, pose, breathing=view.breathing, world_time_s=pose.world_time)


class _HeldPose:
    """The pose the renderer follows: the shared one while a client watches, else held still.

    Asked on every call: a client that has just connected must never get frames of the held
    pose marked as a current view (the replay's subject check connects after the arm moved).
    """

    def __init__(self, shared: SharedPose) -> None:
        self._shared = shared
        self._held: Matrix | None = None
        self._server: L515FrameServer | None = None

    def attach(self, server: L515FrameServer) -> None:
        self._server = server

    def world_time(self) -> float:
        return self._shared.read()[1]

    def __call__(self) -> Matrix:
        T, _ = self._shared.read()
        if self._server is None or self._server.watched or self._held is None:
            self._held = T
        return self._held


def _camera_main(
    conn: Connection, array: Any, config: CameraSimConfig, host: str, view: Any
) -> None:
    """Child process: build the camera, serve frames, obey the pipe until it closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group; sim up stops us
    logging.basicConfig(
        level=logging.WARNING, format="%(asctime)s camera %(levelname)s: %(message)s"
    )
    try:
        pose = _HeldPose(SharedPose(array))
        camera = camera_model_of(config)
        live = _make_live(config, camera, view, pose)
        live.start()
        feed = CameraFeed(live, config.fps)
        server = L515FrameServer(
            feed,
            endpoint=f"tcp://{host}:{config.port}",
            fps=config.fps,
            device=virtual_device_info(config.serial),
        )
        pose.attach(server)
        server.start()
        endpoint = str(server.endpoint)
    except (AuscultError, OSError) as err:
        conn.send({"ok": False, "error": f"the virtual L515 did not start: {err}"})
        return
    conn.send({"ok": True, "endpoint": endpoint})
    try:
        _serve_commands(conn, config, camera, pose, feed, server)
    finally:
        feed.stop()
        server.stop()
        feed.live.stop()


def _serve_commands(  # noqa: PLR0917 - the child's state, passed once
    conn: Connection,
    config: CameraSimConfig,
    camera: CameraModel,
    pose: _HeldPose,
    feed: CameraFeed,
    server: L515FrameServer,
) -> None:
    while True:
        try:
            if not conn.poll(0.5):
                continue
            message: dict[str, Any] = conn.recv()
        except (EOFError, OSError):
            return  # sim up has gone
        cmd = message.get("cmd")
        reply: dict[str, Any] = {"ok": True}
        try:
            if cmd == "stop":
                conn.send(reply)
                return
            if cmd == "stall":
                feed.stall(float(message["duration_s"]))
            elif cmd == "shift":
                new = _make_live(config, camera, message["view"], pose)
                new.start()
                feed.swap(new).stop()
                reply["render_s"] = new.render_seconds[-1] if new.render_seconds else 0.0
            elif cmd == "stats":
                reply.update(_stats(feed, server))
            else:
                reply = {"ok": False, "error": f"unknown camera command {cmd!r}"}
        except (AuscultError, KeyError, ValueError) as err:
            reply = {"ok": False, "error": str(err)}
        conn.send(reply)


def _stats(feed: CameraFeed, server: L515FrameServer) -> dict[str, Any]:
    stats = server.stats()
    live = feed.live
    renders = list(live.render_seconds)
    return {
        "clients": stats.clients,
        "frames_produced": stats.frames_produced,
        "frames_sent": stats.frames_sent,
        "frames_dropped": stats.frames_dropped,
        "frame_rate_hz": stats.loop.rate_hz,
        "renders": live.renders,
        "render_median_s": float(np.median(renders)) if renders else 0.0,
        "stalled": feed.stalled,
        "stalls": feed.stalls,
        "error": None if live.error is None else str(live.error),
    }


class CameraProcess:
    """Parent side of the camera child: start it, feed it poses, send it commands."""

    def __init__(self, config: CameraSimConfig, *, host: str, view: CameraScene) -> None:
        self.config = config
        self.pose = SharedPose()
        self._host = host
        self._view = view
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(
            target=_camera_main,
            args=(child, self.pose.array, config, host, view),
            name="auscult-sim-camera",
            daemon=False,  # it has a child of its own (the L515's render process)
        )
        self._child_conn = child
        self._lock = threading.Lock()
        self.endpoint = ""

    @property
    def pid(self) -> int | None:
        """The child's process id once started."""
        return self._process.pid

    @property
    def alive(self) -> bool:
        """Whether the child runs."""
        return self._process.is_alive()

    def start(self, initial_pose: Matrix, world_time_s: float = 0.0) -> None:
        """Spawn the child (it renders the first view from ``initial_pose`` in the background)."""
        self.pose.write(initial_pose, world_time_s)
        self._process.start()
        self._child_conn.close()

    def wait_ready(self, timeout_s: float = 120.0) -> str:
        """Wait until the frame server listens; return its endpoint."""
        if not self._conn.poll(timeout_s):
            raise SimulationError(
                f"the virtual L515 was not ready within {timeout_s:g} s (a first render takes "
                "a few seconds on a busy machine)"
            )
        try:
            reply: dict[str, Any] = self._conn.recv()
        except EOFError as err:
            raise SimulationError("the virtual L515 process died while starting") from err
        if not reply.get("ok"):
            raise SimulationError(str(reply.get("error")))
        self.endpoint = str(reply["endpoint"])
        return self.endpoint

    def request(self, message: dict[str, Any], timeout_s: float = 10.0) -> dict[str, Any]:
        """Send one command and wait for its reply."""
        with self._lock:
            if not self.alive:
                raise SimulationError("the virtual L515 process is not running")
            try:
                self._conn.send(message)
                if not self._conn.poll(timeout_s):
                    raise SimulationError(
                        f"the virtual L515 did not answer {message.get('cmd')!r} in {timeout_s} s"
                    )
                reply: dict[str, Any] = self._conn.recv()
            except (EOFError, OSError) as err:
                raise SimulationError(f"the virtual L515 process went away: {err}") from err
        if not reply.get("ok"):
            raise SimulationError(f"virtual L515: {reply.get('error')}")
        return reply

    def stall(self, duration_s: float) -> None:
        """No frames for ``duration_s``."""
        self.request({"cmd": "stall", "duration_s": duration_s})

    def shift(self, view: CameraScene, timeout_s: float = 180.0) -> float:
        """Show a moved scene; returns once the first frame of it is rendered (render seconds)."""
        return float(self.request({"cmd": "shift", "view": view}, timeout_s)["render_s"])

    def stats(self) -> dict[str, Any]:
        """Frames, renders and stall state of the child."""
        reply = self.request({"cmd": "stats"})
        reply.pop("ok", None)
        return reply

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop the child (asked first, terminated if it does not go)."""
        if self.alive:
            with contextlib.suppress(SimulationError):
                self.request({"cmd": "stop"}, timeout_s=timeout_s)
        with contextlib.suppress(OSError):
            self._conn.close()
        if self._process.pid is not None:
            self._process.join(timeout_s)
            if self._process.is_alive():
                _log.warning("the virtual L515 process did not stop; terminating it")
                self._process.terminate()
                self._process.join(5.0)
