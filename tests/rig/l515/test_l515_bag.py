"""Playback of a real RealSense recording through the same driver path, and the software device."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pyrealsense2 as rs
import pytest

from rig.errors import DeviceConnectionError, DeviceError
from rig.l515.config import L515Config
from rig.l515.driver import L515Camera, PlaybackEndedError
from rig.l515.profiles import extrinsics_from_rs, intrinsics_from_rs
from rig.l515.software_device import SoftwareL515
from simulator.l515.sensors import l515_camera_model
from simulator.l515.server import virtual_device_info

if TYPE_CHECKING:
    from pathlib import Path

BAG = "realsense/single_depth_color_640x480.bag"


def _bag_config(path: Path, **kwargs: object) -> L515Config:
    return L515Config(
        backend="bag",
        endpoint=str(path),
        depth_resolution=(640, 480),
        color_resolution=(640, 480),
        fps=6,
        strict_modes=False,
        playback_realtime=False,
        timeout_s=1.0,
        **kwargs,  # type: ignore[arg-type]
    )


def test_real_d435_recording_plays_through_the_driver(shared_data: Path) -> None:
    with L515Camera(_bag_config(shared_data / BAG)) as cam:
        info = cam.identity
        model = cam.camera_model
        pairs = list(cam.frames())
        stats = cam.stats()
    # The recording's own device and calibration (a D435, 1 mm depth units).
    assert info.name == "Intel RealSense D435"
    assert info.serial == "728612070259"
    assert info.depth_units_m == pytest.approx(0.001)
    assert model.depth.fx == pytest.approx(390.431, abs=1e-3)
    assert model.color.ppx == pytest.approx(319.939, abs=1e-3)
    # The recorded extrinsic: the colour imager 14.3 mm from the depth origin.
    assert model.depth_to_color.T_color_depth[0, 3] == pytest.approx(0.0143113, abs=1e-6)
    # Two depth frames and one colour frame, 100 ms apart at 6 fps: the syncer delivers them
    # apart and the driver re-pairs the colour frame with a depth frame within one period.
    assert len(pairs) == 1
    assert stats.pairs == 1
    assert abs(pairs[0].depth_timestamp_ms - pairs[0].color_timestamp_ms) < 1000 / 6
    pair = pairs[0]
    assert pair.depth_mm.shape == (480, 640)
    assert pair.color_bgr.shape == (480, 640, 3)
    # 1 mm units: millimetres are the raw counts; a real scene has valid depth within 4 m.
    valid = pair.depth_mm[pair.depth_mm > 0]
    assert valid.size > 0.5 * pair.depth_mm.size
    assert 200 < np.median(valid) < 4000
    assert pair.timestamp_domain == "hardware_clock"


def test_colour_of_an_rgb8_recording_is_converted_to_bgr(shared_data: Path) -> None:
    ctx = rs.context()
    playback = ctx.load_device(str(shared_data / BAG))
    playback.as_playback().set_real_time(False)
    color_sensor = next(s for s in playback.query_sensors() if s.is_color_sensor())
    profile = color_sensor.get_stream_profiles()[0]
    queue = rs.frame_queue(4)
    color_sensor.open(profile)
    color_sensor.start(queue)
    rgb = np.array(queue.wait_for_frame(2000).get_data())
    color_sensor.stop()
    color_sensor.close()
    with L515Camera(_bag_config(shared_data / BAG)) as cam:
        pair = next(cam.frames())
    np.testing.assert_array_equal(pair.color_bgr, rgb[:, :, ::-1])


def test_missing_recording_and_wrong_modes_are_named(shared_data: Path, tmp_path: Path) -> None:
    with pytest.raises(DeviceConnectionError, match="does not exist"):
        L515Camera(_bag_config(tmp_path / "none.bag")).connect()
    cfg = L515Config(
        backend="bag",
        endpoint=str(shared_data / BAG),
        depth_resolution=(1024, 768),
        color_resolution=(640, 480),
        fps=6,
        strict_modes=False,
    )
    with pytest.raises(DeviceError, match="Depth 640x480 Z16 @6"):
        L515Camera(cfg).connect()


def test_reading_past_the_end_of_a_recording_says_so(shared_data: Path) -> None:
    with L515Camera(_bag_config(shared_data / BAG)) as cam:
        cam.read()
        with pytest.raises(PlaybackEndedError, match="reached its end"):
            cam.read()


def test_software_device_reports_what_a_real_l515_reports() -> None:
    camera = l515_camera_model(seed=6, color_distortion=True)
    sw = SoftwareL515(rs, camera, device=virtual_device_info("f0123456"), fps=30)
    assert sw.device.get_info(rs.camera_info.serial_number) == "f0123456"
    assert sw.device.get_info(rs.camera_info.product_line) == "L500"
    assert sw.depth_sensor.get_info(rs.camera_info.name) == "L500 Depth Sensor"
    assert sw.color_sensor.get_info(rs.camera_info.name) == "RGB Camera"
    # The read-only depth unit is what the driver must use (get_depth_scale, float32).
    assert sw.depth_sensor.as_depth_sensor().get_depth_scale() == pytest.approx(0.00025)
    assert sw.depth_sensor.is_option_read_only(rs.option.depth_units)
    depth = intrinsics_from_rs(sw.depth_profile.get_intrinsics())
    color = intrinsics_from_rs(sw.color_profile.get_intrinsics())
    assert depth.model == "none"
    assert color.model == "inverse_brown_conrady"
    np.testing.assert_allclose(color.coeffs, camera.color.coeffs, rtol=1e-6)
    np.testing.assert_allclose(
        extrinsics_from_rs(sw.depth_profile.get_extrinsics_to(sw.color_profile)),
        camera.depth_to_color.T_color_depth,
        atol=1e-7,
    )


def test_software_depth_frames_report_zero_units_as_devices_md_warns() -> None:
    # pyrealsense2 2.54.2: a software depth frame's get_units() is 0, which is why the driver
    # scales with the sensor's depth scale. If this starts failing, the SDK changed.
    camera = l515_camera_model(seed=6, depth_resolution=(320, 240), color_resolution=(960, 540))
    sw = SoftwareL515(rs, camera, device=virtual_device_info(), fps=30)
    queue = rs.frame_queue(2)
    sw.depth_sensor.open(sw.depth_profile)
    sw.depth_sensor.start(queue)
    sw.push(
        frame_number=1,
        timestamp_ms=1.0,
        depth_z16=np.full((240, 320), 2000, np.uint16),
        color_bgr=np.zeros((540, 960, 3), np.uint8),
    )
    frame = queue.wait_for_frame(2000).as_depth_frame()
    assert frame.get_units() == 0.0
    assert np.asanyarray(frame.get_data())[0, 0] == 2000
    del frame
    sw.depth_sensor.stop()
    sw.depth_sensor.close()
