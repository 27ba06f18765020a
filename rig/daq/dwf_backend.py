"""DAQ backend for the Digilent Analog Discovery 2 through ``dwfpy`` (imported lazily).

``dwfpy`` installs from PyPI but needs Digilent's WaveForms runtime (``libdwf.so`` on Linux),
which no package index carries: ``import dwfpy`` succeeds without it and the first call fails.
This backend turns that into one clear error naming the runtime and where to get it.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from rig.daq.reader import VoltageBlock
from rig.errors import DeviceConnectionError, DeviceError, MissingSdkError

if TYPE_CHECKING:
    from rig.daq.config import DaqConfig

RUNTIME_HINT = (
    "Digilent's WaveForms runtime (libdwf.so) is not installed or not found: install the "
    "WaveForms package from digilent.com (it provides libdwf.so and the Adept runtime), "
    "or use daq.backend = 'virtual' with the virtual rig"
)


class DwfReader:
    """Reads one analog-input channel of an Analog Discovery 2 in single acquisitions."""

    def __init__(self, config: DaqConfig) -> None:
        self.config = config
        self._device: Any = None
        self._configured_for: tuple[int, float] | None = None

    def open(self) -> None:
        """Find and open the device, set the channel's range."""
        try:
            import dwfpy  # noqa: PLC0415 (optional SDK, imported only for this backend)
        except ImportError as err:
            raise MissingSdkError(
                f"dwfpy is not installed: pip install 'auscult[daq]' (and {RUNTIME_HINT})"
            ) from err
        serial = self.config.device_serial or None
        try:
            device = dwfpy.Device(serial_number=serial)
            device.open()
        except (OSError, AttributeError) as err:
            # The runtime's absence surfaces as FileNotFoundError (or, in other dwfpy versions,
            # as an AttributeError on the placeholder it keeps instead of the library).
            raise MissingSdkError(f"{RUNTIME_HINT} ({err})") from err
        except dwfpy.DeviceNotFound as err:
            raise DeviceConnectionError(
                f"no Analog Discovery found{' with serial ' + serial if serial else ''}: {err}; "
                "check the USB cable and that WaveForms (the GUI) is not holding the device"
            ) from err
        except dwfpy.WaveformsError as err:
            raise DeviceConnectionError(f"cannot open the Analog Discovery: {err}") from err
        try:
            device.analog_input[self.config.channel].setup(range=2 * self.config.range_v)
        except Exception as err:
            device.close()
            raise DeviceError(
                f"cannot set up Analog Discovery channel {self.config.channel}: {err}"
            ) from err
        self._device = device

    def read(self, count: int, rate_hz: float) -> VoltageBlock:
        """One single acquisition of ``count`` samples at ``rate_hz``."""
        if self._device is None:
            raise DeviceError("DAQ is not open; call open() first")
        scope = self._device.analog_input
        start = time.monotonic_ns()
        try:
            reconfigure = self._configured_for != (count, rate_hz)
            scope.single(sample_rate=rate_hz, buffer_size=count, configure=reconfigure, start=True)
            self._configured_for = (count, rate_hz)
            samples = np.asarray(scope[self.config.channel].get_data(), dtype=np.float64)
        except Exception as err:
            raise DeviceError(f"Analog Discovery acquisition failed: {err}") from err
        return VoltageBlock(samples=samples, rate_hz=rate_hz, start_ns=start)

    def close(self) -> None:
        """Close the device."""
        if self._device is not None:
            self._device.close()
        self._device = None
