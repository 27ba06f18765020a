"""``auscult bench rig``: the rig's device links measured through the real client libraries.

Sections (:mod:`bench.rig_sections`, :mod:`bench.rig_devices`), each measured once per run,
medians of the runs printed against the targets of issue 4. Without ``--ur-host`` the command
starts ``auscult sim up`` (the whole virtual rig, its tick thread real-time scheduled when
permitted, as a controller's is) on a free loopback address, or measures the one
``--ready-file`` names; with ``--ur-host`` it measures RTDE at whatever serves there (the real
robot), so only :data:`bench.rig_sections.SECTIONS`. On a virtual machine whose host is busy,
CPU steal time delays even a real-time thread: compare the "inter-arrival max" with the
machine's load.
"""

from __future__ import annotations

import statistics
from pathlib import Path  # noqa: TC003 - typer reads the annotations at run time

from rich.table import Table

from bench.rig_devices import DEVICE_SECTIONS, run_on_virtual_rig
from bench.rig_sections import SECTIONS, BenchSection, RigTarget
from formats.console import console
from formats.errors import AuscultError


def all_sections() -> list[BenchSection]:
    """:data:`SECTIONS` and the virtual rig's device sections (:mod:`bench.rig_devices`)."""
    return [*SECTIONS, *DEVICE_SECTIONS]


def run_rig(
    *,
    runs: int,
    duration: float,
    ur_host: str | None,
    section: list[str] | None,
    sim_rt_priority: int,
    ready_file: Path | None,
) -> None:
    """What ``auscult bench rig`` runs (its options and their help: :mod:`bench.cli`)."""
    if runs < 1 or duration <= 0:
        raise AuscultError(f"need --runs >= 1 and --duration > 0; got {runs}, {duration}")
    sections = all_sections()
    chosen = [s for s in sections if section is None or s.name in section]
    if not chosen:
        known = ", ".join(s.name for s in sections)
        raise AuscultError(f"no section among {section}; known sections: {known}")
    if ur_host is not None:
        if section is None:
            chosen = list(SECTIONS)  # the device sections need a virtual rig's endpoints
        _run(RigTarget(ur_host=ur_host), chosen, runs, duration)
        return

    run_on_virtual_rig(
        lambda target: _run(target, chosen, runs, duration),
        rt_priority=sim_rt_priority,
        ready_file=ready_file,
    )


def _run(target: RigTarget, sections: list[BenchSection], runs: int, duration: float) -> None:
    results: dict[str, list[dict[str, float]]] = {s.name: [] for s in sections}
    for run in range(runs):
        for s in sections:
            figures = s.measure(target, duration)
            results[s.name].append(figures)
            summary = ", ".join(f"{r.name} {r.value}" for r in s.rows(figures)[:3])
            console.print(f"run {run + 1}/{runs} {s.name}: {summary}")
    table = Table(title=f"rig links (medians of {runs} runs of {duration:g} s)")
    for column in ("figure", "median", "target", ""):
        table.add_column(column)
    for s in sections:
        per_run = results[s.name]
        medians = {key: statistics.median(r[key] for r in per_run) for key in per_run[0]}
        for row in s.rows(medians):
            verdict = "" if row.ok is None else ("[green]ok[/]" if row.ok else "[red]miss[/]")
            table.add_row(row.name, row.value, row.target, verdict)
    console.print(table)
