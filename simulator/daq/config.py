"""Configuration of the virtual DAQ (the ``[daq]`` table of the sim config)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

from formats.config import ConfigTable
from rig.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Mapping


_TABLE: Final = ConfigTable("daq", document="sim")


@dataclass(frozen=True, kw_only=True)
class DaqSimConfig:
    """Where the virtual DAQ listens and what its analog front end does to the signal.

    Defaults mimic an Analog Discovery 2 on its ±25 V range: 14 bits over 50 V is a 3.05 mV step
    (0.03 mm of the distance sensor), with about 2 mV of input noise so that averaging works.
    """

    host: str = "127.0.0.1"
    port: int = 0
    """0 picks a free port (read it from the server)."""
    range_v: float = 25.0
    bits: int = 14
    noise_v: float = 0.002
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host:
            raise ConfigError(f"sim daq.host = {self.host!r} must be an address to bind")
        _TABLE.check_range("port", self.port, 0, 65535)
        _TABLE.check_range("range_v", self.range_v, 0.1, 100.0)
        _TABLE.check_range("bits", self.bits, 1, 24)
        _TABLE.check_range("noise_v", self.noise_v, 0.0, 10.0)

    @property
    def lsb_v(self) -> float:
        """One ADC step."""
        return 2.0 * self.range_v / (1 << self.bits)

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> DaqSimConfig:
        """Build from a TOML table; unknown keys are refused by name."""
        return _TABLE.build(cls, table)
