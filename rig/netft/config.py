"""Configuration of the ATI Net F/T driver (the ``[netft]`` table of the rig config)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final, Literal

from formats.config import ConfigTable
from rig.errors import ConfigError
from rig.netft.protocol import RDT_PORT

if TYPE_CHECKING:
    from collections.abc import Mapping


_TABLE: Final = ConfigTable("netft")


@dataclass(frozen=True, kw_only=True)
class NetFTConfig:
    """Where the sensor is and how the client receives from it.

    Counts-per-unit and units are *not* here: they come from the device's calibration page at
    connect time. ``counts_per_force``/``counts_per_torque`` exist only as an override for a
    sensor whose web server is unreachable, and are recorded as such in the session.
    """

    host: str = "192.168.1.1"
    """ATI's factory-default address."""
    rdt_port: int = RDT_PORT
    http_port: int = 80
    mode: Literal["realtime", "buffered"] = "realtime"
    """``realtime`` (one record per datagram, what every client uses) or ``buffered``."""
    http_timeout_s: float = 1.0
    receive_timeout_s: float = 0.1
    """Socket timeout of the receive thread; bounds how fast it notices a stop request."""
    stale_after_s: float = 0.05
    """A sample older than this is stale (50 records at 1 kHz): monitors stop the robot."""
    queue_capacity: int = 20_000
    """Samples kept for a consumer (20 s at 1 kHz); the oldest are dropped and counted beyond."""
    receive_buffer_bytes: int = 1 << 20
    """Kernel UDP receive buffer; large enough to ride out a few hundred ms of consumer delay."""
    counts_per_force: float | None = None
    counts_per_torque: float | None = None
    force_unit: str = "N"
    torque_unit: str = "Nm"

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host.strip():
            raise ConfigError(f"netft.host = {self.host!r} must be a host name or IP address")
        _TABLE.check_range("rdt_port", self.rdt_port, 1, 65535)
        _TABLE.check_range("http_port", self.http_port, 1, 65535)
        if self.mode not in ("realtime", "buffered"):
            raise ConfigError(f"netft.mode = {self.mode!r} must be 'realtime' or 'buffered'")
        _TABLE.check_range("http_timeout_s", self.http_timeout_s, 0.01, 60.0)
        _TABLE.check_range("receive_timeout_s", self.receive_timeout_s, 0.001, 10.0)
        _TABLE.check_range("stale_after_s", self.stale_after_s, 0.001, 10.0)
        _TABLE.check_range("queue_capacity", self.queue_capacity, 1, 10_000_000)
        _TABLE.check_range("receive_buffer_bytes", self.receive_buffer_bytes, 4096, 1 << 28)
        if (self.counts_per_force is None) != (self.counts_per_torque is None):
            raise ConfigError(
                "netft.counts_per_force and netft.counts_per_torque override the calibration "
                "page together: give both or neither"
            )
        if self.counts_per_force is not None and self.counts_per_torque is not None:
            _TABLE.check_range("counts_per_force", self.counts_per_force, 1e-9, 1e12)
            _TABLE.check_range("counts_per_torque", self.counts_per_torque, 1e-9, 1e12)

    @property
    def has_calibration_override(self) -> bool:
        """True when counts-per-unit come from this config instead of the device."""
        return self.counts_per_force is not None

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> NetFTConfig:
        """Build from the ``[netft]`` TOML table; unknown keys are refused by name."""
        return _TABLE.build(cls, table)
