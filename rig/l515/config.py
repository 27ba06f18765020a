"""Configuration of the L515 camera driver (the ``[camera]`` table of the rig config).

``backend`` says where frames come from; everything after that (profile selection, the syncer,
frame objects, intrinsics, units) is the same code path:

- ``"device"``: a real L515 over USB, chosen by ``serial`` (or ``$AUSCULT_L515_SERIAL``, or the
  only one connected);
- ``"virtual"``: the virtual rig's L515 at ``endpoint`` (``tcp://127.0.0.1:50515`` or
  ``unix:/run/auscult/l515.sock``), fed into a pyrealsense2 software device;
- ``"bag"``: a RealSense ``.bag`` recording at ``endpoint`` (a file path), played back.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final, Literal

from formats.config import ConfigTable
from rig.errors import ConfigError
from rig.l515.modes import COLOR_RESOLUTIONS, DEPTH_RESOLUTIONS, FRAME_RATES

if TYPE_CHECKING:
    from collections.abc import Mapping

Backend = Literal["device", "virtual", "bag"]
BACKENDS: tuple[Backend, ...] = ("device", "virtual", "bag")
SERIAL_ENV = "AUSCULT_L515_SERIAL"


_TABLE: Final = ConfigTable("camera")


def _resolution(name: str, value: object) -> tuple[int, int]:
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
    ):
        raise ConfigError(f"camera.{name} = {value!r} must be [width, height] in pixels")
    return (int(value[0]), int(value[1]))


@dataclass(frozen=True, kw_only=True)
class L515Config:
    """Which camera, which streams, and how the driver buffers them."""

    backend: Backend = "device"
    serial: str | None = None
    """The unit's serial number; ``None``: ``$AUSCULT_L515_SERIAL`` or the only L515 connected.
    For ``virtual`` and ``bag`` it is checked against what the source reports when given."""
    endpoint: str = ""
    """``virtual``: the frame channel address; ``bag``: the recording's path; unused otherwise."""
    depth_resolution: tuple[int, int] = (1024, 768)
    color_resolution: tuple[int, int] = (1280, 720)
    fps: int = 30
    strict_modes: bool = True
    """Refuse resolutions the L515 does not have (turn off to play back other cameras' bags)."""
    frame_queue_size: int = 4
    """Framesets the syncer holds for a slow consumer before dropping the oldest."""
    timeout_s: float = 2.0
    """How long :meth:`L515Camera.read` waits for a frame pair."""
    connect_timeout_s: float = 5.0
    playback_realtime: bool = True
    """``bag``: play at the recorded rate (False: as fast as frames are read)."""

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ConfigError(f"camera.backend = {self.backend!r} must be one of {BACKENDS}")
        object.__setattr__(
            self, "depth_resolution", _resolution("depth_resolution", self.depth_resolution)
        )
        object.__setattr__(
            self, "color_resolution", _resolution("color_resolution", self.color_resolution)
        )
        if self.strict_modes and self.depth_resolution not in DEPTH_RESOLUTIONS:
            raise ConfigError(
                f"camera.depth_resolution = {list(self.depth_resolution)} is not an L515 depth "
                f"mode; choose one of {[list(r) for r in DEPTH_RESOLUTIONS]}"
            )
        if self.strict_modes and self.color_resolution not in COLOR_RESOLUTIONS:
            raise ConfigError(
                f"camera.color_resolution = {list(self.color_resolution)} is not an L515 colour "
                f"mode; choose one of {[list(r) for r in COLOR_RESOLUTIONS]}"
            )
        if self.strict_modes and self.fps not in FRAME_RATES:
            raise ConfigError(f"camera.fps = {self.fps!r} must be one of {FRAME_RATES}")
        if not isinstance(self.fps, int) or isinstance(self.fps, bool) or not 1 <= self.fps <= 90:
            raise ConfigError(f"camera.fps = {self.fps!r} must be an integer in [1, 90]")
        if self.backend in ("virtual", "bag") and not self.endpoint:
            what = "tcp://127.0.0.1:PORT or unix:PATH" if self.backend == "virtual" else "a path"
            raise ConfigError(f"camera.backend = {self.backend!r} needs camera.endpoint ({what})")
        _TABLE.check_range("frame_queue_size", self.frame_queue_size, 1, 64)
        _TABLE.check_range("timeout_s", self.timeout_s, 0.01, 60.0)
        _TABLE.check_range("connect_timeout_s", self.connect_timeout_s, 0.1, 120.0)

    @property
    def requested_serial(self) -> str | None:
        """The serial to insist on: the configured one, else ``$AUSCULT_L515_SERIAL`` (devices)."""
        if self.serial:
            return self.serial
        if self.backend == "device":
            return os.environ.get(SERIAL_ENV) or None
        return None

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> L515Config:
        """Build from the ``[camera]`` TOML table; unknown keys are refused by name."""
        return _TABLE.build(cls, table)
