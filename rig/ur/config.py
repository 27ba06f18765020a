"""Configuration of the UR5e driver (the ``[ur]`` table of the rig config).

Speeds and accelerations are of the scan and approach motions near a patient: deliberately far
below the arm's limits. The ``max_*`` values cap whatever a caller asks for (requests above are
clipped to them and logged); the ``stop_*`` decelerations are what an abort uses.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Final

from formats.config import ConfigTable
from rig.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Mapping


_TABLE: Final = ConfigTable("ur")


@dataclass(frozen=True, kw_only=True)
class UrConfig:
    """Where the robot is and how the driver moves it."""

    host: str
    """Controller address. For the virtual rig, the loopback address the simulator serves."""
    dashboard_timeout_s: float = 2.0
    """Connect timeout of the dashboard client."""
    linear_speed_m_s: float = 0.10
    """Default TCP speed of moveL (scan and approach motions)."""
    linear_acceleration_m_s2: float = 0.5
    joint_speed_rad_s: float = 0.5
    """Default leading-joint speed of moveJ."""
    joint_acceleration_rad_s2: float = 1.0
    max_linear_speed_m_s: float = 0.25
    """Cap on any moveL/servoL/speedL speed request (UR's own default tool speed)."""
    max_linear_acceleration_m_s2: float = 1.2
    max_joint_speed_rad_s: float = 1.05
    max_joint_acceleration_rad_s2: float = 1.4
    stop_linear_deceleration_m_s2: float = 2.0
    """TCP deceleration of an abort (stopL), and of servo/speed stops."""
    watchdog_hz: float = 0.0
    """If > 0, arm the controller's RTDE watchdog at connect: the program stops when the driver
    has not kicked it for 1/watchdog_hz s. 0 leaves it off."""
    poll_interval_s: float = 0.002
    """Sleep between status polls while waiting for a motion. Never below 0.2 ms: a tight
    polling loop starves a Python simulator on a small machine."""
    motion_timeout_s: float = 120.0
    """Longest a single motion may take before the driver stops it and reports a timeout."""
    recovery_timeout_s: float = 10.0
    """Longest protective-stop recovery may try (a real robot refuses unlocking for 5 s)."""
    unlock_retry_s: float = 0.5
    """Pause between refused unlock attempts."""
    program_start_timeout_s: float = 5.0
    """How long to wait for the control script to run after (re)uploading it."""
    use_io: bool = True
    """Open the RTDE IO interface (needed for the speed slider)."""

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host.strip():
            raise ConfigError(f"ur.host = {self.host!r} must be a host name or IP address")
        _TABLE.check_range("dashboard_timeout_s", self.dashboard_timeout_s, 0.1, 60.0)
        _TABLE.check_range(
            "linear_speed_m_s", self.linear_speed_m_s, 0.001, self.max_linear_speed_m_s
        )
        _TABLE.check_range(
            "linear_acceleration_m_s2",
            self.linear_acceleration_m_s2,
            0.001,
            self.max_linear_acceleration_m_s2,
        )
        _TABLE.check_range(
            "joint_speed_rad_s", self.joint_speed_rad_s, 0.001, self.max_joint_speed_rad_s
        )
        _TABLE.check_range(
            "joint_acceleration_rad_s2",
            self.joint_acceleration_rad_s2,
            0.001,
            self.max_joint_acceleration_rad_s2,
        )
        # ur_rtde's own argument ranges bound the caps.
        _TABLE.check_range("max_linear_speed_m_s", self.max_linear_speed_m_s, 0.001, 3.0)
        _TABLE.check_range(
            "max_linear_acceleration_m_s2", self.max_linear_acceleration_m_s2, 0.001, 150.0
        )
        _TABLE.check_range("max_joint_speed_rad_s", self.max_joint_speed_rad_s, 0.001, 3.14)
        _TABLE.check_range(
            "max_joint_acceleration_rad_s2", self.max_joint_acceleration_rad_s2, 0.001, 40.0
        )
        _TABLE.check_range(
            "stop_linear_deceleration_m_s2", self.stop_linear_deceleration_m_s2, 0.1, 20.0
        )
        _TABLE.check_range("watchdog_hz", self.watchdog_hz, 0.0, 500.0)
        _TABLE.check_range("poll_interval_s", self.poll_interval_s, 0.0002, 0.1)
        _TABLE.check_range("motion_timeout_s", self.motion_timeout_s, 0.1, 3600.0)
        _TABLE.check_range("recovery_timeout_s", self.recovery_timeout_s, 0.1, 600.0)
        _TABLE.check_range("unlock_retry_s", self.unlock_retry_s, 0.01, 10.0)
        _TABLE.check_range("program_start_timeout_s", self.program_start_timeout_s, 0.1, 60.0)

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> UrConfig:
        """Build from the ``[ur]`` TOML table; unknown keys are refused by name."""
        _TABLE.refuse_unknown(table, (f.name for f in fields(cls)))
        if "host" not in table:
            raise ConfigError("ur.host is required: the robot controller's address")
        return cls(**dict(table))
