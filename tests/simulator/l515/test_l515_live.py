"""30 fps from a slow renderer: background renders follow the camera; the server paces frames."""

from __future__ import annotations

import socket
import threading
import time
from typing import TYPE_CHECKING

import numpy as np
import pytest
from l515_scenes import grid_mesh, look_at

from rig.l515.channel import FrameChannelClient
from simulator.l515.live import LiveL515
from simulator.l515.noise import DepthNoise
from simulator.l515.sensors import l515_camera_model
from simulator.l515.server import L515FrameServer
from simulator.l515.simulator import L515Simulator

if TYPE_CHECKING:
    from rig.l515.wire import FrameMessage

TINY = {"depth_resolution": (320, 240), "color_resolution": (960, 540)}


class Pose:
    """A thread-safe camera pose the test moves (what the world's robot state provides)."""

    def __init__(self, height_m: float) -> None:
        self._lock = threading.Lock()
        self.reads = 0
        """Times the pose was read: the render thread reads it each time it checks for motion."""
        self.set(height_m)

    def set(self, height_m: float) -> None:
        with self._lock:
            self._T = look_at((0.0, 0.0, height_m), (0.0, 0.0, 0.0))

    def __call__(self) -> np.ndarray:
        with self._lock:
            self.reads += 1
            return self._T.copy()


def _wait_for_motion_checks(pose: Pose, count: int = 3) -> None:
    """Wait until the render thread has looked at the pose ``count`` more times (at rest, each
    look is a decision not to render)."""
    reads = pose.reads
    _wait_for(lambda: pose.reads >= reads + count)


def _live(pose: Pose) -> LiveL515:
    sim = L515Simulator(
        grid_mesh((4.0, 4.0), 4),
        l515_camera_model(seed=3, **TINY),  # type: ignore[arg-type]
        depth_noise=DepthNoise.ideal(),
    )
    # Rendering in this process is fine here: these tests check the scheduling logic, and the
    # child-process renderer has its own test below.
    return LiveL515(sim, pose, world_time_s=lambda: 12.5, render_process=False)


def _wait_for(condition: object, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():  # type: ignore[operator]
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.01)


def test_at_rest_it_renders_once_and_derives_every_frame() -> None:
    pose = Pose(0.5)
    live = _live(pose)
    live.start()
    try:
        frames = [live.next_frame() for _ in range(5)]
        _wait_for_motion_checks(pose)  # the render thread sees no motion
        assert live.renders == 1
    finally:
        live.stop()
    assert [f.origin.fresh for f in frames] == [True, False, False, False, False]
    assert {f.origin.render_id for f in frames} == {1}
    assert [f.frame_number for f in frames] == [1, 2, 3, 4, 5]
    assert all(f.t_s == 12.5 for f in frames)
    assert np.all(frames[-1].depth_z16 == 2000)


def test_when_the_camera_moves_it_renders_again_and_frames_follow() -> None:
    pose = Pose(0.5)
    live = _live(pose)
    live.start()
    try:
        pose.set(0.4)
        _wait_for(
            lambda: (
                live.renders >= 2
                and live.latest is not None
                and abs(live.latest.T_base_depth[2, 3] - 0.4) < 1e-9
            )
        )
        frame = live.next_frame()
        renders = live.renders
        _wait_for_motion_checks(pose)
        assert live.renders == renders  # at rest again: no more renders
        live.invalidate()
        _wait_for(lambda: live.renders == renders + 1)
    finally:
        live.stop()
    assert frame.origin.fresh
    assert frame.origin.render_id >= 2
    assert frame.origin.T_base_depth_render[2, 3] == pytest.approx(0.4)
    assert np.all(frame.depth_z16 == 1600)
    assert frame.origin.render_age_s == 0.0  # at rest where it was rendered: a current view


def test_a_stalled_client_loses_frames_without_holding_up_another() -> None:
    pose = Pose(0.5)
    live = _live(pose)
    live.start()
    received: list[FrameMessage] = []
    with L515FrameServer(live) as server:
        stalled = socket.create_connection(("127.0.0.1", server.endpoint.port))  # type: ignore[union-attr]
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        client = FrameChannelClient(str(server.endpoint))
        hello = client.connect()
        client.start(lambda frame, _ns: received.append(frame))
        _wait_for(lambda: len(received) >= 30 and server.stats().frames_dropped > 10)
        client.close()
        stats = server.stats()
        stalled.close()
    live.stop()
    assert hello.camera.depth.width == 320
    numbers = [f.frame_number for f in received]
    # The reading client sees every frame (consecutive counters), never losing one to the
    # stalled client. How many per second this machine delivers is `auscult bench rig`'s
    # camera fps, not a test.
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))
    assert received[0].annotations["source"] in ("fresh", "derived")
    # The stalled one filled its socket buffers and then its two-frame queue: drops counted.
    assert stats.frames_dropped > 10


def test_the_child_process_renders_without_blocking_this_interpreter() -> None:
    # Open3D holds the GIL while it casts: rendering in this process would stop every other
    # thread for the length of a cast (0.1-0.5 s for 1280x720 colour). With the child process,
    # a thread ticking every millisecond keeps ticking while a render is in flight.
    pose = Pose(0.5)
    camera = l515_camera_model(seed=3, depth_resolution=(320, 240), color_resolution=(1280, 720))
    # Not niced here: the test waits for renders rather than delivering frames meanwhile.
    live = LiveL515(L515Simulator(grid_mesh((4.0, 4.0), 4), camera), pose, render_niceness=0)
    live.start()
    worst_gaps = []
    render_s = []
    try:
        process = live._process  # the camera is at rest: its render thread is idle
        assert process is not None
        for k in range(3):
            ticks: list[float] = []
            stop = threading.Event()

            def tick(ticks: list[float] = ticks, stop: threading.Event = stop) -> None:
                while not stop.is_set():
                    ticks.append(time.perf_counter())
                    time.sleep(0.001)

            ticker = threading.Thread(target=tick)
            ticker.start()
            time.sleep(0.02)
            clean = process.render(
                look_at((0.0, 0.0, 0.5 + 0.01 * k), (0.0, 0.0, 0.0)), stamp_ns=k, render_id=10 + k
            )
            stop.set()
            ticker.join()
            worst_gaps.append(float(np.diff(ticks).max()))
            render_s.append(clean.render_s)
        # And the live source re-renders a moved camera in that child (niced: may take seconds).
        renders = live.renders
        pose.set(0.45)
        _wait_for(lambda: live.renders > renders, timeout_s=60.0)
        frame = live.next_frame()
    finally:
        live.stop()
    assert clean.render_id == 12
    h, w = clean.depth_m.shape
    assert clean.depth_m[h // 2, w // 2] == pytest.approx(0.52, abs=1e-5)
    assert clean.normal_depth.shape == (h, w, 3)
    # Held here, the GIL would stop the ticker for the whole render every time (measured
    # 150-590 ms), so its worst gap would be at least the render's own duration. The least
    # disturbed of three: scheduling on a busy machine adds gaps at random, but it also slows
    # the render the gap is compared with.
    assert min(gap / took for gap, took in zip(worst_gaps, render_s, strict=True)) < 0.5
    assert frame.origin.T_base_depth_render[2, 3] == pytest.approx(0.45)
