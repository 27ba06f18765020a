"""Each monitor trips on its condition and not otherwise; the safety stop acts once (fakes only)."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import pytest

from replay.force_loop import LoopMode, LoopSample
from replay.monitors import (
    CrossCheckMonitor,
    FtMonitor,
    MonitorThread,
    RobotMonitor,
    ServoMonitor,
    SpringMonitor,
    StaleMonitor,
)
from replay.robot_stream import RobotSample
from replay.safety import SafetyStop, Trip
from replay.servo_bus import BusStats
from rig.errors import DeviceConnectionError
from rig.mightyzap.driver import ServoState
from rig.netft.driver import NetFTSample
from rig.ur.connection import RtdeSample
from rig.ur.states import RuntimeState, SafetyMode, SafetyStatus


def _ft(force_z: float, status: int = 0, stamp: int | None = None) -> NetFTSample:
    return NetFTSample(
        1, 1, status, (0, 0, 0, 0, 0, 0), np.array([0.1, -0.2, force_z, 0.0, 0.0, 0.0]),
        time.monotonic_ns() if stamp is None else stamp,
    )  # fmt: skip


@dataclass
class FakeFt:
    queue: list[NetFTSample] = field(default_factory=list)
    age: float | None = 0.001

    def drain(self) -> list[NetFTSample]:
        out, self.queue = self.queue, []
        return out

    def age_s(self) -> float | None:
        return self.age


def _sample(compression_m: float, *, in_range: bool = True, age_s: float = 0.0) -> LoopSample:
    return LoopSample(
        stamp_ns=time.monotonic_ns() - int(age_s * 1e9), compression_m=compression_m,
        force_n=max(0.0, compression_m) * 900.0, in_range=in_range, goal_mm=13.5,
        setpoint_n=5.0, mode=LoopMode.REGULATE, in_contact=compression_m > 3e-4, saturated=False,
    )  # fmt: skip


@dataclass
class FakeLoop:
    latest: LoopSample | None = None
    heartbeat: float = 0.0
    retracted: int = 0

    def heartbeat_age_s(self) -> float:
        return self.heartbeat

    def retract(self) -> None:
        self.retracted += 1


@dataclass
class FakeBus:
    state: ServoState | None = None
    age: float | None = 0.01
    consecutive_failures: int = 0

    def state_age_s(self) -> float | None:
        return self.age

    def stats(self) -> BusStats:
        return BusStats(
            goals_sent=0, goals_superseded=0, state_reads=0, failed_reads=0, last_error="timeout"
        )


def _servo(error_bits: int = 0, *, force_on: bool = True) -> ServoState:
    return ServoState(
        stamp_ns=time.monotonic_ns(), servo_id=0, goal_position_raw=2048,
        present_position_raw=2048, goal_position_m=0.0135, present_position_m=0.0135,
        moving=False, force_on=force_on, error_bits=error_bits, overload=bool(error_bits & 0x20),
        voltage_v=12.0, operating_rate=0.2,
    )  # fmt: skip


def _rtde(*, safety_bits: int = 1, runtime: int = 2, safety_mode: int = 1) -> RobotSample:
    rtde = RtdeSample(
        controller_time_s=1.0, q=[0.0] * 6, qd=[0.0] * 6, target_q=[0.0] * 6,
        target_moment=[0.0] * 6, tcp_pose=[0.1, -0.4, 0.3, 0.0, 3.14, 0.0], tcp_speed=[0.0] * 6,
        tcp_force=[0.0] * 6, robot_mode=7, safety_mode=safety_mode, runtime_state=runtime,
        robot_status_bits=3, safety_status_bits=safety_bits, speed_scaling=1.0,
    )  # fmt: skip
    return RobotSample(stamp_ns=time.monotonic_ns(), rtde=rtde)


@dataclass
class FakeStream:
    latest: RobotSample | None = None
    age: float | None = 0.005

    def age_s(self) -> float | None:
        return self.age


@dataclass
class FakeRobot:
    is_connected: bool = True
    stops: int = 0
    fail: bool = False

    def stop(self) -> None:
        self.stops += 1
        if self.fail:
            raise DeviceConnectionError("gone")


@dataclass
class FakeSteth:
    age: float | None = 0.02

    def health(self) -> Any:
        return type("H", (), {"age_s": self.age})()


def test_ft_ceiling_checks_every_record_after_the_bias() -> None:
    ft = FakeFt(queue=[_ft(-3.4) for _ in range(100)])  # the tool's weight, in the air
    seen: list[NetFTSample] = []
    monitor = FtMonitor(ft, ceiling_n=20.0, rate_hz=200.0, on_sample=seen.append)  # type: ignore[arg-type]
    assert monitor.check() is None
    monitor.take_bias()
    # 19.5 N of contact on top of the weight: -22.9 raw, 19.5 after the bias: no trip.
    ft.queue = [_ft(-3.4 - 19.5), _ft(-3.4 - 5.0)]
    assert monitor.check() is None
    assert monitor.axial_force_n == pytest.approx(5.0)
    # One record above the ceiling among harmless ones trips, with that record's value.
    ft.queue = [_ft(-8.4), _ft(-3.4 - 20.5), _ft(-8.4)]
    trip = monitor.check()
    assert trip is not None
    assert trip.monitor == "ft_ceiling"
    assert trip.value == pytest.approx(20.5, abs=1e-9)
    assert trip.limit == 20.0
    assert len(seen) == 105  # every record goes to the log
    ft.queue = [_ft(-3.4, status=0x80000000)]
    status = monitor.check()
    assert status is not None
    assert status.monitor == "ft_status"


def _crosscheck(loop: FakeLoop, **changes: float) -> tuple[FtMonitor, CrossCheckMonitor]:
    ft_monitor = FtMonitor(FakeFt(queue=[_ft(0.0)]), ceiling_n=20.0, rate_hz=1.0)  # type: ignore[arg-type]
    ft_monitor.check()
    ft_monitor.take_bias()
    limits = {
        "tolerance_n": 2.0, "fraction": 0.3, "hold_s": 0.05, "shift_n": 0.75,
        "shift_hold_s": 0.05, "settle_s": 0.05,
    }  # fmt: skip
    limits.update(changes)
    return ft_monitor, CrossCheckMonitor(ft_monitor, loop, rate_hz=100.0, **limits)  # type: ignore[arg-type]


def _reads(ft_monitor: FtMonitor, loop: FakeLoop, force_n: float) -> None:
    """The F/T reads ``force_n`` now, and the springs' newest sample is fresh."""
    ft_monitor.axial_force_n = force_n
    ft_monitor.axial_stamp_ns = time.monotonic_ns()
    assert loop.latest is not None
    loop.latest = replace(loop.latest, stamp_ns=time.monotonic_ns())


def _settle(monitor: CrossCheckMonitor, loop: FakeLoop) -> None:
    """Past the settling window: the baseline is taken."""
    assert monitor.check() is None
    time.sleep(0.06)
    _reads(monitor.ft, loop, monitor.ft.axial_force_n)
    assert monitor.check() is None


def _held(monitor: CrossCheckMonitor, loop: FakeLoop) -> Trip | None:
    """Check again after the hold, with both readings fresh."""
    time.sleep(0.06)
    _reads(monitor.ft, loop, monitor.ft.axial_force_n)
    return monitor.check()


def test_crosscheck_needs_a_lasting_disagreement() -> None:
    loop = FakeLoop(latest=_sample(0.0055))  # springs: 4.95 N
    ft_monitor, monitor = _crosscheck(loop, shift_n=20.0)  # the absolute check alone
    ft_monitor.axial_force_n = 5.5
    assert monitor.check() is None  # agree within 2 N + 30 %
    ft_monitor.axial_force_n = 12.0
    assert monitor.check() is None  # disagreement starts: not yet held
    time.sleep(0.06)
    trip = monitor.check()
    assert trip is not None
    assert trip.monitor == "ft_crosscheck"
    ft_monitor.axial_force_n = 5.0
    assert monitor.check() is None  # agreement resets the hold


def test_crosscheck_sees_a_drifting_zero_long_before_the_absolute_tolerance() -> None:
    loop = FakeLoop(latest=_sample(0.0055))  # springs: 4.95 N
    ft_monitor, monitor = _crosscheck(loop)
    _reads(ft_monitor, loop, 5.6)  # a calibration offset of 0.65 N: the baseline keeps it
    _settle(monitor, loop)
    _reads(ft_monitor, loop, 5.6 - 0.7)  # the zero drifted 0.7 N: inside 0.75 N
    assert monitor.check() is None
    assert _held(monitor, loop) is None
    _reads(ft_monitor, loop, 5.6 - 0.9)  # 0.9 N: far inside the absolute 3.5 N, but a shift
    assert monitor.check() is None  # not yet held
    trip = _held(monitor, loop)
    assert trip is not None
    assert trip.value == pytest.approx(0.9, abs=1e-9)
    assert trip.limit == pytest.approx(0.75, abs=1e-9)  # the springs did not move
    assert "moved apart" in trip.message


def test_crosscheck_shift_leaves_a_frozen_reading_to_the_stale_monitor() -> None:
    loop = FakeLoop(latest=_sample(0.0055))
    ft_monitor, monitor = _crosscheck(loop)
    _reads(ft_monitor, loop, 4.95)
    _settle(monitor, loop)
    # The distance sensor stops delivering while the F/T sees the force change by 2 N.
    ft_monitor.axial_force_n = 6.95
    ft_monitor.axial_stamp_ns = time.monotonic_ns()
    assert monitor.check() is None
    time.sleep(0.06)  # the springs' newest sample is now 60 ms old
    ft_monitor.axial_stamp_ns = time.monotonic_ns()
    assert monitor.check() is None
    # Fresh again and still 2 N apart: now it is a shift.
    _reads(ft_monitor, loop, 6.95)
    assert monitor.check() is None
    trip = _held(monitor, loop)
    assert trip is not None
    assert trip.value == pytest.approx(2.0, abs=1e-9)


def test_crosscheck_shift_allows_a_real_change_of_force() -> None:
    loop = FakeLoop(latest=_sample(0.0055))  # 4.95 N
    ft_monitor, monitor = _crosscheck(loop)
    _reads(ft_monitor, loop, 4.95)
    _settle(monitor, loop)
    # The patient breathes into the probe: 3 N more on both, the F/T's gain 10 % higher.
    loop.latest = _sample(0.0055 + 3.0 / 900.0)
    _reads(ft_monitor, loop, 4.95 + 3.3)
    assert monitor.check() is None
    assert _held(monitor, loop) is None  # 0.3 N shift against 0.75 + 0.3 x 3 N


def test_crosscheck_shift_judges_each_contact_against_itself() -> None:
    loop = FakeLoop(latest=_sample(0.0055))
    ft_monitor, monitor = _crosscheck(loop)
    _reads(ft_monitor, loop, 4.95)
    _settle(monitor, loop)
    loop.latest = _sample(0.0)  # contact ends: the baseline goes
    _reads(ft_monitor, loop, 0.0)
    assert monitor.check() is None
    loop.latest = _sample(0.0055)  # a new contact, the F/T now 1.5 N above the springs
    _reads(ft_monitor, loop, 6.45)
    _settle(monitor, loop)
    assert _held(monitor, loop) is None  # its own baseline: no shift
    _reads(ft_monitor, loop, 4.95)  # back to the old difference: a 1.5 N shift
    assert monitor.check() is None
    trip = _held(monitor, loop)
    assert trip is not None
    assert trip.value == pytest.approx(1.5, abs=1e-9)


def _stale(**changes: Any) -> tuple[StaleMonitor, dict[str, Any]]:
    parts: dict[str, Any] = {
        "ft": FakeFt(), "loop": FakeLoop(latest=_sample(0.0)), "bus": FakeBus(),
        "robot": FakeStream(latest=_rtde()), "stethoscope": FakeSteth(),
    }  # fmt: skip
    parts.update(changes)
    monitor = StaleMonitor(
        **parts, stale_s=0.1, ft_stale_s=0.1, servo_stale_s=0.5, audio_stale_s=0.5, rate_hz=100.0
    )
    return monitor, parts


STALE_CASES = {
    "F/T sensor": lambda: {"ft": FakeFt(age=0.15)},
    "distance sensor": lambda: {"loop": FakeLoop(latest=_sample(0.0, age_s=0.2))},
    "spring loop": lambda: {"loop": FakeLoop(latest=_sample(0.0), heartbeat=0.3)},
    "servo": lambda: {"bus": FakeBus(age=0.6)},
    "arm state": lambda: {"robot": FakeStream(latest=_rtde(), age=0.2)},
    "stethoscope audio": lambda: {"stethoscope": FakeSteth(age=0.7)},
}


@pytest.mark.parametrize("what", list(STALE_CASES))
def test_stale_names_the_stream(what: str) -> None:
    fresh, _ = _stale()
    assert fresh.check() is None
    monitor, _ = _stale(**STALE_CASES[what]())
    trip = monitor.check()
    assert trip is not None
    assert trip.monitor == "stale"
    assert what in trip.message


def test_stale_gives_a_stream_time_to_start(monkeypatch: pytest.MonkeyPatch) -> None:
    from replay import monitors

    monkeypatch.setattr(monitors, "STARTUP_S", 0.05)
    monitor, _ = _stale(ft=FakeFt(age=None))
    assert monitor.check() is None  # no record yet, but just started
    time.sleep(0.06)
    trip = monitor.check()
    assert trip is not None
    assert "never" in trip.message


def test_spring_range() -> None:
    loop = FakeLoop(latest=_sample(0.010))
    monitor = SpringMonitor(loop, max_compression_m=0.025, min_compression_m=-0.003, rate_hz=1.0)  # type: ignore[arg-type]
    assert monitor.check() is None
    for sample in (_sample(0.026), _sample(-0.004), _sample(0.010, in_range=False)):
        loop.latest = sample
        trip = monitor.check()
        assert trip is not None
        assert trip.monitor == "spring"


def test_servo_flags_and_silence() -> None:
    bus = FakeBus(state=_servo())
    monitor = ServoMonitor(bus, max_failed_reads=3, rate_hz=1.0)  # type: ignore[arg-type]
    assert monitor.check() is None
    for state, name in ((_servo(0x20), "servo_overload"), (_servo(0x01), "servo_voltage"),
                        (_servo(force_on=False), "servo_force_off")):  # fmt: skip
        bus.state = state
        trip = monitor.check()
        assert trip is not None
        assert trip.monitor == name
    bus.state = _servo()
    bus.consecutive_failures = 3
    trip = monitor.check()
    assert trip is not None
    assert trip.monitor == "servo_silent"


@pytest.mark.parametrize(
    ("robot", "sample", "name"),
    [
        (FakeRobot(is_connected=False), _rtde(), "rtde_disconnect"),
        (FakeRobot(), _rtde(safety_bits=SafetyStatus.PROTECTIVE_STOPPED), "protective_stop"),
        (FakeRobot(), _rtde(safety_bits=SafetyStatus.EMERGENCY_STOPPED), "emergency_stop"),
        (FakeRobot(), _rtde(runtime=RuntimeState.STOPPED), "program_stopped"),
        (FakeRobot(), _rtde(safety_mode=SafetyMode.FAULT), "safety_mode"),
    ],
)
def test_robot_conditions(robot: FakeRobot, sample: RobotSample, name: str) -> None:
    assert RobotMonitor(FakeRobot(), FakeStream(latest=_rtde()), rate_hz=1.0).check() is None  # type: ignore[arg-type]
    trip = RobotMonitor(robot, FakeStream(latest=sample), rate_hz=1.0).check()  # type: ignore[arg-type]
    assert trip is not None
    assert trip.monitor == name


def _trip(name: str) -> Trip:
    return Trip(monitor=name, value=1.0, limit=0.0, message=name, stamp_ns=time.monotonic_ns())


def test_safety_stop_acts_once_and_sets_every_event() -> None:
    robot, loop = FakeRobot(fail=True), FakeLoop()
    logged: list[Trip] = []
    safety = SafetyStop(robot=robot, loop=loop, on_trip=logged.append)  # type: ignore[arg-type]
    before = safety.register(threading.Event())
    safety.trip(_trip("ft_ceiling"))
    safety.trip(_trip("ft_ceiling"))  # the same monitor again: ignored
    safety.trip(_trip("stale"))
    assert (robot.stops, loop.retracted) == (1, 1)  # acted on the first trip only
    assert safety.stop_errors == ["gone"]  # a lost connection does not stop the rest
    assert before.is_set()
    assert safety.register(threading.Event()).is_set()  # already tripped: set at once
    assert [t.monitor for t in safety.trips] == ["ft_ceiling", "stale"]
    assert [t.monitor for t in logged] == ["ft_ceiling", "stale"]
    assert safety.first is not None
    assert safety.first.monitor == "ft_ceiling"


def test_a_failing_monitor_is_a_fault() -> None:
    class Broken:
        name = "broken"
        rate_hz = 500.0

        def check(self) -> Trip | None:
            raise RuntimeError("sensor driver bug")

    safety = SafetyStop(robot=None, loop=None)
    thread = MonitorThread(Broken(), safety)
    thread.start()
    try:
        assert safety.tripped.wait(2.0)
    finally:
        thread.stop()
    assert safety.first is not None
    assert safety.first.monitor == "broken"
    assert "sensor driver bug" in safety.first.message
