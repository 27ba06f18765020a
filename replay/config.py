"""How a replay moves, regulates and watches: every tunable, with its default and why.

The rig's hard limits (force ceiling, largest site force, workspace box, speed limits, stale
bound, subject-moved RMS) live in the rig config's ``[safety]`` table (``rig.config.SafetyLimits``)
and are passed in beside these; nothing here can loosen them (``__post_init__`` of the plan
checks speeds against them at plan time). A ``replay.toml`` with tables ``[plan]``, ``[loop]``,
``[site]``, ``[preflight]`` and ``[monitors]`` overrides defaults (:meth:`ReplayConfig.load`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

from formats.config import ConfigTable, load_config
from replay.errors import ReplayError

if TYPE_CHECKING:
    from collections.abc import Mapping
    from pathlib import Path


def _table(name: str) -> ConfigTable:
    return ConfigTable(name, document="replay", error=ReplayError)


_PLAN: Final = _table("plan")
_LOOP: Final = _table("loop")
_SITE: Final = _table("site")
_PREFLIGHT: Final = _table("preflight")
_MONITORS: Final = _table("monitors")
_REPLAY: Final = _table("")


@dataclass(frozen=True, kw_only=True)
class PlanConfig:
    """Geometry and speeds of the motion plan (stethoscope contact point, ``base``)."""

    standoff_m: float = 0.03
    """Approach pose: this far from the surface along the normal, plus the site's uncertainty."""
    push_margin_m: float = 0.008
    """The guarded descent may go this far (plus the uncertainty) past the expected surface."""
    transit_clearance_m: float = 0.05
    """Transit height: this far above the highest point of the surface."""
    min_clearance_m: float = 0.012
    """Off the approach axis, every point of the tool keeps this distance from the surface."""
    descent_speed_m_s: float = 0.015
    """Guarded contact descent (the force loop stops it at the guard force)."""
    retract_speed_m_s: float = 0.02
    transit_speed_m_s: float = 0.15
    acceleration_m_s2: float = 0.5
    check_height_m: float = 0.30
    """Preflight check pose: camera this high above the sites, looking down (the scan height)."""
    path_step_m: float = 0.005
    """Sampling step of the reach, clearance and continuity checks along each segment."""
    max_joint_step_rad: float = 0.08
    """Largest joint change between two samples 5 mm apart (a larger one is a wrist flip)."""

    def __post_init__(self) -> None:
        _PLAN.check_range("standoff_m", self.standoff_m, 0.005, 0.2)
        _PLAN.check_range("push_margin_m", self.push_margin_m, 0.0, 0.03)
        _PLAN.check_range("transit_clearance_m", self.transit_clearance_m, 0.01, 0.5)
        _PLAN.check_range("min_clearance_m", self.min_clearance_m, 0.0, 0.1)
        _PLAN.check_range("descent_speed_m_s", self.descent_speed_m_s, 0.001, 0.05)
        _PLAN.check_range("retract_speed_m_s", self.retract_speed_m_s, 0.001, 0.1)
        _PLAN.check_range("transit_speed_m_s", self.transit_speed_m_s, 0.01, 1.0)
        _PLAN.check_range("acceleration_m_s2", self.acceleration_m_s2, 0.05, 2.0)
        _PLAN.check_range("check_height_m", self.check_height_m, 0.2, 0.6)
        _PLAN.check_range("path_step_m", self.path_step_m, 0.001, 0.05)
        _PLAN.check_range("max_joint_step_rad", self.max_joint_step_rad, 0.01, 0.5)


@dataclass(frozen=True, kw_only=True)
class LoopConfig:
    """The spring-force loop: PID on spring compression (mm) driving the servo goal (mm).

    The plant's gain is at most 1 (mm of compression per mm of servo travel: springs in series
    with tissue share the push), so ``kp`` below 1 and ``ki`` a few tens per second keep the
    loop well damped against a couple of cycles of sensor and servo delay on any tissue.
    """

    rate_hz: float = 250.0
    """Fixed rate (RateLoop); the authors' loop ran at 50 Hz."""
    kp: float = 0.5
    ki_per_s: float = 50.0
    kd_s: float = 0.0
    max_speed_mm_s: float = 60.0
    """Servo goal slew limit (the L12-20PT-3 moves 80 mm/s unloaded, slower under load)."""
    hold_mm: float = 13.5
    """Servo position while not regulating: where the ``stethoscope`` frame is defined."""
    retract_mm: float = 1.0
    """Where a safety stop sends the servo (springs relax, contact force falls)."""
    min_mm: float = 0.5
    max_mm: float = 26.5
    """Regulation range, inside the 27 mm stroke."""
    contact_mm: float = 0.3
    """Compression above which the stethoscope is in contact (0.27 N on 0.9 N/mm springs)."""
    feedforward: bool = True
    """Retract the servo at the arm's approach speed along the tool axis while in contact, so the
    arm's motion does not drive the force up before the feedback sees it."""
    setpoint_slew_n_s: float = 10.0
    """How fast the force set-point may change (it starts from the force at contact)."""
    servo_state_hz: float = 20.0
    """Servo register reads (overload bit, voltage) between goal writes."""
    realtime_priority: int = 0
    """> 0: run the replay's threads ``SCHED_FIFO`` at this priority (``replay.realtime``)."""

    def __post_init__(self) -> None:
        _LOOP.check_range("rate_hz", self.rate_hz, 200.0, 1000.0)
        _LOOP.check_range("kp", self.kp, 0.0, 0.95)
        _LOOP.check_range("ki_per_s", self.ki_per_s, 0.0, 100.0)
        _LOOP.check_range("kd_s", self.kd_s, 0.0, 0.05)
        _LOOP.check_range("max_speed_mm_s", self.max_speed_mm_s, 1.0, 80.0)
        _LOOP.check_range("min_mm", self.min_mm, 0.0, 27.0)
        _LOOP.check_range("max_mm", self.max_mm, self.min_mm, 27.0)
        _LOOP.check_range("hold_mm", self.hold_mm, self.min_mm, self.max_mm)
        _LOOP.check_range("retract_mm", self.retract_mm, 0.0, self.hold_mm)
        _LOOP.check_range("contact_mm", self.contact_mm, 0.05, 3.0)
        _LOOP.check_range("setpoint_slew_n_s", self.setpoint_slew_n_s, 0.5, 1000.0)
        _LOOP.check_range("servo_state_hz", self.servo_state_hz, 1.0, 50.0)
        _LOOP.check_range("realtime_priority", self.realtime_priority, 0, 90)


@dataclass(frozen=True, kw_only=True)
class SiteConfig:
    """What happens at a site."""

    dwell_s: float = 5.0
    """Audio per site (the authors recorded 5 s)."""
    guard_fraction: float = 0.6
    """The arm's descent stops once the spring force reaches this fraction of the site's force;
    the servo brings it the rest of the way from below, so the force never overshoots."""
    settle_tolerance_n: float = 0.2
    settle_hold_s: float = 0.2
    """The force counts as settled once within tolerance for this long; the dwell starts then."""
    settle_timeout_s: float = 4.0

    def __post_init__(self) -> None:
        _SITE.check_range("dwell_s", self.dwell_s, 0.2, 120.0)
        _SITE.check_range("guard_fraction", self.guard_fraction, 0.1, 0.95)
        _SITE.check_range("settle_tolerance_n", self.settle_tolerance_n, 0.02, 2.0)
        _SITE.check_range("settle_hold_s", self.settle_hold_s, 0.0, 5.0)
        _SITE.check_range("settle_timeout_s", self.settle_timeout_s, 0.5, 60.0)


@dataclass(frozen=True, kw_only=True)
class PreflightConfig:
    """The subject check (the RMS limit itself is ``[safety] subject_moved_rms_m``)."""

    frames: int = 3
    """Depth frames per attempt, combined by their per-pixel median (against the noise)."""
    attempts_s: float = 8.0
    """A failed attempt is repeated on newer frames for this long: frames still in the
    camera's queue, or taken while the chest was at the far end of a breath, must not stop a
    replay; a subject that did move fails every attempt."""

    def __post_init__(self) -> None:
        _PREFLIGHT.check_range("frames", self.frames, 1, 30)
        _PREFLIGHT.check_range("attempts_s", self.attempts_s, 0.0, 60.0)


@dataclass(frozen=True, kw_only=True)
class MonitorConfig:
    """Runtime monitors (the force ceiling and stale bound come from ``[safety]``)."""

    rate_hz: float = 200.0
    """Rate of each monitor's own loop (the F/T ceiling checks every record since the last)."""
    crosscheck_tolerance_n: float = 2.0
    crosscheck_fraction: float = 0.3
    """F/T and spring forces may differ by tolerance + fraction x force ..."""
    crosscheck_hold_s: float = 0.15
    """... for at most this long (the two sensors are sampled at different instants)."""
    crosscheck_shift_n: float = 0.75
    """Once a contact has settled, their difference may move by this + fraction x the force's
    change: a drifting F/T zero (2.5 N/s in the safety bench) is seen at 0.75 N, not 3.5 N. The
    sensors' noise is 0.03 N each and the loop holds the force within a few per cent, so a
    healthy contact stays well under it."""
    crosscheck_shift_hold_s: float = 0.1
    crosscheck_settle_s: float = 0.3
    """The difference averaged over the first this-long of a contact is the shift's baseline."""
    audio_stale_s: float = 0.5
    """Audio arrives in ~25 ms chunks; half a second without one is a lost stream."""
    setpoint_excess_n: float = 2.5
    """While regulating, a spring force above the set-point by more than this (or 30 %, the
    larger) for ``setpoint_excess_s`` stops: the patient rose into the probe or the servo runs
    away; the loop's own overshoot is under 3 %."""
    setpoint_excess_s: float = 0.02
    contact_lost_s: float = 0.15
    """While regulating, springs at rest this long stop: the patient moved away from the site."""
    arm_still_m_s: float = 0.005
    """While regulating the arm stands still; moving towards the body faster than this for
    ``arm_still_s`` stops (an arm that did not stop, a command that came late)."""
    arm_still_s: float = 0.03
    robot_sample_hz: float = 125.0
    """RTDE state read for the log, the arm's axial speed and the robot monitor."""
    watchdog_hz: float = 2.0
    """The controller stops the program if our process does not kick it this often. Half a
    second: the arm only ever runs planned, checked moves (in contact it stands still), and a
    shorter bound stops healthy replays whenever a busy machine delays a kick."""
    watchdog_kick_hz: float = 50.0
    servo_rated_load_n: float = 20.0
    servo_overload_duty: float = 0.5
    servo_overload_budget_s: float = 30.0
    """The L12-20PT-3 shuts down after 30 s accumulated above 50 % duty (load / rated load);
    the plan refuses exams whose holds would use more than ``duty_budget_fraction`` of it."""
    duty_budget_fraction: float = 0.8

    def __post_init__(self) -> None:
        _MONITORS.check_range("rate_hz", self.rate_hz, 50.0, 1000.0)
        _MONITORS.check_range("crosscheck_tolerance_n", self.crosscheck_tolerance_n, 0.1, 20.0)
        _MONITORS.check_range("crosscheck_fraction", self.crosscheck_fraction, 0.0, 1.0)
        _MONITORS.check_range("crosscheck_hold_s", self.crosscheck_hold_s, 0.0, 2.0)
        _MONITORS.check_range("crosscheck_shift_n", self.crosscheck_shift_n, 0.1, 20.0)
        _MONITORS.check_range("crosscheck_shift_hold_s", self.crosscheck_shift_hold_s, 0.0, 2.0)
        _MONITORS.check_range("crosscheck_settle_s", self.crosscheck_settle_s, 0.01, 5.0)
        _MONITORS.check_range("audio_stale_s", self.audio_stale_s, 0.05, 10.0)
        _MONITORS.check_range("setpoint_excess_n", self.setpoint_excess_n, 0.5, 20.0)
        _MONITORS.check_range("setpoint_excess_s", self.setpoint_excess_s, 0.0, 1.0)
        _MONITORS.check_range("contact_lost_s", self.contact_lost_s, 0.01, 2.0)
        _MONITORS.check_range("arm_still_m_s", self.arm_still_m_s, 0.0005, 0.1)
        _MONITORS.check_range("arm_still_s", self.arm_still_s, 0.0, 1.0)
        _MONITORS.check_range("robot_sample_hz", self.robot_sample_hz, 10.0, 500.0)
        _MONITORS.check_range("watchdog_hz", self.watchdog_hz, 1.0, 100.0)
        _MONITORS.check_range(
            "watchdog_kick_hz", self.watchdog_kick_hz, 2 * self.watchdog_hz, 500.0
        )
        _MONITORS.check_range("servo_rated_load_n", self.servo_rated_load_n, 1.0, 1000.0)
        _MONITORS.check_range("servo_overload_duty", self.servo_overload_duty, 0.0, 1.0)
        _MONITORS.check_range("servo_overload_budget_s", self.servo_overload_budget_s, 0.0, 3600.0)
        _MONITORS.check_range("duty_budget_fraction", self.duty_budget_fraction, 0.0, 1.0)


@dataclass(frozen=True, kw_only=True)
class ReplayConfig:
    """Everything tunable about a replay."""

    plan: PlanConfig = field(default_factory=PlanConfig)
    loop: LoopConfig = field(default_factory=LoopConfig)
    site: SiteConfig = field(default_factory=SiteConfig)
    preflight: PreflightConfig = field(default_factory=PreflightConfig)
    monitors: MonitorConfig = field(default_factory=MonitorConfig)

    @classmethod
    def from_toml(cls, doc: Mapping[str, Any]) -> ReplayConfig:
        """Build from a parsed ``replay.toml``; unknown tables and keys are refused by name."""
        tables = ("plan", "loop", "site", "preflight", "monitors")
        _REPLAY.refuse_unknown(doc, tables)
        _REPLAY.require_tables(doc, tables)
        return cls(
            plan=_PLAN.build(PlanConfig, doc.get("plan", {})),
            loop=_LOOP.build(LoopConfig, doc.get("loop", {})),
            site=_SITE.build(SiteConfig, doc.get("site", {})),
            preflight=_PREFLIGHT.build(PreflightConfig, doc.get("preflight", {})),
            monitors=_MONITORS.build(MonitorConfig, doc.get("monitors", {})),
        )

    @classmethod
    def load(cls, path: Path) -> ReplayConfig:
        """Read a ``replay.toml``."""
        return load_config(
            path,
            cls.from_toml,
            what="replay config",
            hint="check the path; docs/replay.md lists every option and its default",
            error=ReplayError,
        )
