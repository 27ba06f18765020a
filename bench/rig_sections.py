"""The rig benchmark's sections and the ``rtde`` one (``auscult bench rig``, :mod:`bench.rig`).

A section is a :class:`BenchSection`: a measure taking the :class:`RigTarget` and a duration,
and the :class:`Row` s it prints. ``rtde`` (here): RTDE receive updates per second (target
>= 495) and the p99 of their inter-arrival time at the client (target <= 3 ms), one command
round trip (``isSteady``: a full control-script register handshake), and the simulator's CPU
share while it streams. :mod:`bench.rig_devices` adds ``endeffector`` (F/T, servo), ``camera``
and ``world``.

The client polls with a 0.2 ms sleep: on a 2-core machine a tight polling loop starves a Python
simulator (271-423 updates/s measured), which would measure the benchmark, not the link.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from bench.endeffector import ProcessCpu
from rig.pacing import measure_pacing_baseline
from rig.ur.connection import load_sdk

if TYPE_CHECKING:
    from collections.abc import Callable

TARGET_RTDE_UPDATES_PER_S: Final = 495.0
TARGET_RTDE_P99_S: Final = 0.003
_POLL_SLEEP_S: Final = 0.0002
_ROUND_TRIPS: Final = 200


@dataclass(frozen=True, kw_only=True)
class RigTarget:
    """What a section measures: device addresses and, for a simulator we started, its pid."""

    ur_host: str
    simulator_pid: int | None = None
    endpoints: dict[str, Any] = field(default_factory=dict)
    simulator_state: Callable[[], dict[str, Any]] | None = None
    """The UR simulator's side-channel ``state`` (tick counters), when we started it."""


@dataclass(frozen=True, kw_only=True)
class Row:
    """One printed line: a figure's median, its target, and whether it is met."""

    name: str
    value: str
    target: str = ""
    ok: bool | None = None


@dataclass(frozen=True, kw_only=True)
class BenchSection:
    """A group of figures: ``measure`` runs once per run, ``rows`` formats the medians."""

    name: str
    measure: Callable[[RigTarget, float], dict[str, float]]
    rows: Callable[[dict[str, float]], list[Row]]


def measure_rtde(target: RigTarget, duration_s: float) -> dict[str, float]:
    """Receive for ``duration_s`` and time command round trips, through ur_rtde."""
    baseline = measure_pacing_baseline(min(2.0, duration_s))
    sdk = load_sdk()
    receive = sdk["rtde_receive"].RTDEReceiveInterface(target.ur_host)
    control = sdk["rtde_control"].RTDEControlInterface(target.ur_host)
    try:
        time.sleep(0.5)  # let the handshake's start-up transients pass
        cpu = ProcessCpu(target.simulator_pid) if target.simulator_pid else None
        sim_before = target.simulator_state() if target.simulator_state else None
        arrivals: list[float] = []
        stamps: list[float] = []
        last = receive.getTimestamp()
        t0 = time.perf_counter()
        while (now := time.perf_counter()) - t0 < duration_s:
            ts = receive.getTimestamp()
            if ts != last:
                arrivals.append(now)
                stamps.append(ts)
                last = ts
            time.sleep(_POLL_SLEEP_S)
        elapsed = time.perf_counter() - t0
        share = cpu.share() if cpu is not None else float("nan")
        skipped = float("nan")
        if sim_before is not None and target.simulator_state is not None:
            sim_after = target.simulator_state()
            ran = sim_after["ticks"] - sim_before["ticks"]
            missed = sim_after["missed_cycles"] - sim_before["missed_cycles"]
            skipped = missed / max(1, ran + missed)
        trips = []
        for _ in range(_ROUND_TRIPS):
            start = time.perf_counter()
            control.isSteady()
            trips.append(time.perf_counter() - start)
            time.sleep(0.001)
    finally:
        control.stopScript()
        control.disconnect()
        receive.disconnect()
    gaps = np.diff(arrivals) if len(arrivals) > 1 else np.zeros(1)
    cycles = np.round(np.diff(stamps) / 0.002) if len(stamps) > 1 else np.ones(1)
    return {
        "updates_per_s": len(arrivals) / elapsed,
        "interarrival_median_s": float(np.median(gaps)),
        "interarrival_p99_s": float(np.percentile(gaps, 99)),
        "interarrival_max_s": float(gaps.max()),
        "missed_packages": float(np.sum(cycles - 1)),
        "round_trip_median_s": statistics.median(trips),
        "round_trip_p99_s": float(np.percentile(trips, 99)),
        "simulator_cpu_share": share,
        "simulator_skipped_fraction": skipped,
        "baseline_rate_hz": baseline.rate_hz,
        "baseline_period_p99_s": baseline.period_p99_s,
    }


def rtde_rows(m: dict[str, float]) -> list[Row]:
    """Rows of the RTDE section."""
    rows = [
        Row(
            name="RTDE receive updates/s",
            value=f"{m['updates_per_s']:.1f}",
            target=f">= {TARGET_RTDE_UPDATES_PER_S:g}",
            ok=m["updates_per_s"] >= TARGET_RTDE_UPDATES_PER_S,
        ),
        Row(name="RTDE inter-arrival median", value=f"{1e3 * m['interarrival_median_s']:.2f} ms"),
        Row(
            name="RTDE inter-arrival p99",
            value=f"{1e3 * m['interarrival_p99_s']:.2f} ms",
            target=f"<= {1e3 * TARGET_RTDE_P99_S:g} ms",
            ok=m["interarrival_p99_s"] <= TARGET_RTDE_P99_S,
        ),
        Row(name="RTDE inter-arrival max", value=f"{1e3 * m['interarrival_max_s']:.2f} ms"),
        Row(name="RTDE packages not seen", value=f"{m['missed_packages']:.0f}"),
        Row(name="command round trip median", value=f"{1e3 * m['round_trip_median_s']:.2f} ms"),
        Row(name="command round trip p99", value=f"{1e3 * m['round_trip_p99_s']:.2f} ms"),
    ]
    share = m["simulator_cpu_share"]
    if not np.isnan(share):
        rows.append(Row(name="UR simulator CPU", value=f"{100 * share:.0f} % of a core"))
    skipped = m.get("simulator_skipped_fraction", float("nan"))
    if not np.isnan(skipped):
        rows.append(
            Row(name="UR simulator cycles skipped (woke late)", value=f"{100 * skipped:.1f} %")
        )
    if "baseline_rate_hz" in m:
        rows.append(
            Row(
                name="machine baseline: bare 500 Hz loop",
                value=(
                    f"{m['baseline_rate_hz']:.1f} Hz, p99 period "
                    f"{1e3 * m['baseline_period_p99_s']:.2f} ms"
                ),
            )
        )
    return rows


SECTIONS: list[BenchSection] = [BenchSection(name="rtde", measure=measure_rtde, rows=rtde_rows)]
"""The sections that need only an RTDE endpoint (also a real robot's, with ``--ur-host``)."""
