"""Monitors of the contact itself while the spring loop regulates: force, touch, a still arm.

The F/T ceiling (:mod:`replay.monitors`) is absolute: 20 N whatever the site's force. These
three know what the loop is doing, so they see a fault long before the ceiling would, and
while the true force is still low:

=====================  =========================================================================
monitor                trips when, while the loop regulates
=====================  =========================================================================
``force_over``         the spring force exceeds the set-point by ``setpoint_excess_n`` (or 30 %)
                       for ``setpoint_excess_s``: the patient rose into the probe (a cough), or
                       the servo runs away; the loop alone overshoots by under 3 %
``contact_lost``       the springs have been at rest for ``contact_lost_s`` after contact: the
                       patient moved away; the next contact would be somewhere else
``arm_motion``         the arm moves towards the body faster than ``arm_still_m_s`` for
                       ``arm_still_s``: in contact it must stand still (an arm that did not stop)
=====================  =========================================================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from replay.force_loop import LoopMode
from replay.held import Held
from replay.safety import Trip

if TYPE_CHECKING:
    from replay.config import MonitorConfig
    from replay.force_loop import SpringForceLoop
    from replay.robot_stream import RobotStream


class ContactMonitor:
    """``force_over`` and ``contact_lost`` (see the module docstring)."""

    name = "contact"

    def __init__(self, loop: SpringForceLoop, config: MonitorConfig, *, rate_hz: float) -> None:
        self.loop = loop
        self.excess_n = config.setpoint_excess_n
        self.rate_hz = rate_hz
        self._over = Held(config.setpoint_excess_s)
        self._lost = Held(config.contact_lost_s)
        self._touched = False
        """In contact since this regulation began (a lost contact is one that was made)."""

    def check(self) -> Trip | None:
        """Look at the newest loop sample."""
        s = self.loop.latest
        if s is None or s.mode is not LoopMode.REGULATE:
            self._touched = False
            self._over.update(False, 0)
            self._lost.update(False, 0)
            return None
        self._touched = self._touched or s.in_contact
        limit = s.setpoint_n + max(self.excess_n, 0.3 * s.setpoint_n)
        if self._over.update(s.setpoint_n > 0.0 and s.force_n > limit, s.stamp_ns):
            return Trip(
                monitor="force_over",
                value=s.force_n,
                limit=limit,
                message=(
                    f"the spring force rose to {s.force_n:.1f} N over the {s.setpoint_n:.1f} N "
                    "set-point (the patient moved into the stethoscope, or the servo did not "
                    "follow): stopped and retracting. Check the subject, then replay"
                ),
                stamp_ns=s.stamp_ns,
            )
        if self._lost.update(self._touched and not s.in_contact, s.stamp_ns):
            return Trip(
                monitor="contact_lost",
                value=s.compression_m,
                limit=self.loop.config.contact_mm / 1000.0,
                message=(
                    f"the stethoscope lost contact for over {self._lost.hold_s:g} s (the patient "
                    "moved away from the site): stopped and lifted. Re-check the subject's "
                    "position before replaying"
                ),
                stamp_ns=s.stamp_ns,
            )
        return None


class ArmMotionMonitor:
    """``arm_motion``: the arm stands still while the loop regulates."""

    name = "arm_motion"

    def __init__(
        self,
        loop: SpringForceLoop,
        stream: RobotStream,
        config: MonitorConfig,
        *,
        rate_hz: float,
    ) -> None:
        self.loop = loop
        self.stream = stream
        self.still_m_s = config.arm_still_m_s
        self.rate_hz = rate_hz
        self._moving = Held(config.arm_still_s)

    def check(self) -> Trip | None:
        """Compare the arm's newest speed along the tool axis with the bound.

        Timed by the arm samples' own stamps: a stream that stalls (the stale monitor's case)
        cannot make one old sample of the descent's last moment look like a moving arm.
        """
        s = self.loop.latest
        arm = self.stream.latest
        if arm is None:
            return None
        speed = self.stream.axial_speed_m_s()
        regulating = s is not None and s.mode is LoopMode.REGULATE
        if not self._moving.update(regulating and speed > self.still_m_s, arm.stamp_ns):
            return None
        return Trip(
            monitor=self.name,
            value=speed,
            limit=self.still_m_s,
            message=(
                f"the arm moves towards the body at {speed * 1000:.0f} mm/s while in contact "
                "(it must stand still): stopped and retracting. Check the robot's program and "
                "network latency"
            ),
            stamp_ns=arm.stamp_ns,
        )
