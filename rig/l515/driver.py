"""The L515 camera driver: depth + colour frame pairs through pyrealsense2's own frame path.

Usage::

    with L515Camera(L515Config(backend="virtual", endpoint="tcp://127.0.0.1:50515")) as cam:
        model = cam.camera_model          # intrinsics + extrinsic read from the device profiles
        pair = cam.read()                 # FramePair: depth in mm, BGR colour, counters, stamps

Whatever the backend (a real L515, the virtual rig's software device, a ``.bag``), the driver
picks the configured Z16 and BGR8 profiles from the device's two sensors, reads their intrinsics
and ``get_extrinsics_to`` from those profiles and the depth unit from the depth sensor
(``get_depth_scale``: a software frame's ``get_units()`` is 0 in pyrealsense2 2.54.2), opens and
starts both sensors into one ``rs.syncer`` and pairs what it delivers. A pair the syncer splits
(it does at start-up) is re-paired when the partner's timestamp is within one frame period.
Depth leaves as millimetres (REP-118), colour as BGR; the raw frame counters, the device
timestamps and the host receive time travel along.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import numpy.typing as npt

from formats.camera import CameraModel, DepthToColor
from rig.description import describe_camera
from rig.device import DeviceLifecycle
from rig.errors import DeviceConnectionError, DeviceError, DeviceTimeoutError, MissingSdkError
from rig.l515.backends import BACKENDS, Backend
from rig.l515.frames import CameraIdentity, FramePair, StreamStats
from rig.l515.profiles import extrinsics_from_rs, find_profile, intrinsics_from_rs

if TYPE_CHECKING:
    from collections.abc import Iterator

    from formats.metadata import DeviceInfo
    from rig.l515.config import L515Config

logger = logging.getLogger(__name__)

_INSTALL_HINT = (
    "pyrealsense2 is not installed; install the L515-capable SDK with "
    "`pip install pyrealsense2==2.54.2.5684` (newer wheels cannot enumerate an L515)"
)


class PlaybackEndedError(DeviceError):
    """A ``.bag`` recording has no more frames."""


def import_pyrealsense2() -> Any:
    """The ``pyrealsense2`` module, or a :class:`MissingSdkError` saying how to install it."""
    try:
        import pyrealsense2 as rs  # noqa: PLC0415 - hardware SDKs are imported lazily
    except ImportError as err:
        raise MissingSdkError(_INSTALL_HINT) from err
    return rs


class _Frame:
    """The parts of an SDK frame the pairing needs, copied out so the SDK frame can be released."""

    __slots__ = ("number", "pixels", "timestamp_ms")

    def __init__(self, number: int, timestamp_ms: float, pixels: npt.NDArray[Any]) -> None:
        self.number = number
        self.timestamp_ms = timestamp_ms
        self.pixels = pixels


def _sensor_with(device: Any, stream: Any) -> Any:
    """The device's first sensor offering ``stream`` (a software sensor is not typed as colour)."""
    for sensor in device.query_sensors():
        if any(p.stream_type() == stream for p in sensor.get_stream_profiles()):
            return sensor
    raise DeviceError(
        f"the camera has no sensor with a {stream.name} stream; is it an L515 (or a recording "
        "with depth and colour)?"
    )


class L515Camera(DeviceLifecycle):
    """One L515 (real, virtual or played back). Not thread-safe: read from one thread.

    Parameters
    ----------
    config : L515Config
        Backend, serial, resolutions, rate and buffering.

    """

    def __init__(self, config: L515Config) -> None:
        self.config = config
        self._rs: Any = None
        self._backend: Backend | None = None
        self._sensors: list[Any] = []
        self._syncer: Any = None
        self._camera_model: CameraModel | None = None
        self._identity: CameraIdentity | None = None
        self._mm_per_count = 1.0
        self._color_is_rgb = False
        self._domain = "unknown"
        self._pending_depth: _Frame | None = None
        self._pending_color: _Frame | None = None
        self._last_depth = -1
        self._last_color = -1
        self._pairs = 0
        self._unpaired = 0
        self._depth_gaps = 0
        self._color_gaps = 0

    # -- lifecycle ------------------------------------------------------------------------------

    def connect(self) -> CameraIdentity:
        """Open the device, choose the profiles, read calibration, start streaming."""
        if self._backend is not None:
            raise DeviceError("L515 driver is already connected; close() it first")
        rs = import_pyrealsense2()
        self._rs = rs
        backend: Backend = BACKENDS[self.config.backend](rs, self.config)
        self._backend = backend
        try:
            device = backend.open()
            self._start_sensors(rs, device, backend)
            backend.start()
        except RuntimeError as err:
            self.close()
            raise DeviceError(f"librealsense failed to start the L515: {err}") from err
        except BaseException:
            self.close()
            raise
        assert self._identity is not None
        logger.info(
            "L515 %s (%s, firmware %s) via %s: depth %dx%d, colour %dx%d @ %d fps",
            self._identity.serial,
            self._identity.name,
            self._identity.firmware,
            backend.name,
            *self.config.depth_resolution,
            *self.config.color_resolution,
            self.config.fps,
        )
        return self._identity

    def _start_sensors(self, rs: Any, device: Any, backend: Backend) -> None:
        depth_sensor = _sensor_with(device, rs.stream.depth)
        color_sensor = _sensor_with(device, rs.stream.color)
        cfg = self.config
        depth_profile = find_profile(
            depth_sensor,
            stream=rs.stream.depth,
            formats=(rs.format.z16,),
            size=cfg.depth_resolution,
            fps=cfg.fps,
        )
        color_profile = find_profile(
            color_sensor,
            stream=rs.stream.color,
            formats=(rs.format.bgr8, rs.format.rgb8),
            size=cfg.color_resolution,
            fps=cfg.fps,
        )
        self._color_is_rgb = color_profile.format() == rs.format.rgb8
        units = float(depth_sensor.as_depth_sensor().get_depth_scale())
        if not 0.0 < units < 1.0:
            raise DeviceError(
                f"the depth sensor reports a depth scale of {units} m per count; expected "
                "0.00025 (L515) — the device or its software device is misconfigured"
            )
        self._mm_per_count = units * 1000.0
        T_color_depth = extrinsics_from_rs(depth_profile.get_extrinsics_to(color_profile))
        self._camera_model = CameraModel(
            depth=intrinsics_from_rs(depth_profile.get_intrinsics()),
            color=intrinsics_from_rs(color_profile.get_intrinsics()),
            depth_to_color=DepthToColor(T_color_depth=T_color_depth),
            depth_scale_m=0.001,
        )
        self._identity = backend.identity(device, units)
        self._syncer = rs.syncer(self.config.frame_queue_size)
        for sensor, profile in ((depth_sensor, depth_profile), (color_sensor, color_profile)):
            sensor.open(profile)
            self._sensors.append(sensor)
        for sensor in self._sensors:
            sensor.start(self._syncer)

    def close(self) -> None:
        """Stop and close the sensors, release the backend. Safe to call twice."""
        for sensor in self._sensors:
            for action in (sensor.stop, sensor.close):
                try:
                    action()
                except RuntimeError as err:
                    logger.debug("L515 sensor %s on close: %s", action.__name__, err)
        self._sensors = []
        self._syncer = None
        if self._backend is not None:
            self._backend.close()
            self._backend = None

    # -- what the device said -------------------------------------------------------------------

    @property
    def camera_model(self) -> CameraModel:
        """Intrinsics and extrinsic from the device profiles.

        ``depth_scale_m`` is 1 mm, the unit of :attr:`FramePair.depth_mm`.
        """
        if self._camera_model is None:
            raise DeviceError("L515 driver is not connected; call connect() first")
        return self._camera_model

    @property
    def identity(self) -> CameraIdentity:
        """Name, serial, firmware and depth unit of the connected device."""
        if self._identity is None:
            raise DeviceError("L515 driver is not connected; call connect() first")
        return self._identity

    def describe(self) -> DeviceInfo:
        """The camera's rig-record entry, from its identity."""
        return describe_camera(self.identity)

    def stats(self) -> StreamStats:
        """Pairs delivered, frames discarded unpaired, and counter gaps per stream."""
        return StreamStats(
            pairs=self._pairs,
            unpaired=self._unpaired,
            depth_gaps=self._depth_gaps,
            color_gaps=self._color_gaps,
        )

    # -- frames ---------------------------------------------------------------------------------

    def read(self, timeout_s: float | None = None) -> FramePair:
        """The next depth + colour pair, waiting up to ``timeout_s`` (default: the config's)."""
        if self._syncer is None or self._backend is None:
            raise DeviceError("L515 driver is not connected; call connect() first")
        timeout = self.config.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout
        period_ms = 1000.0 / self.config.fps
        while True:
            remaining_ms = int(max(0.0, deadline - time.monotonic()) * 1000.0)
            ok, frameset = self._syncer.try_wait_for_frames(max(remaining_ms, 1))
            if not ok:
                raise self._timeout_error(timeout)
            depth = frameset.get_depth_frame()
            color = frameset.get_color_frame()
            d = self._copy_depth(depth) if depth else None
            c = self._copy_color(color) if color else None
            del depth, color, frameset
            pair = self._match(d, c, period_ms)
            if pair is not None:
                return pair

    def _match(self, d: _Frame | None, c: _Frame | None, period_ms: float) -> FramePair | None:
        """A pair from this frameset, or from it and an earlier lone frame; else ``None``."""
        if d is not None and c is not None:
            return self._pair(d, c)
        if d is not None:
            if self._pending_depth is not None:
                self._unpaired += 1
            self._pending_depth = d
        if c is not None:
            if self._pending_color is not None:
                self._unpaired += 1
            self._pending_color = c
        pd, pc = self._pending_depth, self._pending_color
        if pd is None or pc is None:
            return None
        if abs(pd.timestamp_ms - pc.timestamp_ms) <= period_ms:
            return self._pair(pd, pc)
        # Keep the newer one; the older will never find a partner.
        if pd.timestamp_ms < pc.timestamp_ms:
            self._pending_depth = None
        else:
            self._pending_color = None
        self._unpaired += 1
        return None

    def frames(self) -> Iterator[FramePair]:
        """Pairs until the source ends (a ``.bag`` played through) or fails."""
        while True:
            try:
                yield self.read()
            except PlaybackEndedError:
                return

    def _timeout_error(self, timeout_s: float) -> DeviceError:
        reason = self._backend.failure() if self._backend is not None else None
        if reason is not None and self.config.backend == "bag":
            return PlaybackEndedError(reason)
        if reason is not None:
            return DeviceConnectionError(f"L515 stopped delivering frames: {reason}")
        return DeviceTimeoutError(
            f"no L515 frame pair within {timeout_s:.2f} s (config camera.timeout_s); check the "
            "USB 3 connection or, for the virtual camera, that the simulator is running"
        )

    def _copy_depth(self, frame: Any) -> _Frame:
        raw = np.asanyarray(frame.get_data())
        if self._mm_per_count == 1.0:
            mm = np.array(raw, dtype=np.uint16)
        else:
            scaled = raw.astype(np.float32) * np.float32(self._mm_per_count)
            np.rint(scaled, out=scaled)
            np.clip(scaled, 0.0, 65535.0, out=scaled)
            mm = scaled.astype(np.uint16)
        self._domain = frame.get_frame_timestamp_domain().name
        return _Frame(int(frame.get_frame_number()), float(frame.get_timestamp()), mm)

    def _copy_color(self, frame: Any) -> _Frame:
        pixels = np.asanyarray(frame.get_data())
        bgr = cv2.cvtColor(pixels, cv2.COLOR_RGB2BGR) if self._color_is_rgb else np.array(pixels)
        return _Frame(int(frame.get_frame_number()), float(frame.get_timestamp()), bgr)

    def _pair(self, d: _Frame, c: _Frame) -> FramePair:
        self._pending_depth = None
        self._pending_color = None
        if self._last_depth >= 0 and d.number > self._last_depth + 1:
            self._depth_gaps += d.number - self._last_depth - 1
        if self._last_color >= 0 and c.number > self._last_color + 1:
            self._color_gaps += c.number - self._last_color - 1
        self._last_depth = max(self._last_depth, d.number)
        self._last_color = max(self._last_color, c.number)
        self._pairs += 1
        assert self._backend is not None
        return FramePair(
            depth_mm=d.pixels,
            color_bgr=c.pixels,
            depth_frame_number=d.number,
            color_frame_number=c.number,
            depth_timestamp_ms=d.timestamp_ms,
            color_timestamp_ms=c.timestamp_ms,
            timestamp_domain=self._domain,
            receive_ns=time.monotonic_ns(),
            receive_wall_ns=time.time_ns(),
            annotations=self._backend.annotations(d.number),
        )
