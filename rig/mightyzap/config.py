"""Configuration of the MightyZap linear servo driver (the ``[servo]`` table of the rig config)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

from formats.config import ConfigTable
from rig.errors import ConfigError
from rig.mightyzap.protocol import BAUD_RATE, MAX_ID, POSITION_STEPS

if TYPE_CHECKING:
    from collections.abc import Mapping


_TABLE: Final = ConfigTable("servo")


@dataclass(frozen=True, kw_only=True)
class MightyZapConfig:
    """Which serial port, which servo, how long to wait, and how steps map to millimetres.

    ``stroke_mm`` over ``position_steps`` is the authors' conversion (``position * 4096 / 27``)
    for the L12-20PT-3. The reference also quotes a long stroke limit of 3686 steps "= 27 mm",
    which would mean 4096 steps span 30 mm; the driver logs the limits it reads from the device,
    so a unit that disagrees shows up, and this calibration can be changed here.
    """

    port: str = "/dev/ttyUSB0"
    """Serial device path (a USB-serial adapter, the IR-STS01 shield, or the simulator's pty)."""
    baud_rate: int = BAUD_RATE
    servo_id: int = 0
    timeout_s: float = 0.1
    """Longest wait for a reply. A USB-serial adapter's latency timer (often 16 ms) adds to the
    3 ms a read takes at 57600 baud, so this is generous."""
    restart_timeout_s: float = 3.0
    """How long the servo may take to answer again after a restart command."""
    stroke_mm: float = 27.0
    position_steps: int = POSITION_STEPS

    def __post_init__(self) -> None:
        if not isinstance(self.port, str) or not self.port:
            raise ConfigError(f"servo.port = {self.port!r} must be a serial device path")
        _TABLE.check_range("baud_rate", self.baud_rate, 1200, 1_000_000)
        _TABLE.check_range("servo_id", self.servo_id, 0, MAX_ID)
        _TABLE.check_range("timeout_s", self.timeout_s, 0.001, 10.0)
        _TABLE.check_range("restart_timeout_s", self.restart_timeout_s, 0.01, 60.0)
        _TABLE.check_range("stroke_mm", self.stroke_mm, 1.0, 200.0)
        _TABLE.check_range("position_steps", self.position_steps, 16, 65536)

    @property
    def mm_per_step(self) -> float:
        """Millimetres of rod travel per position step."""
        return self.stroke_mm / self.position_steps

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> MightyZapConfig:
        """Build from the ``[servo]`` TOML table; unknown keys are refused by name."""
        return _TABLE.build(cls, table)
