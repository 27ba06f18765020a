"""Configuration of the virtual Net F/T (the ``[netft]`` table of the simulator config)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Final

from formats.config import ConfigTable
from rig.errors import ConfigError
from rig.netft.calibration import FORCE_UNITS_TO_N, TORQUE_UNITS_TO_NM
from rig.netft.protocol import RDT_PORT

if TYPE_CHECKING:
    from collections.abc import Mapping


_TABLE: Final = ConfigTable("netft", document="sim")


@dataclass(frozen=True, kw_only=True)
class NetFTSimConfig:
    """Where the virtual sensor listens and how it behaves.

    Defaults describe an Ethernet Axia80-M20 (SI-500-20) streaming at 1 kHz: ranges Fx, Fy
    ±500 N, Fz ±900 N, torques ±20 N·m; 1,000,000 counts per N and per N·m as a real Axia
    serves them. Noise and drift are of the order of the datasheet's "unloaded jumps above 0.05 %
    of full scale are abnormal" (0.25 N), i.e. a healthy sensor stays well below that.
    """

    host: str = "127.0.0.1"
    rdt_port: int = RDT_PORT
    http_port: int = 0
    """Port of the calibration page; 0 picks a free one (read it from the server)."""
    rate_hz: float = 1000.0
    """RDT output rate (``comrdtrate``); up to ``internal_rate_hz`` (the 7 kHz mode: 7000)."""
    internal_rate_hz: float = 7000.0
    """Internal sampling rate at which ``ft_sequence`` advances (older firmware: 7000/s)."""
    buffer_size: int = 10
    """Records per datagram in buffered mode (``comrdtbsiz``, 1..40)."""
    catch_up_s: float = 0.25
    """When the host wakes the send thread late, records of slots missed within this window are
    still sent (a real sensor never skips them); older ones are skipped and counted."""
    max_burst_s: float = 0.002
    """At most this much backlog is sent per wake-up (at least 2 datagrams), so catching up
    never floods a client's socket buffer."""
    force_noise_n: float = 0.03
    torque_noise_nm: float = 0.0008
    drift_force_n: float = 0.1
    """Standard deviation of the slow bias drift on each force axis."""
    drift_torque_nm: float = 0.003
    drift_time_constant_s: float = 120.0
    seed: int = 0
    counts_per_force: float = 1_000_000.0
    counts_per_torque: float = 1_000_000.0
    force_unit: str = "N"
    torque_unit: str = "Nm"
    product_name: str = "Ethernet Axia"
    firmware: str = "1.0.9"
    serial: str = "FT00000"
    ranges: tuple[float, float, float, float, float, float] = (
        500.0,
        500.0,
        900.0,
        20.0,
        20.0,
        20.0,
    )
    """Calibrated range per axis (Fx Fy Fz [force unit], Tx Ty Tz [torque unit])."""

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host:
            raise ConfigError(f"sim netft.host = {self.host!r} must be an address to bind")
        _TABLE.check_range("rdt_port", self.rdt_port, 0, 65535)
        _TABLE.check_range("http_port", self.http_port, 0, 65535)
        _TABLE.check_range("internal_rate_hz", self.internal_rate_hz, 100.0, 20_000.0)
        _TABLE.check_range("rate_hz", self.rate_hz, 1.0, self.internal_rate_hz)
        _TABLE.check_range("buffer_size", self.buffer_size, 1, 40)
        _TABLE.check_range("catch_up_s", self.catch_up_s, 0.0, 1.0)
        _TABLE.check_range("max_burst_s", self.max_burst_s, 0.0, 1.0)
        for name in ("force_noise_n", "torque_noise_nm", "drift_force_n", "drift_torque_nm"):
            _TABLE.check_range(name, getattr(self, name), 0.0, 1e3)
        _TABLE.check_range("drift_time_constant_s", self.drift_time_constant_s, 0.1, 1e6)
        _TABLE.check_range("counts_per_force", self.counts_per_force, 1e-6, 1e9)
        _TABLE.check_range("counts_per_torque", self.counts_per_torque, 1e-6, 1e9)
        if self.force_unit.lower() not in FORCE_UNITS_TO_N:
            raise ConfigError(f"sim netft.force_unit {self.force_unit!r} unknown")
        if self.torque_unit.lower() not in TORQUE_UNITS_TO_NM:
            raise ConfigError(f"sim netft.torque_unit {self.torque_unit!r} unknown")
        if len(self.ranges) != 6 or any(r <= 0 for r in self.ranges):
            raise ConfigError(f"sim netft.ranges = {self.ranges!r} must be 6 positive values")

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> NetFTSimConfig:
        """Build from a TOML table; unknown keys are refused by name."""
        _TABLE.refuse_unknown(table, (f.name for f in fields(cls)))
        values = dict(table)
        if "ranges" in values:
            values["ranges"] = tuple(values["ranges"])
        return cls(**values)
