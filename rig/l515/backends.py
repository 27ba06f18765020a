"""Where the L515 driver's ``rs.device`` comes from: USB, the virtual rig, or a ``.bag`` file.

Each backend only produces a device whose sensors the driver then opens and starts exactly as it
would a real L515's; the registry :data:`BACKENDS` maps ``camera.backend`` to its class.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from rig.errors import DeviceConnectionError, DeviceError
from rig.l515.channel import FrameChannelClient
from rig.l515.frames import CameraIdentity
from rig.l515.modes import PRODUCT_LINE
from rig.l515.software_device import SoftwareL515

if TYPE_CHECKING:
    from collections.abc import Mapping

    from rig.l515.config import L515Config
    from rig.l515.wire import FrameMessage

logger = logging.getLogger(__name__)

_ANNOTATIONS_KEPT = 256
"""Frames whose annotations the virtual backend remembers (8 s at 30 fps)."""


def _info(dev: Any, key: Any, default: str = "") -> str:
    return str(dev.get_info(key)) if dev.supports(key) else default


class Backend(Protocol):
    """A source of an ``rs.device`` with a depth and a colour sensor."""

    name: str

    def open(self) -> Any:
        """Find or build the device (sensors not yet started)."""
        ...

    def start(self) -> None:
        """Called once the driver has started the sensors: let frames flow."""
        ...

    def identity(self, device: Any, depth_units_m: float) -> CameraIdentity:
        """Describe the device."""
        ...

    def annotations(self, frame_number: int) -> Mapping[str, object]:
        """Backend extras for a frame (empty unless the source provides them)."""
        ...

    def failure(self) -> str | None:
        """Why frames stopped arriving, if the backend knows; ``None`` otherwise."""
        ...

    def close(self) -> None:
        """Release what :meth:`open` acquired (after the driver stopped the sensors)."""
        ...


class DeviceBackend:
    """A real L515 on USB, selected by serial number."""

    name = "device"

    def __init__(self, rs: Any, config: L515Config) -> None:
        self._rs = rs
        self._config = config
        self._ctx: Any = None

    def open(self) -> Any:
        """The connected L515 with the requested serial (or the only one)."""
        rs = self._rs
        self._ctx = rs.context()
        found = []
        for dev in self._ctx.query_devices():
            line = _info(dev, rs.camera_info.product_line)
            name = _info(dev, rs.camera_info.name)
            if line == PRODUCT_LINE or "L515" in name:
                found.append(dev)
        serials = [_info(d, rs.camera_info.serial_number) for d in found]
        wanted = self._config.requested_serial
        if wanted is not None:
            for dev, serial in zip(found, serials, strict=True):
                if serial == wanted:
                    return dev
            raise DeviceConnectionError(
                f"no L515 with serial {wanted!r} is connected (found {serials or 'none'}); "
                "check the USB cable (USB 3) and camera.serial / $AUSCULT_L515_SERIAL"
            )
        if len(found) != 1:
            raise DeviceConnectionError(
                f"found {len(found)} L515 cameras ({serials}); set camera.serial to choose one"
                if found
                else "no L515 camera is connected; check the USB 3 cable, or use "
                "camera.backend = 'virtual' with the virtual rig"
            )
        return found[0]

    def start(self) -> None:
        """Nothing to do: a real device streams once its sensors start."""
        return

    def identity(self, device: Any, depth_units_m: float) -> CameraIdentity:
        """Name, serial, firmware and product line as the device reports them."""
        rs = self._rs
        return CameraIdentity(
            name=_info(device, rs.camera_info.name),
            serial=_info(device, rs.camera_info.serial_number),
            firmware=_info(device, rs.camera_info.firmware_version),
            product_line=_info(device, rs.camera_info.product_line),
            backend=self.name,
            depth_units_m=depth_units_m,
        )

    def annotations(self, frame_number: int) -> Mapping[str, object]:
        """A real device has no extras."""
        del frame_number
        return {}

    def failure(self) -> str | None:
        """Unknown: a real device just stops sending."""
        return None

    def close(self) -> None:
        """Drop the context."""
        self._ctx = None


class BagBackend(DeviceBackend):
    """A RealSense ``.bag`` recording played back through librealsense."""

    name = "bag"

    def __init__(self, rs: Any, config: L515Config) -> None:
        super().__init__(rs, config)
        self._playback: Any = None

    def open(self) -> Any:
        """The playback device of the recording at ``camera.endpoint``."""
        path = Path(self._config.endpoint)
        if not path.is_file():
            raise DeviceConnectionError(
                f"RealSense recording {path} does not exist; fix camera.endpoint"
            )
        self._ctx = self._rs.context()
        try:
            device = self._ctx.load_device(str(path))
        except RuntimeError as err:
            raise DeviceError(f"librealsense cannot play {path}: {err}") from err
        self._playback = device.as_playback()
        self._playback.set_real_time(self._config.playback_realtime)
        wanted = self._config.requested_serial
        serial = _info(device, self._rs.camera_info.serial_number)
        if wanted is not None and serial != wanted:
            raise DeviceError(f"{path} was recorded with serial {serial!r}, config asks {wanted!r}")
        return device

    def failure(self) -> str | None:
        """Whether playback has reached the end of the file."""
        if self._playback is not None and self._playback.current_status() == (
            self._rs.playback_status.stopped
        ):
            return f"playback of {self._config.endpoint} reached its end"
        return None

    def close(self) -> None:
        """Drop the playback device and the context."""
        self._playback = None
        self._ctx = None


class VirtualBackend:
    """The virtual rig's L515: frames from the frame channel pushed into a software device."""

    name = "virtual"

    def __init__(self, rs: Any, config: L515Config) -> None:
        self._rs = rs
        self._config = config
        self._client = FrameChannelClient(
            config.endpoint, connect_timeout_s=config.connect_timeout_s
        )
        self._device: SoftwareL515 | None = None
        self._annotations: OrderedDict[int, Mapping[str, object]] = OrderedDict()
        self._lock = threading.Lock()

    def open(self) -> Any:
        """Connect to the frame server and build the software device its HELLO describes."""
        hello = self._client.connect()
        wanted = self._config.requested_serial
        if wanted is not None and hello.device.serial != wanted:
            self._client.close()
            raise DeviceConnectionError(
                f"the virtual L515 at {self._config.endpoint} has serial "
                f"{hello.device.serial!r}, config asks {wanted!r}"
            )
        self._device = SoftwareL515(self._rs, hello.camera, device=hello.device, fps=hello.fps)
        return self._device.device

    def start(self) -> None:
        """Start pushing received frames into the software device."""
        self._client.start(self._on_frame)

    def _on_frame(self, frame: FrameMessage, received_wall_ns: int) -> None:
        device = self._device
        if device is None:
            return
        with self._lock:
            self._annotations[frame.frame_number] = frame.annotations
            while len(self._annotations) > _ANNOTATIONS_KEPT:
                self._annotations.popitem(last=False)
        device.push(
            frame_number=frame.frame_number,
            timestamp_ms=frame.stamp_ns / 1e6,
            depth_z16=frame.depth_z16,
            color_bgr=frame.color_bgr,
            arrival_ms=received_wall_ns / 1e6,
        )

    def identity(self, device: Any, depth_units_m: float) -> CameraIdentity:
        """The device as the frame server describes it."""
        del device
        hello = self._client.hello
        if hello is None:
            raise DeviceError("virtual L515 is not connected")
        d = hello.device
        return CameraIdentity(
            name=d.name,
            serial=d.serial,
            firmware=d.firmware,
            product_line=d.product_line,
            backend=self.name,
            depth_units_m=depth_units_m,
        )

    def annotations(self, frame_number: int) -> Mapping[str, object]:
        """Where the frame came from (fresh render or derived, render id and age, pose)."""
        with self._lock:
            return self._annotations.get(frame_number, {})

    def failure(self) -> str | None:
        """Why the channel ended, while it is not receiving."""
        if self._client.alive:
            return None
        return self._client.failure or "the virtual camera channel is closed"

    @property
    def frames_received(self) -> int:
        """FRAME messages received on the channel."""
        return self._client.frames_received

    def close(self) -> None:
        """Close the channel and forget the software device."""
        self._client.close()
        self._device = None


BACKENDS: Mapping[str, type[DeviceBackend | VirtualBackend]] = {
    "device": DeviceBackend,
    "virtual": VirtualBackend,
    "bag": BagBackend,
}
"""``camera.backend`` -> backend class (constructor ``(rs, config)``)."""
