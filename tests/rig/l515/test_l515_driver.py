"""The driver's real pyrealsense2 path, fed by the virtual L515 over the frame channel.

Frames go simulator -> frame server -> socket -> channel client -> pyrealsense2 software device
-> syncer -> driver, so these tests exercise the very calls the driver makes on hardware.
"""

from __future__ import annotations

import socket
from typing import TYPE_CHECKING

import numpy as np
import pytest

from formats.geometry import make_transform, transform_points
from rig.errors import DeviceConnectionError, DeviceError
from rig.l515.config import L515Config
from rig.l515.driver import L515Camera
from simulator.l515.frames import FrameOrigin, NoisyFrame
from simulator.l515.live import LiveL515, LoopedFrames
from simulator.l515.noise import DepthNoise
from simulator.l515.sensors import l515_camera_model
from simulator.l515.server import L515FrameServer
from simulator.l515.simulator import L515Simulator
from simulator.scene import SceneMesh

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path

pytestmark = pytest.mark.real_time  # 30 fps / 1 kHz streams on a shared machine


TINY = {"depth_resolution": (320, 240), "color_resolution": (960, 540)}
CAMERA = l515_camera_model(seed=11, **TINY)  # type: ignore[arg-type]


def _frames(n: int, camera: object = CAMERA) -> list[NoisyFrame]:
    cam = camera  # a CameraModel
    rng = np.random.default_rng(4)
    d, c = cam.depth, cam.color  # type: ignore[attr-defined]
    origin = FrameOrigin(render_id=1, fresh=False, render_age_s=0.0, T_base_depth_render=np.eye(4))
    return [
        NoisyFrame(
            frame_number=k + 1,
            stamp_ns=0,
            t_s=0.0,
            depth_z16=rng.integers(0, 40000, (d.height, d.width), dtype=np.uint16),
            color_bgr=rng.integers(0, 256, (c.height, c.width, 3), dtype=np.uint8),
            origin=origin,
        )
        for k in range(n)
    ]


@pytest.fixture
def looped() -> Iterator[tuple[L515FrameServer, list[NoisyFrame]]]:
    frames = _frames(3)
    server = L515FrameServer(LoopedFrames(CAMERA, frames))
    server.start()
    yield server, frames
    server.stop()


def _config(endpoint: str, **kwargs: object) -> L515Config:
    return L515Config(
        backend="virtual",
        endpoint=endpoint,
        depth_resolution=(320, 240),
        color_resolution=(960, 540),
        **kwargs,  # type: ignore[arg-type]
    )


def test_frames_in_equal_frames_out(looped: tuple[L515FrameServer, list[NoisyFrame]]) -> None:
    server, frames = looped
    with L515Camera(_config(str(server.endpoint))) as cam:
        pairs = [cam.read() for _ in range(7)]
        info = cam.identity
    assert info.serial == "f0515000"
    assert info.backend == "virtual"
    assert info.depth_units_m == pytest.approx(0.00025)
    for pair in pairs:
        src = frames[(pair.depth_frame_number - 1) % 3]
        # Z16 counts of 0.25 mm become millimetres, rounded (REP-118).
        np.testing.assert_array_equal(pair.depth_mm, np.rint(src.depth_z16 * 0.25))
        np.testing.assert_array_equal(pair.color_bgr, src.color_bgr)
        assert pair.color_frame_number == pair.depth_frame_number
        assert pair.timestamp_domain == "global_time"
        assert pair.annotations["source"] == "derived"
    numbers = [p.depth_frame_number for p in pairs]
    assert numbers == list(range(numbers[0], numbers[0] + 7))


def test_intrinsics_extrinsics_and_depth_scale_come_from_the_device_profiles(
    looped: tuple[L515FrameServer, list[NoisyFrame]],
) -> None:
    server, _ = looped
    with L515Camera(_config(str(server.endpoint))) as cam:
        model = cam.camera_model
    # librealsense stores intrinsics as float32: agreement to float precision.
    for got, sent in ((model.depth, CAMERA.depth), (model.color, CAMERA.color)):
        assert (got.width, got.height, got.model) == (sent.width, sent.height, sent.model)
        np.testing.assert_allclose(
            [got.fx, got.fy, got.ppx, got.ppy], [sent.fx, sent.fy, sent.ppx, sent.ppy], rtol=1e-6
        )
    np.testing.assert_allclose(
        model.depth_to_color.T_color_depth, CAMERA.depth_to_color.T_color_depth, atol=1e-7
    )
    assert model.depth_scale_m == 0.001  # the unit of FramePair.depth_mm


def test_stamps_are_the_acquisition_times_and_receive_times_follow(
    looped: tuple[L515FrameServer, list[NoisyFrame]],
) -> None:
    server, _ = looped
    with L515Camera(_config(str(server.endpoint))) as cam:
        pairs = [cam.read() for _ in range(10)]
    stamps = np.array([p.depth_timestamp_ms for p in pairs])
    # Measured at 30 fps: periods of 33 ms give or take scheduling on a busy machine.
    assert np.median(np.diff(stamps)) == pytest.approx(1000 / 30, abs=3.0)
    for p in pairs:
        assert p.color_timestamp_ms == p.depth_timestamp_ms
        # Received after it was acquired, within a few frame periods (the syncer holds one).
        assert 0 < p.receive_wall_ns / 1e6 - p.depth_timestamp_ms < 500


def test_channel_delivers_30_fps_full_size_without_loss() -> None:
    camera = l515_camera_model(seed=2)  # 1024x768 depth + 1280x720 colour: 4.3 MB a pair
    with L515FrameServer(LoopedFrames(camera, _frames(2, camera))) as server:
        # A deep syncer queue absorbs the reader's scheduling stalls on a busy shared machine;
        # the test is about what the channel and the software device deliver.
        cfg = L515Config(backend="virtual", endpoint=str(server.endpoint), frame_queue_size=64)
        with L515Camera(cfg) as cam:
            pairs = [cam.read() for _ in range(61)]
            stats = cam.stats()
        server_stats = server.stats()
    numbers = [p.depth_frame_number for p in pairs]
    assert numbers == list(range(numbers[0], numbers[0] + 61))
    assert stats.depth_gaps == 0
    assert stats.color_gaps == 0
    assert server_stats.frames_dropped == 0
    # Acquisition stamps: 60 periods of 33.3 ms on the server's pacing grid (within 5 %).
    span_s = (pairs[-1].depth_timestamp_ms - pairs[0].depth_timestamp_ms) / 1000.0
    assert 60 / span_s == pytest.approx(30.0, rel=0.05)


def test_unix_socket_endpoint(tmp_path: Path) -> None:
    endpoint = f"unix:{tmp_path / 'l515.sock'}"
    with (
        L515FrameServer(LoopedFrames(CAMERA, _frames(1)), endpoint=endpoint),
        L515Camera(_config(endpoint)) as cam,
    ):
        assert cam.read().depth_mm.shape == (240, 320)


def test_resolution_the_device_does_not_stream_is_refused(
    looped: tuple[L515FrameServer, list[NoisyFrame]],
) -> None:
    server, _ = looped
    cfg = L515Config(backend="virtual", endpoint=str(server.endpoint))  # asks for 1024x768
    with pytest.raises(DeviceError, match=r"no depth stream at 1024x768 .* it has: Depth 320x240"):
        L515Camera(cfg).connect()


def test_serial_mismatch_is_refused(looped: tuple[L515FrameServer, list[NoisyFrame]]) -> None:
    server, _ = looped
    with pytest.raises(DeviceConnectionError, match="serial 'f0515000', config asks 'f999'"):
        L515Camera(_config(str(server.endpoint), serial="f999")).connect()


def test_nothing_listening_says_to_start_the_virtual_rig() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DeviceConnectionError, match="auscult sim up"):
        L515Camera(_config(f"tcp://127.0.0.1:{port}")).connect()


def test_server_going_away_is_a_connection_error() -> None:
    server = L515FrameServer(LoopedFrames(CAMERA, _frames(1)))
    server.start()
    with L515Camera(_config(str(server.endpoint), timeout_s=0.5)) as cam:
        cam.read()
        server.stop()

        def read_ten() -> None:
            for _ in range(10):
                cam.read()

        with pytest.raises(DeviceConnectionError, match="stopped delivering frames"):
            read_ten()


def test_rendered_plane_comes_out_of_the_driver_at_its_distance() -> None:
    v = np.array([[-2.0, -2.0, 0.0], [2.0, -2.0, 0.0], [2.0, 2.0, 0.0], [-2.0, 2.0, 0.0]])
    plane = SceneMesh(
        vertices=v,
        triangles=np.array([[0, 1, 2], [0, 2, 3]], np.int32),
        vertex_colors=np.full((4, 3), 0.5),
        reflectivity=np.full(4, 0.6),
    )
    sim = L515Simulator(plane, CAMERA, seed=1, depth_noise=DepthNoise.ideal())
    T = make_transform(np.diag([1.0, -1.0, -1.0]), [0.0, 0.0, 0.5])
    live = LiveL515(sim, lambda: T, render_process=False)
    live.start()
    try:
        with L515FrameServer(live) as server, L515Camera(_config(str(server.endpoint))) as cam:
            pair = cam.read()
            model = cam.camera_model
    finally:
        live.stop()
    assert np.all(pair.depth_mm == 500)
    assert pair.annotations["source"] == "fresh"
    # Deprojected with the driver's intrinsics and moved to base, the corners lie on z = 0.
    h, w = pair.depth_mm.shape
    pts = model.depth.deproject(
        [0, w - 1, 0], [0, 0, h - 1], pair.depth_mm[[0, 0, -1], [0, -1, 0]] / 1e3
    )
    np.testing.assert_allclose(transform_points(T, pts)[:, 2], 0.0, atol=1e-6)
