"""Configuration of the virtual MightyZap L12-20PT-3 (the ``[servo]`` table of the sim config)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Final

from formats.config import ConfigTable
from rig.errors import ConfigError
from rig.mightyzap.protocol import BAUD_RATE, MAX_ID, POSITION_STEPS

if TYPE_CHECKING:
    from collections.abc import Mapping


_TABLE: Final = ConfigTable("servo", document="sim")


@dataclass(frozen=True, kw_only=True)
class MightyZapSimConfig:
    """The servo's mechanics, its overload protection and its serial behaviour.

    Datasheet values for the L12-20PT-3: 27 mm stroke, 4096 position steps, rated load 20 N,
    no-load speed 80 mm/s, 12 V. The motor model is a straight torque-speed line: speed falls
    from ``no_load_speed_mm_s`` at no load to zero at ``stall_force_n`` when the rod pushes
    against the load; duty (the motor operating rate) is the load over ``rated_load_n``, or the
    speed fraction while travelling, whichever is larger. Above ``overload_duty`` for an
    accumulated ``overload_time_s`` the servo shuts down (force off, ERROR bit 5) until a restart
    command. The servo is not self-locking: with force off, a load above
    ``backdrive_friction_n`` pushes the rod back.
    """

    servo_id: int = 0
    baud_rate: int = BAUD_RATE
    stroke_mm: float = 27.0
    position_steps: int = POSITION_STEPS
    no_load_speed_mm_s: float = 80.0
    stall_force_n: float = 40.0
    rated_load_n: float = 20.0
    overload_duty: float = 0.5
    overload_time_s: float = 30.0
    overload_recovery_per_s: float = 0.0
    """How fast the accumulated overload time drains while below ``overload_duty`` (0: never,
    the datasheet's "accumulated 30 s"; >0 models a thermal-style recovery)."""
    backdrive_friction_n: float = 3.0
    backdrive_mm_s_per_n: float = 5.0
    """Back-driven speed per newton of load above the friction, with force off."""
    boot_time_s: float = 0.3
    """Time after a restart command during which the servo answers nothing."""
    initial_position_raw: int = 0
    voltage_v: float = 12.0
    voltage_range_v: tuple[float, float] = (9.0, 13.5)
    """Outside this the servo sets ERROR bit 0 (input voltage)."""
    model_number: int = 0x0C14
    """Placeholder model number (the real L12-20PT-3 value is *unverified*)."""
    firmware_version: int = 14
    check_baud_rate: bool = True
    """Garble a packet when the host's port is not set to ``baud_rate``, as a real UART would."""

    def __post_init__(self) -> None:
        _TABLE.check_range("servo_id", self.servo_id, 0, MAX_ID)
        _TABLE.check_range("baud_rate", self.baud_rate, 1200, 1_000_000)
        _TABLE.check_range("stroke_mm", self.stroke_mm, 1.0, 200.0)
        _TABLE.check_range("position_steps", self.position_steps, 16, 65536)
        _TABLE.check_range("no_load_speed_mm_s", self.no_load_speed_mm_s, 0.1, 1000.0)
        _TABLE.check_range("rated_load_n", self.rated_load_n, 0.1, 1000.0)
        _TABLE.check_range("stall_force_n", self.stall_force_n, self.rated_load_n, 10_000.0)
        _TABLE.check_range("overload_duty", self.overload_duty, 0.0, 1.0)
        _TABLE.check_range("overload_time_s", self.overload_time_s, 0.0, 3600.0)
        _TABLE.check_range("overload_recovery_per_s", self.overload_recovery_per_s, 0.0, 100.0)
        _TABLE.check_range("backdrive_friction_n", self.backdrive_friction_n, 0.0, 1000.0)
        _TABLE.check_range("backdrive_mm_s_per_n", self.backdrive_mm_s_per_n, 0.0, 1000.0)
        _TABLE.check_range("boot_time_s", self.boot_time_s, 0.0, 10.0)
        _TABLE.check_range(
            "initial_position_raw", self.initial_position_raw, 0, self.position_steps - 1
        )
        _TABLE.check_range("voltage_v", self.voltage_v, 0.0, 30.0)
        low, high = self.voltage_range_v
        if not 0.0 <= low < high:
            raise ConfigError(
                f"sim servo.voltage_range_v = {self.voltage_range_v} must be low < high"
            )

    @property
    def mm_per_step(self) -> float:
        """Rod travel per position step."""
        return self.stroke_mm / self.position_steps

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> MightyZapSimConfig:
        """Build from a TOML table; unknown keys are refused by name."""
        _TABLE.refuse_unknown(table, (f.name for f in fields(cls)))
        values = dict(table)
        if "voltage_range_v" in values:
            values["voltage_range_v"] = tuple(values["voltage_range_v"])
        return cls(**values)
