"""A pyrealsense2 software device that presents frames from any source as an L515.

It has what the driver reads from a real unit: a ``L500 Depth Sensor`` with a Z16 profile, a
read-only ``depth_units`` option (0.25 mm), an ``RGB Camera`` with a BGR8 profile, the
intrinsics of both and a registered depth-to-colour extrinsic, device info (name, serial,
firmware, product line). Frames pushed with :meth:`SoftwareL515.push` go through librealsense's
own frame objects and syncer, so the driver's code path is the one it runs on hardware.

Checked with pyrealsense2 2.54.2 (``devices.md``): ``depth_frame.get_units()`` and
``get_distance()`` return 0 for software frames, so the driver scales depth with
``sensor.as_depth_sensor().get_depth_scale()``; the pixels are copied into librealsense when a
frame is pushed, so the caller may reuse its buffers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from rig.errors import DeviceError
from rig.l515.modes import COLOR_SENSOR_NAME, DEPTH_SENSOR_NAME
from rig.l515.profiles import extrinsics_to_rs, intrinsics_to_rs

if TYPE_CHECKING:
    from formats.camera import CameraModel
    from rig.l515.frames import CameraIdentity


class SoftwareL515:
    """An ``rs.software_device`` shaped like an L515.

    Parameters
    ----------
    rs : module
        The imported ``pyrealsense2``.
    camera : CameraModel
        Intrinsics, extrinsic, and ``depth_scale_m`` = the device's Z16 unit.
    device : CameraIdentity
        Name, serial, firmware and product line to register.
    fps : int
        Frame rate of both stream profiles.

    """

    def __init__(self, rs: Any, camera: CameraModel, *, device: CameraIdentity, fps: int) -> None:
        self._rs = rs
        self.camera = camera
        self.device = rs.software_device()
        self.depth_sensor = self.device.add_sensor(DEPTH_SENSOR_NAME)
        self.color_sensor = self.device.add_sensor(COLOR_SENSOR_NAME)
        self.depth_profile = self._add_stream(
            sensor=self.depth_sensor,
            stream=rs.stream.depth,
            fmt=rs.format.z16,
            bpp=2,
            camera=camera,
            fps=fps,
            uid=0,
        )
        self.color_profile = self._add_stream(
            sensor=self.color_sensor,
            stream=rs.stream.color,
            fmt=rs.format.bgr8,
            bpp=3,
            camera=camera,
            fps=fps,
            uid=1,
        )
        self.depth_sensor.add_read_only_option(rs.option.depth_units, camera.depth_scale_m)
        self.depth_profile.register_extrinsics_to(
            self.color_profile, extrinsics_to_rs(rs, camera.depth_to_color.T_color_depth)
        )
        for key, value in (
            (rs.camera_info.name, device.name),
            (rs.camera_info.serial_number, device.serial),
            (rs.camera_info.firmware_version, device.firmware),
            (rs.camera_info.product_line, device.product_line),
        ):
            self.device.register_info(key, value)
        self.device.create_matcher(rs.matchers.default)

    def _add_stream(
        self,
        *,
        sensor: Any,
        stream: Any,
        fmt: Any,
        bpp: int,
        camera: CameraModel,
        fps: int,
        uid: int,
    ) -> Any:
        rs = self._rs
        intr = camera.depth if stream == rs.stream.depth else camera.color
        vs = rs.video_stream()
        vs.type = stream
        vs.index = 0
        vs.uid = uid
        vs.width = intr.width
        vs.height = intr.height
        vs.fps = fps
        vs.bpp = bpp
        vs.fmt = fmt
        vs.intrinsics = intrinsics_to_rs(rs, intr)
        return sensor.add_video_stream(vs, True).as_video_stream_profile()

    def push(
        self,
        *,
        frame_number: int,
        timestamp_ms: float,
        depth_z16: npt.NDArray[np.uint16],
        color_bgr: npt.NDArray[np.uint8],
        arrival_ms: float | None = None,
    ) -> None:
        """Inject one depth + colour pair (timestamps in the ``global_time`` domain, as an L515).

        Parameters
        ----------
        frame_number : int
            The device frame counter, for both frames (also set as ``frame_counter`` metadata).
        timestamp_ms : float
            Acquisition time, host wall clock in milliseconds (what an L515's global timestamp is).
        depth_z16 : ndarray, shape (H, W), uint16
            Depth in the device's units.
        color_bgr : ndarray, shape (Hc, Wc, 3), uint8
            Colour, BGR.
        arrival_ms : float, optional
            Host time the frame arrived (``time_of_arrival`` metadata).

        """
        rs = self._rs
        d, c = self.camera.depth, self.camera.color
        if depth_z16.shape != (d.height, d.width) or color_bgr.shape != (c.height, c.width, 3):
            raise DeviceError(
                f"frame {frame_number} has depth {depth_z16.shape} and colour {color_bgr.shape}; "
                f"the device streams ({d.height}, {d.width}) and ({c.height}, {c.width}, 3)"
            )
        for sensor, profile, pixels, bpp in (
            (self.depth_sensor, self.depth_profile, depth_z16, 2),
            (self.color_sensor, self.color_profile, color_bgr, 3),
        ):
            sensor.set_metadata(rs.frame_metadata_value.frame_counter, int(frame_number))
            sensor.set_metadata(
                rs.frame_metadata_value.frame_timestamp, round(timestamp_ms * 1000.0)
            )
            if arrival_ms is not None:
                sensor.set_metadata(rs.frame_metadata_value.time_of_arrival, round(arrival_ms))
            frame = rs.software_video_frame()
            frame.pixels = np.ascontiguousarray(pixels)
            frame.bpp = bpp
            frame.stride = bpp * pixels.shape[1]
            frame.timestamp = float(timestamp_ms)
            frame.domain = rs.timestamp_domain.global_time
            frame.frame_number = int(frame_number)
            frame.profile = profile
            sensor.on_video_frame(frame)
