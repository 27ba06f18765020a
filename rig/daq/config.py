"""Configuration of the distance sensor's DAQ (the ``[daq]`` table of the rig config)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final, Literal

from formats.config import ConfigTable
from rig.daq.distance import DistanceCalibration
from rig.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Mapping


_TABLE: Final = ConfigTable("daq")


@dataclass(frozen=True, kw_only=True)
class DaqConfig:
    """Which backend reads the voltage, how it samples, and the sensor's calibration.

    Each reading averages ``samples_per_read`` samples taken at ``sample_rate_hz`` (default 32 at
    100 kHz: 0.32 ms, well inside a 5 ms spring-loop period, and it averages the amplifier's
    150 µs update and the ADC's noise down by about sqrt(32)).
    """

    backend: Literal["virtual", "dwfpy"] = "dwfpy"
    host: str = "127.0.0.1"
    """``virtual`` backend: where the simulator's DAQ server listens."""
    port: int = 49160
    device_serial: str = ""
    """``dwfpy`` backend: serial number of the Analog Discovery 2 (empty: the first found)."""
    channel: int = 0
    range_v: float = 25.0
    """Input range half-span: the AD2's ranges are ±2.5 V and ±25 V, so a ±4 V signal needs 25."""
    samples_per_read: int = 32
    sample_rate_hz: float = 100_000.0
    timeout_s: float = 0.1
    mm_per_volt: float = 10.0
    mm_at_zero_volts: float = 100.0
    zero_compression_distance_mm: float = 120.0
    spring_rate_n_per_mm: float = 0.9

    def __post_init__(self) -> None:
        if self.backend not in ("virtual", "dwfpy"):
            raise ConfigError(f"daq.backend = {self.backend!r} must be 'virtual' or 'dwfpy'")
        _TABLE.check_range("port", self.port, 1, 65535)
        _TABLE.check_range("channel", self.channel, 0, 15)
        _TABLE.check_range("range_v", self.range_v, 0.1, 50.0)
        _TABLE.check_range("samples_per_read", self.samples_per_read, 1, 4096)
        _TABLE.check_range("sample_rate_hz", self.sample_rate_hz, 1.0, 100e6)
        _TABLE.check_range("timeout_s", self.timeout_s, 0.001, 10.0)
        self.calibration()  # validates the calibration fields

    def calibration(self) -> DistanceCalibration:
        """The sensor line and spring constants."""
        return DistanceCalibration(
            mm_per_volt=self.mm_per_volt,
            mm_at_zero_volts=self.mm_at_zero_volts,
            zero_compression_distance_mm=self.zero_compression_distance_mm,
            spring_rate_n_per_mm=self.spring_rate_n_per_mm,
        )

    @property
    def acquisition_s(self) -> float:
        """How long one reading's samples take to acquire."""
        return self.samples_per_read / self.sample_rate_hz

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> DaqConfig:
        """Build from the ``[daq]`` TOML table; unknown keys are refused by name."""
        return _TABLE.build(cls, table)
