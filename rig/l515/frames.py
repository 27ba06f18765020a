"""What the L515 driver hands to the recorder: device description and depth + colour frame pairs."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from collections.abc import Mapping

    import numpy as np
    import numpy.typing as npt


@dataclass(frozen=True, kw_only=True)
class CameraIdentity:
    """Who produced the frames, as the device reports it (recorded in the session's rig record)."""

    name: str
    serial: str
    firmware: str
    product_line: str
    backend: str
    """``device``, ``virtual`` or ``bag``."""
    depth_units_m: float
    """The device's metres per Z16 count (0.00025 on the L515), from the depth sensor."""


@dataclass(frozen=True, kw_only=True)
class FramePair:
    """One depth + colour pair, copied out of the SDK's frames.

    Attributes
    ----------
    depth_mm : ndarray, shape (H, W), uint16
        Depth in millimetres (REP-118), converted from the device's Z16 units with the depth
        sensor's scale; 0 = no return.
    color_bgr : ndarray, shape (Hc, Wc, 3), uint8
        Colour, BGR.
    depth_frame_number, color_frame_number : int
        The device's raw frame counters (gaps reveal drops).
    depth_timestamp_ms, color_timestamp_ms : float
        The device's acquisition timestamps in milliseconds, in ``timestamp_domain``.
    timestamp_domain : str
        librealsense's domain of those timestamps: ``global_time`` (device clock mapped onto the
        host's, the L515 default), ``hardware_clock`` or ``system_time``.
    receive_ns : int
        Host monotonic time (``time.monotonic_ns``) when the driver took the pair from the SDK.
    receive_wall_ns : int
        Host wall-clock time (``time.time_ns``) read at the same moment, to map device times.
    annotations : mapping
        Backend extras: for the virtual camera, where the frame came from (fresh render or
        derived, render id and age, render pose); empty for a real device.

    """

    depth_mm: npt.NDArray[np.uint16]
    color_bgr: npt.NDArray[np.uint8]
    depth_frame_number: int
    color_frame_number: int
    depth_timestamp_ms: float
    color_timestamp_ms: float
    timestamp_domain: str
    receive_ns: int
    receive_wall_ns: int
    annotations: Mapping[str, object] = field(default_factory=dict)

    @property
    def view_age_ns(self) -> int:
        """How much older the view is than the exposure, ns (0 for a real L515).

        The virtual L515 derives frames from its latest render, which lags a moving camera by up
        to one render; it reports that lag as ``render_age_s``. Subtracting this from an
        exposure or receive time gives when the scene looked like this frame, so a consumer
        waiting for a view of the arm at rest waits the same way on both cameras.
        """
        age = self.annotations.get("render_age_s")
        if isinstance(age, int | float) and age > 0:
            return round(float(age) * 1e9)
        return 0


@dataclass(frozen=True, kw_only=True)
class StreamStats:
    """What the driver has seen since :meth:`L515Camera.connect`."""

    pairs: int
    """Frame pairs delivered by :meth:`L515Camera.read`."""
    unpaired: int
    """Frames that arrived without a partner and were discarded."""
    depth_gaps: int
    """Depth frames missing according to the frame counter (dropped by device, channel or SDK)."""
    color_gaps: int
    """Colour frames missing according to the frame counter."""
