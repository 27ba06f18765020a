"""``run_replay``: the whole replay as one library call (what ``auscult replay`` and the demo use).

Order, and what each step may leave behind:

1. approval gate (:func:`replay.approval_check.verify_approval`) - nothing is connected yet;
2. sites, scanned surface, robot connection, plan from the arm's present joints - nothing moved;
3. the other devices, the replay log (``replay-<n>.mcap``), the streaming threads, the monitors
   and the controller's watchdog; preflight of devices; the move to the check pose; the
   subject check - from here on everything is logged;
4. the sites (:mod:`replay.executor`), then back to the check pose.

Any failure after step 3 began ends with the robot stopped (the safety stop), the servo
retracted, the arm lifted along the site's axis where it can move, a ``replay_abort`` event whose
``release`` says what was and could not be done, and a properly closed log; the raised error
carries the :class:`ReplayReport`.
"""

from __future__ import annotations

import logging
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from formats.events import EventKind
from replay.errors import MonitorTrip, ReplayAbortedError, ReplayError
from replay.plan import PlanInputs, ReplayPlan, build_plan, path_checker
from replay.prepare import PreparedReplay, ReplayOptions, prepare
from replay.realtime import demote_threads, promote_threads
from replay.refine.refiner import Refiner, SiteRefinement
from replay.rig_session import ReplayRig
from replay.safety import Trip
from rig.errors import DeviceError

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path

    from formats.geometry import Vector
    from replay.config import ReplayConfig
    from replay.executor import Executor, Release, SiteResult
    from rig.config import RigConfig

_log = logging.getLogger(__name__)


VIRTUAL_RIG_STALE_S = 0.5
"""Stale bound on the virtual rig (the real rig's default is 100 ms): the simulator shares the
machine's cores with the replay and, on a busy 2-core machine, stalls its device servers for up
to ~0.3 s (257-290 ms seen during a full test run); a clean-clone CI run on a quiet machine saw
one of 444 ms in its long-lived test process (the safety benchmark, 463-802 ms once every 31
runs: suspected full garbage collections of a growing heap, not yet confirmed). Injected
dropouts (tests) last 0.8 s."""


VIRTUAL_RIG_SERVO_TIMEOUT_S = 0.25
"""Servo reply timeout on the virtual rig (the real rig's default is 0.1 s): its pty answers
from a process that shares the cores, and on a busy machine a reply took over 0.1 s three times
in a row (a ``servo_silent`` stop in the demo while tests ran beside it)."""


def virtual_rig_limits(rig: RigConfig) -> RigConfig:
    """``rig`` with the virtual rig's stale bound and servo timeout (never tighter than its own)."""
    stale = max(rig.safety.stale_after_s, VIRTUAL_RIG_STALE_S)
    servo_timeout = max(rig.servo.timeout_s, VIRTUAL_RIG_SERVO_TIMEOUT_S)
    return replace(
        rig,
        safety=replace(rig.safety, stale_after_s=stale),
        servo=replace(rig.servo, timeout_s=servo_timeout),
    )


@dataclass(frozen=True, kw_only=True)
class ReplayReport:
    """What a replay did."""

    log_path: Path | None
    completed: bool
    sites: tuple[SiteResult, ...]
    abort_reason: str = ""
    trips: tuple[Trip, ...] = ()
    withdrawal: str = ""
    release: Release | None = None
    """How the contact was released after a stop (``None``: no stop)."""
    loop_rate_hz: float = 0.0
    loop_jitter_p99_s: float = 0.0
    loop_overruns: int = 0
    duration_s: float = 0.0
    plan: ReplayPlan | None = None
    subject_rms_m: float | None = None
    stop_reaction_s: float | None = None
    refinements: tuple[SiteRefinement, ...] = ()
    """Per site the sound-guided search's outcome (``--refine sound``)."""


def _outcomes(refiner: Refiner | None) -> tuple[SiteRefinement, ...]:
    return () if refiner is None else tuple(refiner.outcomes)


def _plan_inputs(
    prepared: PreparedReplay, rig: RigConfig, config: ReplayConfig, start_q: Vector
) -> PlanInputs:
    return PlanInputs(
        sites=prepared.sites,
        surface=prepared.surface,
        limits=rig.safety,
        T_tool0_stethoscope=rig.calibration.T_tool0_stethoscope,
        T_tool0_camera=rig.calibration.T_tool0_camera,
        start_q=start_q,
        config=config,
    )


def make_plan(
    prepared: PreparedReplay, rig: RigConfig, config: ReplayConfig, start_q: Vector
) -> ReplayPlan:
    """Layer 2: the checked plan from ``start_q``."""
    return build_plan(_plan_inputs(prepared, rig, config, start_q))


def run_replay(
    session_dir: Path,
    rig: RigConfig,
    *,
    options: ReplayOptions | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ReplayReport:
    """Replay the approved sites of ``session_dir`` on ``rig`` (see the module docstring).

    Raises
    ------
    ApprovalError, TargetsError, PlanError
        Before anything moved (no log is written).
    PreflightError, MonitorTrip, ReplayAbortedError
        After the log was opened; ``err.report`` holds the :class:`ReplayReport`.

    """
    opts = options or ReplayOptions()
    prepared = prepare(session_dir, rig, opts)
    previous_switch = sys.getswitchinterval()
    sys.setswitchinterval(0.0005)  # the loop threads must get the GIL within a fraction of a ms
    promote_threads(opts.config.loop.realtime_priority)  # threads started later inherit it
    started = time.monotonic()
    try:
        with ExitStack() as stack:
            run = ReplayRig(session_dir, rig, prepared, opts, stack)
            robot = run.connect_robot()
            plan = make_plan(prepared, rig, opts.config, robot.joints())
            run.plan = plan
            try:
                executor = run.start(robot, plan)
            except BaseException as err:
                if run.log is not None:
                    run.log.close(abort_reason=f"devices failed to start: {err}")
                if isinstance(err, DeviceError):
                    raise ReplayAbortedError(
                        f"the replay could not start its devices ({err}); nothing moved"
                    ) from err
                raise
            refiner = None
            if opts.refine is not None:
                refiner = Refiner(
                    approval=prepared.approval.approval,
                    checker=path_checker(_plan_inputs(prepared, rig, opts.config, plan.start_q)),
                    surface=prepared.surface,
                    options=opts.refine,
                )
                executor.refine = refiner
            try:
                report = _execute(run, executor, plan, progress, started)
            except ReplayError as err:
                if isinstance(err.report, ReplayReport):
                    err.report = replace(err.report, refinements=_outcomes(refiner))
                raise
            return replace(report, refinements=_outcomes(refiner))
    finally:
        sys.setswitchinterval(previous_switch)
        if opts.config.loop.realtime_priority > 0:
            demote_threads()


def _execute(
    run: ReplayRig,
    executor: Executor,
    plan: ReplayPlan,
    progress: Callable[[int, int], None] | None,
    started: float,
) -> ReplayReport:
    log = run.log
    assert log is not None
    results: list[SiteResult] = []
    error: BaseException | None = None
    withdrawal = ""
    try:
        run.preflight(executor, plan)
        results = executor.run_sites(plan, progress)
    except BaseException as err:  # noqa: BLE001 - every way out stops the robot first
        error = err
        if isinstance(err, DeviceError):
            run.safety.tripped.wait(0.2)  # let the monitor that knows the cause speak first
        reason = "interrupted by the operator" if isinstance(err, KeyboardInterrupt) else str(err)
        run.safety.trip(
            Trip(
                monitor="operator" if isinstance(err, KeyboardInterrupt) else "executor",
                value=float("nan"),
                limit=float("nan"),
                message=reason,
                stamp_ns=time.monotonic_ns(),
            )
        )
        withdrawal = executor.withdraw()
        first = run.safety.first
        if first is not None and first.monitor not in ("executor", "operator"):
            reason = first.message  # the monitor that stopped it knows the cause
        log.event(
            EventKind.REPLAY_ABORT,
            detail={
                "reason": reason,
                "withdrawal": withdrawal,
                "release": None if executor.release is None else executor.release.to_json(),
                "trips": [t.monitor for t in run.safety.trips],
            },
        )
    else:
        log.event(
            EventKind.REPLAY_END,
            detail={
                "sites": [r.to_json() for r in results],
                "completed": all(r.completed for r in results),
            },
        )
    stats = run.loop.stats()
    first = run.safety.first
    reason = ""
    if error is not None:
        reason = (
            str(error)
            if first is None or first.monitor in ("executor", "operator")
            else (first.message)
        )
    report = ReplayReport(
        log_path=log.path,
        completed=error is None and all(r.completed for r in results),
        sites=tuple(results),
        abort_reason=reason,
        trips=tuple(run.safety.trips),
        withdrawal=withdrawal,
        release=executor.release,
        loop_rate_hz=stats.rate_hz,
        loop_jitter_p99_s=stats.jitter_p99_s,
        loop_overruns=stats.overruns,
        duration_s=time.monotonic() - started,
        plan=plan,
        subject_rms_m=run.subject_rms,
        stop_reaction_s=run.safety.reaction_s,
    )
    recorder = {
        "loop_rate_hz": f"{stats.rate_hz:.1f}",
        "loop_period_p99_s": f"{stats.period_p99_s:.5f}",
        "loop_jitter_p99_s": f"{stats.jitter_p99_s:.5f}",
        "loop_overruns": str(stats.overruns),
        "robot_sample_rate_hz": f"{run.stream.stats().rate_hz:.1f}",
        "servo_bus": repr(run.bus.stats()),
        "trips": ",".join(t.monitor for t in run.safety.trips),
        "log_errors": "; ".join(log.errors),
    }
    log.close(abort_reason=reason, recorder=recorder)
    if error is None:
        return report
    wrapped = _wrapped(error, first, f" (replay log: {report.log_path})")
    if wrapped is None:  # a bug: the robot was stopped and the log closed; keep the traceback
        raise error
    wrapped.report = report
    raise wrapped from error


def _wrapped(error: BaseException, first: Trip | None, where: str) -> ReplayError | None:
    """The error ``run_replay`` raises for ``error`` (``None``: re-raise it as it is)."""
    if isinstance(error, ReplayError):
        if first is not None and first.monitor not in ("executor", "operator"):
            return MonitorTrip(
                first.message + where, monitor=first.monitor, value=first.value, limit=first.limit
            )
        return type(error)(f"{error}{where}") if type(error) is not MonitorTrip else error
    if isinstance(error, DeviceError):
        return ReplayAbortedError(f"a device failed during the replay: {error}{where}")
    if isinstance(error, KeyboardInterrupt):
        return ReplayAbortedError(f"replay interrupted by the operator; the robot stopped{where}")
    return None


def report_of(error: BaseException) -> ReplayReport | None:
    """The report carried by an error from :func:`run_replay`, if any."""
    value: Any = getattr(error, "report", None)
    return value if isinstance(value, ReplayReport) else None
