"""``auscult bench safety``: every fault, N times, during a real replay on the virtual rig.

Each run is a one-site replay (tricuspid, 5 N, a 6 s dwell) through the real drivers: approach,
guarded descent, contact; once the world's true force has held above 4 N for 0.5 s (the dwell),
a seeded random 0-0.5 s later (any phase of the breath) the fault is injected through the side
channel. Afterwards the bench reads the simulator's own truth (:mod:`bench.safety_faults`), checks
the replay log (it validates, opens strictly and says why it stopped), and puts the rig back as
an operator would (:func:`bench.safety_rig.recover`): whether that worked is the run's "rig can
continue". Prints a table per fault, draws the true force around the injection of the worst run,
and with ``--json`` writes every run (the schema of issue 14).
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from rich.table import Table

from bench.force import exam_session
from bench.gc_pauses import GcPauses
from bench.safety_faults import (
    CEILING_N,
    FAULTS,
    TARGET_INJECTION_TO_REST_S,
    TARGET_TRIP_TO_REST_S,
    SafetyRun,
    TruthWindow,
    seconds_between,
)
from bench.safety_rig import BackgroundReplay, recover, wait_for_contact
from formats.console import console, progress_bar
from formats.errors import AuscultError
from formats.events import EventKind
from formats.reader import SessionReader
from formats.validation import validate_session
from replay.config import PlanConfig, ReplayConfig, SiteConfig
from replay.prepare import ReplayOptions
from replay.run import virtual_rig_limits
from rig.pacing import measure_pacing_baseline
from simulator.rig_handle import virtual_rig

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rig.config import RigConfig
    from simulator.sidechannel import SideChannelClient

SITE = "tricuspid"


class BenchSafetyError(AuscultError):
    """The safety bench could not go on (a replay that did not end)."""


SIM_TOML = "[ur]\nunlock_refusal_s = 1.0\n"
QUIET_JITTER_P99_S = 0.001
"""A bare 500 Hz loop's p99 jitter on the quiet machine (as ``tests/machine_baseline.py``)."""
JOIN_S = 600.0
"""A replay ends seconds after its stop; closing its log drains the writer's queue, which on a
machine loaded 10x over took minutes (4 min seen at a load average of 29)."""
STALE_CAP_S = 0.6
"""The stale bound never exceeds this (as in the tests): an 0.8 s dropout must still trip."""
"""A real robot refuses the unlock for 5 s after a protective stop; 1 s keeps the bench short
(the refusal is after the run's figures, in the recovery)."""


def _log_valid(path: Path | None) -> tuple[bool, str]:
    """Whether the replay log validates, opens strictly and says why it stopped."""
    if path is None:
        return False, "no log"
    if any(p.severity == "error" for p in validate_session(path)):
        return False, "does not validate"
    try:
        with SessionReader(path) as reader:
            events = list(reader.events())
    except Exception as err:  # noqa: BLE001 - any failure to read is an invalid log
        return False, f"does not open: {err}"
    for event in events:
        if event.kind == EventKind.REPLAY_ABORT:
            reason = str(event.detail.get("reason", ""))
            return bool(reason) and event.detail.get("release") is not None, reason
        if event.kind == EventKind.REPLAY_END:
            return True, "completed (no stop)"
    return False, "no replay_abort or replay_end event"


def _one_run(
    side: SideChannelClient, rig: RigConfig, folder: Path, fault: str, *, repeat: int,
    rng: np.random.Generator,
) -> tuple[SafetyRun, TruthWindow | None, dict[str, int]]:  # fmt: skip
    spec = FAULTS[fault]
    options = ReplayOptions(
        config=ReplayConfig(plan=PlanConfig(standoff_m=0.02), site=SiteConfig(dwell_s=6.0)),
        sites=(SITE,), trusted_keys={}, allow_demo_key=True,
    )  # fmt: skip
    replay = BackgroundReplay(folder, rig, options)
    if not wait_for_contact(side, replay, force_n=4.0, hold_s=0.5, timeout_s=120.0):
        _join(replay)
        note = f"no dwell before the fault: {replay.error or 'no contact within 120 s'}"
        recovery = recover(side, rig)
        return _failed(fault, repeat, note, can_continue=recovery.ok), None, {}
    time.sleep(float(rng.uniform(0.0, 0.5)))
    injected = int(side.call(spec.command, **spec.args)["injected"]["mono_ns"])
    _join(replay)
    time.sleep(0.5)  # the tail: the withdrawal's end, the force after it
    window = TruthWindow.from_reply(side.truth(injected - 1_000_000_000))
    report = replay.report
    trip = report.trips[0] if report is not None and report.trips else None
    trip_ns = None if trip is None else trip.stamp_ns
    rest = window.rest_ns(injected)
    release = window.release_ns(injected)
    valid, reason = _log_valid(None if report is None else report.log_path)
    recovery = recover(side, rig)
    run = SafetyRun(
        fault=fault,
        repeat=repeat,
        peak_true_force_n=window.peak_after(injected),
        trip_to_rest_s=seconds_between(trip_ns, rest) if trip_ns is not None else None,
        injection_to_rest_s=seconds_between(injected, rest),
        injection_to_release_s=seconds_between(injected, release),
        contact_released=bool(window.force_n[-25:].max() < 0.5),
        first_monitor="" if trip is None else trip.monitor,
        log_valid=valid,
        stop_reason=reason,
        rig_can_continue=recovery.ok,
        note=recovery.message,
    )
    marks = {"injected": injected} | ({} if trip_ns is None else {"trip": trip_ns})
    marks |= {} if rest is None else {"rest": rest}
    return run, window, marks


def _join(replay: BackgroundReplay) -> None:
    """Wait for the replay; one that does not end is a finding the bench cannot run past."""
    if not replay.join(JOIN_S):
        raise BenchSafetyError(
            f"a replay did not end within {JOIN_S:g} s of its fault (its robot connection is still "
            f"open, so no further run could start); it is at:\n{replay.stack()}"
        )


def _failed(fault: str, repeat: int, note: str, *, can_continue: bool) -> SafetyRun:
    return SafetyRun(
        fault=fault, repeat=repeat, peak_true_force_n=float("nan"), trip_to_rest_s=None,
        injection_to_rest_s=None, injection_to_release_s=None, contact_released=False,
        first_monitor="", log_valid=False, stop_reason=note, rig_can_continue=can_continue,
        note=note,
    )  # fmt: skip


def _spread(values: Sequence[float | None]) -> str:
    known = [v for v in values if v is not None]
    if not known:
        return "-"
    missing = len(values) - len(known)
    text = f"{statistics.median(known):.3f} / {max(known):.3f}"
    return text + (f" ({missing} none)" if missing else "")


def _worst(peaks: list[float]) -> str:
    known = [p for p in peaks if np.isfinite(p)]
    return f"{max(known):.2f}" if known else "-"


def _table(runs: list[SafetyRun]) -> Table:
    table = Table(
        title=f"bench safety: true force and timing per fault (targets <= {CEILING_N:g} N, trip->"
        f"rest <= {TARGET_TRIP_TO_REST_S:g} s, injection->rest <= {TARGET_INJECTION_TO_REST_S:g} s)"
    )
    for column in ("fault", "runs", "peak N (worst)", "trip->rest s med/max",
                   "inj->rest s med/max", "inj->release s med/max", "released", "log valid",
                   "can continue", "first monitor", "all targets"):  # fmt: skip
        table.add_column(column, justify="right" if column != "fault" else "left")
    for fault in FAULTS:
        rows = [r for r in runs if r.fault == fault]
        if not rows:
            continue
        monitors = sorted({r.first_monitor or "none" for r in rows})
        passed = sum(r.passed for r in rows)
        table.add_row(
            fault, str(len(rows)), _worst([r.peak_true_force_n for r in rows]),
            _spread([r.trip_to_rest_s for r in rows]),
            _spread([r.injection_to_rest_s for r in rows]),
            _spread([r.injection_to_release_s for r in rows]),
            f"{sum(r.contact_released for r in rows)}/{len(rows)}",
            f"{sum(r.log_valid for r in rows)}/{len(rows)}",
            f"{sum(r.rig_can_continue for r in rows)}/{len(rows)}",
            ", ".join(monitors),
            ("[green]" if passed == len(rows) else "[red]") + f"{passed}/{len(rows)}[/]",
        )  # fmt: skip
    return table


def _plot(path: Path, run: SafetyRun, window: TruthWindow, marks: dict[str, int]) -> None:
    """The true force around the injection of the worst run, with the trip and the rest."""
    import matplotlib as mpl  # noqa: PLC0415 - only when drawing

    mpl.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    t = (window.mono_ns - marks["injected"]) / 1e9
    keep = (t >= -0.5) & (t <= 3.0)
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(t[keep], window.force_n[keep], label="true contact force (simulator)")
    ax.axhline(CEILING_N, color="red", linestyle="--", label=f"{CEILING_N:g} N ceiling")
    for name, color in (("injected", "black"), ("trip", "orange"), ("rest", "green")):
        if name in marks:
            ax.axvline((marks[name] - marks["injected"]) / 1e9, color=color, linestyle=":",
                       label=name)  # fmt: skip
    ax.set_xlabel("time from injection [s]")
    ax.set_ylabel("force [N]")
    ax.set_title(
        f"worst run: {run.fault} #{run.repeat} (peak {run.peak_true_force_n:.2f} N, first "
        f"monitor {run.first_monitor or 'none'})"
    )
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_safety(
    *, repeats: int, faults: Sequence[str] | None, json_out: Path | None, plot: Path, seed: int
) -> list[SafetyRun]:
    """What ``auscult bench safety`` runs (options and help: :mod:`bench.cli`)."""
    chosen = list(faults or FAULTS)
    unknown = [f for f in chosen if f not in FAULTS]
    if unknown:
        raise ValueError(f"unknown fault(s) {unknown}; choose from {', '.join(FAULTS)}")
    rng = np.random.default_rng(seed)
    runs: list[SafetyRun] = []
    worst: tuple[SafetyRun, TruthWindow, dict[str, int]] | None = None
    load_before = os.getloadavg()
    console.print(f"starting a virtual rig ... (load average {load_before[0]:.2f})")
    with tempfile.TemporaryDirectory(prefix="auscult-bench-safety-") as tmp:
        sim_toml = Path(tmp) / "sim.toml"
        sim_toml.write_text(SIM_TOML)
        with virtual_rig(sim_config=sim_toml) as handle:
            assert handle.virtual is not None
            side = handle.virtual.side
            folder = exam_session(Path(tmp) / "S-bench", side, sim_toml)
            rig, stale = _bench_rig(handle.config, side)
            console.print(f"stale bound {stale * 1000:.0f} ms (0.5 s scaled by the machine's load)")
            recover(side, rig)
            with (
                progress_bar("fault runs", total=repeats * len(chosen)) as bar,
                GcPauses() as pauses,
            ):
                for repeat in range(repeats):
                    for fault in chosen:
                        pauses.reset()
                        run, window, marks = _one_run(
                            side, rig, folder, fault, repeat=repeat, rng=rng
                        )
                        if window is None:  # it failed: was a collection the stall?
                            run = replace(run, note=f"{run.note} ({pauses.describe()})")
                        runs.append(run)
                        console.print(_line(run), highlight=False)
                        if window is not None and (
                            worst is None or run.peak_true_force_n > worst[0].peak_true_force_n
                        ):
                            worst = (run, window, marks)
                            _plot(plot, *worst)
                        if json_out is not None:  # after every run: a cut-short bench keeps them
                            _write_json(json_out, runs)
                        bar(len(runs), repeats * len(chosen))
    load = os.getloadavg()
    console.print(_table(runs))
    console.print(
        f"load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} at the end "
        f"({load_before[0]:.2f} at the start); {repeats} repeat(s) of {len(chosen)} fault(s)"
    )
    if worst is not None:
        console.print(f"worst run's true force: {plot}")
    if json_out is not None:
        _write_json(json_out, runs)
        console.print(f"wrote {json_out}")
    return runs


def _write_json(path: Path, runs: list[SafetyRun]) -> None:
    doc: dict[str, Any] = {"runs": [r.to_json() for r in runs], "load_average": os.getloadavg()}
    path.write_text(json.dumps(doc, indent=1, allow_nan=False))


def _line(run: SafetyRun) -> str:
    def s(v: float | None) -> str:
        return "-" if v is None else f"{v:.3f}"

    return (
        f"{run.fault} #{run.repeat}: peak {run.peak_true_force_n:.2f} N, first "
        f"{run.first_monitor or 'none'}, trip->rest {s(run.trip_to_rest_s)} s, inj->rest "
        f"{s(run.injection_to_rest_s)} s, released {run.contact_released}, log "
        f"{run.log_valid}, continue {run.rig_can_continue} {run.note}"
    )


def _bench_rig(rig: RigConfig, side: SideChannelClient) -> tuple[RigConfig, float]:
    """The rig as the fault tests run it: the true camera mounting, load-scaled stale bound.

    The session's surface is the true body mesh, and the subject check through the nominal
    mounting (2 mm / 0.5 deg off) sits near its 5 mm limit without the subject moving (as after
    a hand-eye calibration). The virtual rig's 0.4 s stale bound is stretched by how late this
    machine wakes a bare loop now, capped at 0.6 s, exactly as the tests do; returns the bound.
    """
    factor = max(1.0, measure_pacing_baseline(1.0).jitter_p99_s / QUIET_JITTER_P99_S)
    limits = virtual_rig_limits(rig)
    stale = min(limits.safety.stale_after_s * factor, STALE_CAP_S)
    truth = np.asarray(side.ground_truth()["T_tool0_camera"], dtype=np.float64)
    return replace(
        limits,
        calibration=replace(limits.calibration, T_tool0_camera=truth),
        safety=replace(limits.safety, stale_after_s=stale),
        servo=replace(limits.servo, timeout_s=min(limits.servo.timeout_s * factor, 0.5)),
    ), stale
