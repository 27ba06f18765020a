"""Configuration of the end-effector physics (the ``[endeffector]`` table of the sim config)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Final

from formats.config import ConfigTable
from rig.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Mapping


_TABLE: Final = ConfigTable("endeffector", document="sim")


@dataclass(frozen=True, kw_only=True)
class EndEffectorConfig:
    """Springs, tissue, distance sensor and geometry of the stethoscope mount.

    Two linear springs of 0.45 N/mm act together (0.9 N/mm). The Omron ZX-LD100L on its ZX-L-N
    amplifier outputs ±4 V over 60-140 mm (``distance_mm = 10 * volts + 100``); it looks from
    the servo carriage at the stethoscope, so its reading falls as the springs compress.
    """

    spring_rate_n_per_mm: float = 0.9
    max_compression_mm: float = 30.0
    """Spring travel before the guide bottoms out (solid); beyond it the link is rigid."""
    tissue_stiffness_n_per_mm: float = 3.0
    """Soft tissue under the diaphragm, in series with the springs (chest wall: a few N/mm)."""
    zero_compression_distance_mm: float = 120.0
    """Sensor reading with the springs at rest (20 mm of compression reads 100 mm, 0 V)."""
    servo_reference_mm: float = 13.5
    """Servo rod position at which the ``stethoscope`` frame is defined (mid-stroke)."""
    contact_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.12)
    """Contact point in the F/T sensor frame (``netft_link``): the lever arm of the contact
    force, which the sensor sees as torque when off its axis."""
    payload_mass_kg: float = 0.35
    """Mass hanging on the F/T sensor (servo, springs, stethoscope, camera bracket excluded)."""

    def __post_init__(self) -> None:
        _TABLE.check_range("spring_rate_n_per_mm", self.spring_rate_n_per_mm, 1e-3, 1e3)
        _TABLE.check_range("max_compression_mm", self.max_compression_mm, 0.1, 200.0)
        _TABLE.check_range("tissue_stiffness_n_per_mm", self.tissue_stiffness_n_per_mm, 1e-3, 1e6)
        _TABLE.check_range(
            "zero_compression_distance_mm", self.zero_compression_distance_mm, 60.0, 140.0
        )
        _TABLE.check_range("servo_reference_mm", self.servo_reference_mm, 0.0, 200.0)
        _TABLE.check_range("payload_mass_kg", self.payload_mass_kg, 0.0, 20.0)
        if len(self.contact_offset_m) != 3:
            raise ConfigError(
                f"sim endeffector.contact_offset_m = {self.contact_offset_m!r}: 3 values"
            )

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> EndEffectorConfig:
        """Build from a TOML table; unknown keys are refused by name."""
        _TABLE.refuse_unknown(table, (f.name for f in fields(cls)))
        values = dict(table)
        if "contact_offset_m" in values:
            values["contact_offset_m"] = tuple(values["contact_offset_m"])
        return cls(**values)
