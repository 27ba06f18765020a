"""Runtime monitors: each runs on its own thread at a fixed rate and can stop the replay alone.

Every monitor is a small object with ``name``, ``rate_hz`` and ``check() -> Trip | None``;
:class:`MonitorThread` paces one with ``RateLoop`` and pulls the :class:`~replay.safety.SafetyStop`
when it returns a trip. None depends on another running: a hung spring loop is seen by the
stale monitor, a lost RTDE link by the robot monitor, a dying process by the controller's
watchdog (:class:`WatchdogKicker` stops kicking).

=====================  =========================================================================
monitor                trips when
=====================  =========================================================================
``ft_ceiling``         any F/T record's force (after the bias taken in the air) exceeds the
                       ceiling, or a record carries an error status
``ft_crosscheck``      F/T and spring forces disagree beyond tolerance for longer than a hold,
                       or move apart during a settled contact (a drifting zero, a stuck sensor)
``stale``              F/T, distance sensor, spring loop, servo, audio or arm state is older than
                       its bound
``spring``             compression beyond its maximum, the distance sensor at a rail, or a
                       compression below what the sensor can read at rest
``servo``              overload shutdown, input voltage error, motor force off, no reply
``robot``              RTDE disconnected, protective or emergency stop, program stopped
                       (a watchdog expiry ends it), safety mode not normal
=====================  =========================================================================
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from typing import TYPE_CHECKING, Protocol

import numpy as np

from replay.force_loop import LoopMode
from replay.held import Held
from replay.safety import Trip
from rig.errors import DeviceError
from rig.mightyzap.protocol import ErrorBit
from rig.pacing import LoopStats, RateLoop
from rig.ur.states import RuntimeState, SafetyMode

if TYPE_CHECKING:
    from collections.abc import Callable

    from replay.force_loop import LoopSample, SpringForceLoop
    from replay.robot_stream import RobotStream
    from replay.safety import SafetyStop
    from replay.servo_bus import ServoBus
    from rig.netft.driver import NetFTDriver, NetFTSample
    from rig.stethoscope.driver import Stethoscope
    from rig.ur.driver import UrRobot

_log = logging.getLogger(__name__)
STARTUP_S = 1.0
"""How long after the monitors start a stream may take to deliver its first sample."""


class Monitor(Protocol):
    """One safety check."""

    name: str
    rate_hz: float

    def check(self) -> Trip | None:
        """Look once; a trip when something is wrong."""
        ...


class MonitorThread:
    """Runs one monitor at its rate until stopped; a trip pulls the safety stop."""

    def __init__(self, monitor: Monitor, safety: SafetyStop) -> None:
        self.monitor = monitor
        self.safety = safety
        self._pacer = RateLoop(monitor.rate_hz, name=f"monitor-{monitor.name}")
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._run, name=f"monitor-{monitor.name}", daemon=True
        )
        self.errors = 0

    def start(self) -> None:
        """Start the thread."""
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread."""
        self._stop.set()
        self._thread.join(timeout=2.0)

    def stats(self) -> LoopStats:
        """Measured rate of the monitor's loop."""
        return self._pacer.stats()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._pacer.sleep()
            try:
                trip = self.monitor.check()
            except Exception as err:  # noqa: BLE001 - a monitor that cannot look is a fault
                self.errors += 1
                trip = Trip(
                    monitor=self.monitor.name,
                    value=float("nan"),
                    limit=float("nan"),
                    message=f"monitor {self.monitor.name} failed: {err!r}",
                    stamp_ns=time.monotonic_ns(),
                )
                _log.exception("monitor %s failed", self.monitor.name)
            if trip is not None:
                self.safety.trip(trip)


class FtMonitor:
    """``ft_ceiling``: every F/T record against the force ceiling; forwards records to the log.

    It is the only consumer of the driver's record queue, so it sees each record once. The
    bias is our own (the mean of recent records in the air, taken by :meth:`take_bias`), so the
    logged records stay raw.
    """

    name = "ft_ceiling"

    def __init__(
        self,
        ft: NetFTDriver,
        *,
        ceiling_n: float,
        rate_hz: float,
        on_sample: Callable[[NetFTSample], None] | None = None,
    ) -> None:
        self.ft = ft
        self.ceiling_n = ceiling_n
        self.rate_hz = rate_hz
        self._on_sample = on_sample
        self._recent: deque[np.ndarray] = deque(maxlen=200)
        self._bias = np.zeros(6)
        self.biased = False
        self.axial_force_n = 0.0
        """Newest contact force along the tool axis (``-Fz`` after the bias), N."""
        self.axial_stamp_ns = 0
        self.max_force_n = 0.0
        """Largest bias-corrected force magnitude seen."""

    def take_bias(self, samples: int = 100) -> np.ndarray:
        """Use the mean of the newest ``samples`` records as the zero (tool in the air)."""
        recent = list(self._recent)[-samples:]
        if recent:
            self._bias = np.mean(recent, axis=0)
            self.biased = True
        return self._bias

    def check(self) -> Trip | None:
        """Look at every record since the last check."""
        trip = None
        for sample in self.ft.drain():
            wrench = np.asarray(sample.wrench, dtype=np.float64)
            self._recent.append(wrench)
            if self._on_sample is not None:
                self._on_sample(sample)
            force = wrench[:3] - self._bias[:3]
            magnitude = float(np.linalg.norm(force))
            self.max_force_n = max(self.max_force_n, magnitude)
            self.axial_force_n = float(-force[2])
            self.axial_stamp_ns = sample.receive_ns
            if trip is not None:
                continue
            if magnitude > self.ceiling_n:
                trip = Trip(
                    monitor=self.name,
                    value=magnitude,
                    limit=self.ceiling_n,
                    message=(
                        f"the F/T sensor read {magnitude:.1f} N, above the {self.ceiling_n:g} N "
                        "ceiling: stopped and retracting. Check the site's force and the "
                        "subject's position before replaying again"
                    ),
                    stamp_ns=sample.receive_ns,
                )
            elif sample.status != 0:
                trip = Trip(
                    monitor="ft_status",
                    value=float(sample.status),
                    limit=0.0,
                    message=(
                        f"the F/T sensor reports status 0x{sample.status:08x} (bit 31 error, "
                        "30 F/T range, 27 gage range): stopped. Check the sensor"
                    ),
                    stamp_ns=sample.receive_ns,
                )
        return trip


FRESH_NS = 50_000_000
"""The shift check compares only readings younger than this (both sensors stream at 500 Hz or
more): a frozen one would move apart from the other by the contact's own changes, and a
dropout is the ``stale`` monitor's to name."""


class CrossCheckMonitor:
    """``ft_crosscheck``: the F/T and the springs must tell the same contact force.

    Two checks, because the two ways they come to disagree differ in speed:

    - *absolute*: the forces differ by more than ``tolerance_n`` + ``fraction`` x force for
      ``hold_s``. It allows for the springs' calibration and the sensors' sampling instants,
      so on its own a drifting F/T zero goes unseen until it is 3.5 N off at 5 N;
    - *shift*: once the contact has settled (``settle_s`` in contact while regulating), the
      disagreement of that moment is the baseline, and it may move by at most ``shift_n`` +
      ``fraction`` x the smaller of the two forces' own changes for ``shift_hold_s``. A real
      change of force moves both sensors (by their gains, hence the fraction); a zero drift, a
      stuck distance sensor or a slipping spring moves one alone. The baseline is dropped when
      the contact ends, so each contact is judged against itself.
    """

    name = "ft_crosscheck"

    def __init__(
        self,
        ft: FtMonitor,
        loop: SpringForceLoop,
        *,
        tolerance_n: float,
        fraction: float,
        hold_s: float,
        shift_n: float,
        shift_hold_s: float,
        settle_s: float,
        rate_hz: float,
    ) -> None:
        self.ft = ft
        self.loop = loop
        self.tolerance_n = tolerance_n
        self.fraction = fraction
        self.hold_s = hold_s
        self.shift_n = shift_n
        self.settle_s = settle_s
        self.rate_hz = rate_hz
        self._held = Held(hold_s)
        self._shift_held = Held(shift_hold_s)
        self._settling: list[tuple[float, float]] = []
        self._settle_start_ns: int | None = None
        self._baseline: tuple[float, float] | None = None
        """(F/T force, spring force) averaged over the settling window."""
        self._max_shift_n = 0.0

    def check(self) -> Trip | None:
        """Compare the newest values of both."""
        sample = self.loop.latest
        if not self.ft.biased or sample is None:
            return None
        spring = sample.force_n
        ft = self.ft.axial_force_n
        now = time.monotonic_ns()
        return self._absolute(ft, spring, now) or self._shift(sample, ft, spring, now)

    def _absolute(self, ft: float, spring: float, now: int) -> Trip | None:
        difference = abs(ft - spring)
        limit = self.tolerance_n + self.fraction * max(abs(ft), spring)
        if not self._held.update(difference > limit, now):
            return None
        return Trip(
            monitor=self.name,
            value=difference,
            limit=limit,
            message=(
                f"the F/T sensor ({ft:.1f} N) and the spring compression ({spring:.1f} N) "
                f"disagree by {difference:.1f} N for over {self.hold_s:g} s: stopped. Check the "
                "distance sensor, the springs and the F/T calibration"
            ),
            stamp_ns=now,
        )

    def _shift(self, sample: LoopSample, ft: float, spring: float, now: int) -> Trip | None:
        if not (sample.in_contact and sample.mode is LoopMode.REGULATE):
            if self._baseline is not None:  # a contact ended: its margin, for tuning
                _log.info(
                    "ft_crosscheck: F/T and springs moved apart by at most %.2f N during the "
                    "contact (allowed %.2f N + %.0f %% of the force's change)",
                    self._max_shift_n,
                    self.shift_n,
                    100 * self.fraction,
                )
            self._max_shift_n = 0.0
            self._settling.clear()
            self._settle_start_ns = None
            self._baseline = None
            self._shift_held.reset()
            return None
        if self._baseline is None:
            if self._settle_start_ns is None:
                self._settle_start_ns = now
            self._settling.append((ft, spring))
            if (now - self._settle_start_ns) / 1e9 >= self.settle_s:
                ft0, spring0 = np.mean(self._settling, axis=0)
                self._baseline = (float(ft0), float(spring0))
            return None
        if max(now - sample.stamp_ns, now - self.ft.axial_stamp_ns) > FRESH_NS:
            self._shift_held.reset()  # a stale reading is the stale monitor's to judge
            return None
        ft0, spring0 = self._baseline
        shift = abs((ft - spring) - (ft0 - spring0))
        self._max_shift_n = max(self._max_shift_n, shift)
        limit = self.shift_n + self.fraction * min(abs(ft - ft0), abs(spring - spring0))
        if not self._shift_held.update(shift > limit, now):
            return None
        return Trip(
            monitor=self.name,
            value=shift,
            limit=limit,
            message=(
                f"the F/T sensor ({ft0:.1f} -> {ft:.1f} N) and the spring compression "
                f"({spring0:.1f} -> {spring:.1f} N) moved apart by {shift:.1f} N during the "
                "contact: stopped. One of them is wrong: an F/T zero drift, a stuck distance "
                "sensor or a slipping spring. Re-bias the F/T in the air and check the distance "
                "sensor before replaying again"
            ),
            stamp_ns=now,
        )


class StaleMonitor:
    """``stale``: every stream must be fresh."""

    name = "stale"

    def __init__(
        self,
        *,
        ft: NetFTDriver,
        loop: SpringForceLoop,
        bus: ServoBus,
        robot: RobotStream,
        stethoscope: Stethoscope | None,
        stale_s: float,
        ft_stale_s: float,
        servo_stale_s: float,
        audio_stale_s: float,
        rate_hz: float,
    ) -> None:
        self.ft = ft
        self.loop = loop
        self.bus = bus
        self.robot = robot
        self.stethoscope = stethoscope
        self.stale_s = stale_s
        self.ft_stale_s = ft_stale_s
        self.servo_stale_s = servo_stale_s
        self.audio_stale_s = audio_stale_s
        self.rate_hz = rate_hz
        self._started_ns: int | None = None

    def _ages(self) -> list[tuple[str, float | None, float]]:
        latest = self.loop.latest
        daq_age = None if latest is None else (time.monotonic_ns() - latest.stamp_ns) / 1e9
        ages = [
            ("F/T sensor", self.ft.age_s(), self.ft_stale_s),
            ("distance sensor", daq_age, self.stale_s),
            ("spring loop", self.loop.heartbeat_age_s(), self.stale_s),
            ("servo", self.bus.state_age_s(), self.servo_stale_s),
            ("arm state", self.robot.age_s(), self.stale_s),
        ]
        if self.stethoscope is not None:
            ages.append(("stethoscope audio", self.stethoscope.health().age_s, self.audio_stale_s))
        return ages

    def check(self) -> Trip | None:
        """Compare each age with its bound (a stream gets ``STARTUP_S`` for its first sample)."""
        now = time.monotonic_ns()
        if self._started_ns is None:
            self._started_ns = now
        starting = (now - self._started_ns) / 1e9 < STARTUP_S
        for what, age, bound in self._ages():
            if age is None and starting:
                continue
            if age is None or age > bound:
                shown = "never" if age is None else f"{age * 1000:.0f} ms ago"
                return Trip(
                    monitor=self.name,
                    value=float("inf") if age is None else age,
                    limit=bound,
                    message=(
                        f"the {what} last reported {shown} (bound {bound * 1000:.0f} ms): "
                        "stopped. Check its cable, power and network"
                    ),
                    stamp_ns=time.monotonic_ns(),
                )
        return None


class SpringMonitor:
    """``spring``: compression and the distance sensor's range."""

    name = "spring"

    def __init__(
        self, loop: SpringForceLoop, *, max_compression_m: float, min_compression_m: float,
        rate_hz: float,
    ) -> None:  # fmt: skip
        self.loop = loop
        self.max_compression_m = max_compression_m
        self.min_compression_m = min_compression_m
        self.rate_hz = rate_hz

    def check(self) -> Trip | None:
        """Look at the newest loop sample."""
        s = self.loop.latest
        if s is None:
            return None
        if not s.in_range:
            what, value, limit = "the distance sensor is at the end of its range", 0.0, 0.0
        elif s.compression_m > self.max_compression_m:
            what = f"the springs are compressed {s.compression_m * 1000:.1f} mm"
            value, limit = s.compression_m, self.max_compression_m
        elif s.compression_m < self.min_compression_m:
            what = f"the sensor reads {s.compression_m * 1000:.1f} mm (below rest)"
            value, limit = s.compression_m, self.min_compression_m
        else:
            return None
        return Trip(
            monitor=self.name,
            value=value,
            limit=limit,
            message=(
                f"{what} (allowed {self.min_compression_m * 1000:.0f} .. "
                f"{self.max_compression_m * 1000:.0f} mm): stopped and retracting. Check the "
                "end-effector and the distance sensor"
            ),
            stamp_ns=s.stamp_ns,
        )


class ServoMonitor:
    """``servo``: the servo's own error flags and whether it still answers."""

    name = "servo"

    def __init__(self, bus: ServoBus, *, max_failed_reads: int, rate_hz: float) -> None:
        self.bus = bus
        self.max_failed_reads = max_failed_reads
        self.rate_hz = rate_hz

    def check(self) -> Trip | None:
        """Look at the newest state read."""
        now = time.monotonic_ns()
        if self.bus.consecutive_failures >= self.max_failed_reads:
            return Trip(
                monitor="servo_silent",
                value=float(self.bus.consecutive_failures),
                limit=float(self.max_failed_reads),
                message=(
                    f"the servo did not answer {self.bus.consecutive_failures} reads in a row "
                    f"({self.bus.stats().last_error}): stopped. Check its power and cable"
                ),
                stamp_ns=now,
            )
        state = self.bus.state
        if state is None:
            return None
        if state.error_bits & ErrorBit.OVERLOAD:
            return Trip(
                monitor="servo_overload",
                value=float(state.error_bits),
                limit=0.0,
                message=(
                    "the servo reports an overload shutdown (it held the spring load too long): "
                    "stopped and withdrawing. Power-cycle or restart the servo, lower the "
                    "forces or shorten the dwell, then replay"
                ),
                stamp_ns=state.stamp_ns,
            )
        if state.error_bits & ErrorBit.INPUT_VOLTAGE:
            return Trip(
                monitor="servo_voltage",
                value=state.voltage_v,
                limit=0.0,
                message=(
                    f"the servo reports its supply at {state.voltage_v:.1f} V, out of range: "
                    "stopped. Check the 12 V supply"
                ),
                stamp_ns=state.stamp_ns,
            )
        if not state.force_on:
            return Trip(
                monitor="servo_force_off",
                value=0.0,
                limit=1.0,
                message="the servo's motor is off (it cannot hold the springs): stopped",
                stamp_ns=state.stamp_ns,
            )
        return None


class RobotMonitor:
    """``robot``: connection, safety stops and program state of the arm."""

    name = "robot"

    def __init__(self, robot: UrRobot, stream: RobotStream, *, rate_hz: float) -> None:
        self.robot = robot
        self.stream = stream
        self.rate_hz = rate_hz

    def check(self) -> Trip | None:
        """Look at the connection and the newest arm state."""
        now = time.monotonic_ns()
        if not self.robot.is_connected:
            return Trip(
                monitor="rtde_disconnect",
                value=0.0,
                limit=1.0,
                message=(
                    "the RTDE connection to the robot was lost: the controller's watchdog stops "
                    "the arm; the servo retracted. Check the network and the robot, then replay"
                ),
                stamp_ns=now,
            )
        latest = self.stream.latest
        if latest is None:
            return None
        st = latest.rtde
        if latest.emergency_stopped:
            monitor, what = "emergency_stop", "an emergency stop is active"
        elif latest.protective_stopped:
            monitor, what = "protective_stop", "the robot is in a protective stop"
        elif st.runtime_state != RuntimeState.PLAYING:
            state = _name(RuntimeState, st.runtime_state)
            monitor = "program_stopped"
            what = f"the control program is {state} (a watchdog expiry or a pendant stop ends it)"
        elif st.safety_mode not in (SafetyMode.NORMAL, SafetyMode.REDUCED):
            monitor, what = "safety_mode", f"the safety mode is {_name(SafetyMode, st.safety_mode)}"
        else:
            return None
        return Trip(
            monitor=monitor,
            value=float(st.safety_status_bits),
            limit=0.0,
            message=(
                f"{what}: the replay stopped and the servo retracted. Find the cause, clear it "
                "on the pendant, then replay"
            ),
            stamp_ns=latest.stamp_ns,
        )


def _name(enum: type[RuntimeState | SafetyMode], value: int) -> str:
    try:
        return enum(value).name
    except ValueError:
        return str(value)


class WatchdogKicker:
    """Arms the controller's RTDE watchdog and kicks it, so a dead process stops the arm."""

    def __init__(self, robot: UrRobot, *, min_hz: float, kick_hz: float) -> None:
        self.robot = robot
        self.min_hz = min_hz
        self._pacer = RateLoop(kick_hz, name="watchdog")
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.failures = 0

    def start(self) -> None:
        """Arm the watchdog and start kicking."""
        self.robot.arm_watchdog(self.min_hz)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="watchdog", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop kicking (the program then stops within ``1 / min_hz`` s unless disconnected)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def _run(self) -> None:
        while not self._stop.is_set():
            self._pacer.sleep()
            try:
                self.robot.kick_watchdog()
            except DeviceError:
                self.failures += 1
