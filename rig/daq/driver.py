"""The distance sensor as the rest of the rig sees it: volts in, spring compression out.

Usage::

    with DistanceSensor(DaqConfig(backend="virtual", port=49160)) as sensor:
        reading = sensor.read()
        print(reading.compression_m, reading.force_n)

Each reading averages one block of samples from the backend (see ``DaqConfig``) and converts the
mean with the calibration from the config. Backends are an explicit map from the config's
``backend`` name; a test can also hand in any ``VoltageReader``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np

from rig.daq.dwf_backend import DwfReader
from rig.daq.sim_backend import SimDaqReader
from rig.description import describe_daq
from rig.device import DeviceLifecycle

if TYPE_CHECKING:
    from collections.abc import Callable

    from formats.metadata import DeviceInfo
    from rig.daq.config import DaqConfig
    from rig.daq.reader import VoltageReader

BACKENDS: Final[dict[str, Callable[[DaqConfig], VoltageReader]]] = {
    "virtual": SimDaqReader,
    "dwfpy": DwfReader,
}
"""Every DAQ backend, by the name ``daq.backend`` uses."""


@dataclass(frozen=True, kw_only=True)
class DistanceReading:
    """One averaged reading of the distance sensor (maps to ``sensor_msgs/Range`` + force)."""

    stamp_ns: int
    """Host monotonic time at the middle of the acquisition."""
    volts: float
    volts_std: float
    """Spread of the samples: noise, or motion during the acquisition."""
    distance_m: float
    compression_m: float
    force_n: float
    """Spring rate times compression (0 when the springs are not compressed)."""
    in_range: bool
    """False when the amplifier output sits at a rail (distance beyond 60-140 mm)."""
    samples: int


class DistanceSensor(DeviceLifecycle):
    """The optical distance sensor read through a DAQ backend."""

    def __init__(self, config: DaqConfig, *, reader: VoltageReader | None = None) -> None:
        self.config = config
        self.calibration = config.calibration()
        self._reader = reader if reader is not None else BACKENDS[config.backend](config)
        self._last: DistanceReading | None = None

    def connect(self) -> None:
        """Open the backend."""
        self._reader.open()

    def close(self) -> None:
        """Close the backend."""
        self._reader.close()

    def describe(self) -> DeviceInfo:
        """The DAQ's rig-record entry (the distance sensor's is added by ``describe_rig``)."""
        return describe_daq(self.config)

    def read(self) -> DistanceReading:
        """Acquire one block, average it, convert it."""
        cfg = self.config
        block = self._reader.read(cfg.samples_per_read, cfg.sample_rate_hz)
        volts = float(np.mean(block.samples))
        calibration = self.calibration
        reading = DistanceReading(
            stamp_ns=block.start_ns + round(0.5e9 * block.samples.size / block.rate_hz),
            volts=volts,
            volts_std=float(np.std(block.samples)),
            distance_m=calibration.distance_mm(volts) / 1000.0,
            compression_m=calibration.compression_mm(volts) / 1000.0,
            force_n=calibration.force_n(volts),
            in_range=calibration.in_range(float(np.min(block.samples)))
            and calibration.in_range(float(np.max(block.samples))),
            samples=int(block.samples.size),
        )
        self._last = reading
        return reading

    @property
    def last(self) -> DistanceReading | None:
        """The most recent reading."""
        return self._last

    def age_s(self) -> float | None:
        """Seconds since the last reading's stamp (for stale-sensor monitors)."""
        if self._last is None:
            return None
        return (time.monotonic_ns() - self._last.stamp_ns) / 1e9
