"""``auscult bench endeffector``: F/T stream rate and loss, servo read round trip, simulator CPU.

Starts the end-effector devices in their own process (``python -m simulator.endeffector``, as
``auscult sim up`` will run them), then measures through our real drivers only:

- Net F/T at 1 kHz: records per second and the fraction lost (``rdt_sequence`` gaps), target
  >= 990 records/s with < 0.1 % loss (issue 4);
- MightyZap: round trip of a present-position read (8 + 9 bytes at 57600 baud: 2.95 ms on the
  wire), median and p99, target <= 5 ms;
- the simulator process's CPU share while serving all of this.

Each run is measured separately and the medians of the runs are printed. The measurement
functions are public so that ``auscult bench rig`` can run them against a full virtual rig (or
the real one) beside the RTDE figures: ``measure_section(endpoints, duration_s, simulator_pid=)``
returns one run's figures as a flat dict and ``section_rows(medians)`` formats them; the parts
are ``measure_netft``, ``measure_servo_round_trip`` and ``ProcessCpu``.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
from rich.table import Table

from formats.console import console
from formats.errors import AuscultError
from rig.mightyzap.config import MightyZapConfig
from rig.mightyzap.driver import MightyZap
from rig.netft.config import NetFTConfig
from rig.netft.driver import NetFTDriver

if TYPE_CHECKING:
    from collections.abc import Mapping

TARGET_NETFT_RECORDS_PER_S: Final = 990.0
TARGET_NETFT_LOSS: Final = 0.001
TARGET_SERVO_ROUND_TRIP_S: Final = 0.005
_READY_TIMEOUT_S: Final = 30.0


@dataclass(frozen=True, kw_only=True)
class NetFTFigures:
    """One F/T measurement window."""

    records_per_s: float
    loss_fraction: float
    received: int
    lost: int
    interarrival_p99_s: float
    ft_stalled: int


@dataclass(frozen=True, kw_only=True)
class ServoFigures:
    """Round trips of present-position reads."""

    median_s: float
    p99_s: float
    reads: int


def measure_netft(config: NetFTConfig, duration_s: float, warmup_s: float = 0.5) -> NetFTFigures:
    """Stream from the sensor at ``config`` for ``duration_s`` and count what arrives."""
    with NetFTDriver(config) as ft:
        ft.wait_for_sample(2.0, after_seq=ft.start_streaming())
        time.sleep(warmup_s)
        # Restart: counters from zero, after the warm-up.
        ft.wait_for_sample(2.0, after_seq=ft.start_streaming())
        t0 = time.monotonic()
        stamps: list[int] = []
        while time.monotonic() - t0 < duration_s:
            time.sleep(0.05)
            stamps.extend(s.receive_ns for s in ft.drain())
        elapsed = time.monotonic() - t0
        health = ft.health()
        ft.stop_streaming()
    gaps = np.diff(np.asarray(stamps, dtype=np.float64)) / 1e9 if len(stamps) > 1 else np.zeros(1)
    return NetFTFigures(
        records_per_s=health.received / elapsed,
        loss_fraction=health.loss_fraction,
        received=health.received,
        lost=health.lost,
        interarrival_p99_s=float(np.percentile(gaps, 99)),
        ft_stalled=health.ft_stalled,
    )


def measure_servo_round_trip(config: MightyZapConfig, reads: int) -> ServoFigures:
    """Time ``reads`` present-position reads (one request, one 9-byte reply each)."""
    with MightyZap(config) as servo:
        servo.present_raw()
        times = []
        for _ in range(reads):
            t0 = time.perf_counter()
            servo.present_raw()
            times.append(time.perf_counter() - t0)
    return ServoFigures(
        median_s=statistics.median(times), p99_s=float(np.percentile(times, 99)), reads=reads
    )


def measure_section(
    endpoints: Mapping[str, Any],
    duration_s: float,
    *,
    simulator_pid: int | None = None,
    reads: int = 300,
) -> dict[str, float]:
    """One run of F/T and servo figures, as a flat dict (for ``auscult bench rig`` sections).

    ``endpoints`` holds the ready file's ``netft`` and ``servo`` entries; :func:`section_rows`
    formats the medians of several runs.
    """
    netft = endpoints["netft"]
    ft_config = NetFTConfig(
        host=str(netft["host"]),
        rdt_port=int(netft.get("rdt_port", 49152)),
        http_port=int(netft.get("http_port", 80)),
    )
    servo_config = MightyZapConfig(
        port=str(endpoints["servo"]["port"]), servo_id=int(endpoints["servo"].get("servo_id", 0))
    )
    cpu = ProcessCpu(simulator_pid) if simulator_pid else None
    ft = measure_netft(ft_config, duration_s)
    servo = measure_servo_round_trip(servo_config, reads)
    return {
        "netft_records_per_s": ft.records_per_s,
        "netft_loss_fraction": ft.loss_fraction,
        "netft_interarrival_p99_s": ft.interarrival_p99_s,
        "servo_round_trip_median_s": servo.median_s,
        "servo_round_trip_p99_s": servo.p99_s,
        "simulator_cpu_share": cpu.share() if cpu is not None else math.nan,
    }


def section_rows(m: Mapping[str, float]) -> list[tuple[str, str, str, bool | None]]:
    """(figure, value, target, met) for medians of :func:`measure_section` results."""
    rate, loss = m["netft_records_per_s"], m["netft_loss_fraction"]
    rt_median, rt_p99 = m["servo_round_trip_median_s"], m["servo_round_trip_p99_s"]
    limit = f"<= {1e3 * TARGET_SERVO_ROUND_TRIP_S:g} ms"
    rows: list[tuple[str, str, str, bool | None]] = [
        (
            "F/T records/s",
            f"{rate:.1f}",
            f">= {TARGET_NETFT_RECORDS_PER_S:g} (at 1 kHz)",
            rate >= TARGET_NETFT_RECORDS_PER_S,
        ),
        (
            "F/T loss",
            f"{100 * loss:.3f} %",
            f"< {100 * TARGET_NETFT_LOSS:g} %",
            loss < TARGET_NETFT_LOSS,
        ),
        ("F/T inter-arrival p99", f"{1e3 * m['netft_interarrival_p99_s']:.2f} ms", "", None),
        (
            "servo read round trip",
            f"{1e3 * rt_median:.2f} ms",
            limit,
            rt_median <= TARGET_SERVO_ROUND_TRIP_S,
        ),
        (
            "servo read round trip p99",
            f"{1e3 * rt_p99:.2f} ms",
            limit,
            rt_p99 <= TARGET_SERVO_ROUND_TRIP_S,
        ),
    ]
    share = m["simulator_cpu_share"]
    if not math.isnan(share):
        cores = os.cpu_count() or 1
        rows.append(
            (
                "end-effector simulator CPU",
                f"{100 * share:.0f} % of a core ({100 * share / cores:.0f} % of {cores})",
                "",
                None,
            )
        )
    return rows


class ProcessCpu:
    """CPU time of another process from ``/proc`` (Linux): share of one core over a window."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self._tick = os.sysconf("SC_CLK_TCK")
        self._start = self._sample()

    def _sample(self) -> tuple[float, float]:
        try:
            fields = Path(f"/proc/{self.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError as err:
            raise AuscultError(f"cannot read the CPU time of process {self.pid}: {err}") from err
        # Fields after the command name: state is [0], utime [11], stime [12] (in clock ticks).
        cpu = (int(fields[11]) + int(fields[12])) / self._tick
        return cpu, time.monotonic()

    def restart(self) -> None:
        """Start a new window."""
        self._start = self._sample()

    def share(self) -> float:
        """CPU seconds per wall second since the window started (1.0 = one core busy)."""
        cpu, now = self._sample()
        return (cpu - self._start[0]) / max(now - self._start[1], 1e-9)


def _start_simulator(host: str, netft_rate: float, ready: Path) -> subprocess.Popen[bytes]:
    command = [
        sys.executable,
        "-m",
        "simulator.endeffector",
        "--host",
        host,
        "--netft-rate",
        str(netft_rate),
        "--ready-file",
        str(ready),
    ]
    # Our own interpreter and module, arguments from typed options: no untrusted input.
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)  # noqa: S603
    deadline = time.monotonic() + _READY_TIMEOUT_S
    while not ready.exists():
        if process.poll() is not None:
            _, err = process.communicate()
            raise AuscultError(
                f"the end-effector simulator exited with {process.returncode}: "
                f"{err.decode(errors='replace').strip()[-500:]}"
            )
        if time.monotonic() > deadline:
            process.kill()
            raise AuscultError(f"the end-effector simulator was not ready in {_READY_TIMEOUT_S} s")
        time.sleep(0.05)
    return process


def run_endeffector(
    *,
    runs: int,
    duration: float,
    reads: int,
    host: str,
    netft_rate: float,
) -> None:
    """What ``auscult bench endeffector`` runs (its options and their help: :mod:`bench.cli`)."""
    if runs < 1 or duration <= 0 or reads < 10:
        raise AuscultError(
            f"need --runs >= 1, --duration > 0, --reads >= 10; got {runs}, {duration}, {reads}"
        )
    ready = Path(tempfile.mkdtemp(prefix="auscult-bench-ee-")) / "ready.json"
    process = _start_simulator(host, netft_rate, ready)
    results: list[dict[str, float]] = []
    try:
        endpoints = json.loads(ready.read_text())
        for run in range(runs):
            results.append(
                measure_section(endpoints, duration, simulator_pid=process.pid, reads=reads)
            )
            summary = ", ".join(
                f"{name} {value}" for name, value, _, _ in section_rows(results[-1])
            )
            console.print(f"run {run + 1}/{runs}: {summary}")
    finally:
        process.terminate()
        process.wait(timeout=10)
    medians = {key: statistics.median(r[key] for r in results) for key in results[0]}
    table = Table(title=f"end-effector devices, F/T at {netft_rate:g} Hz (medians of {runs} runs)")
    for column in ("figure", "median", "target", ""):
        table.add_column(column)
    for name, value, target, ok in section_rows(medians):
        verdict = "" if ok is None else ("[green]ok[/]" if ok else "[red]miss[/]")
        table.add_row(name, value, target, verdict)
    console.print(table)
