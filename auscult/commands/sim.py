"""``auscult sim up``: the virtual rig on loopback, until Ctrl-C.

Thin: parse the options, load ``sim.toml``, hand over to :func:`simulator.up.serve`.
"""

from __future__ import annotations

from pathlib import Path  # noqa: TC003 - typer reads the annotations at run time
from typing import Annotated

import typer

from formats.console import console, err_console


def register(sim: typer.Typer) -> None:
    """Add ``up`` to the ``sim`` group."""
    sim.command("up")(sim_up)


def sim_up(
    host: Annotated[
        str | None,
        typer.Option(
            help="Loopback address to serve on (each instance its own: 127.0.0.1, 127.0.0.2, ...)."
        ),
    ] = None,
    config: Annotated[
        Path | None,
        typer.Option(help="The virtual rig's sim.toml (see examples/sim.toml).", dir_okay=False),
    ] = None,
    ready_file: Annotated[
        Path | None,
        typer.Option(help="Write the endpoints here as JSON once every server accepts."),
    ] = None,
    servo_link: Annotated[
        Path | None,
        typer.Option(help="Also make this symlink to the servo's pseudo-terminal."),
    ] = None,
    exit_with_parent: Annotated[
        bool, typer.Option(help="Stop when the process that started this one ends.")
    ] = False,
) -> None:
    """Start the virtual rig: UR controller, F/T, servo, DAQ, stethoscope, L515, side channel.

    It runs until Ctrl-C (or SIGTERM), printing the endpoints as JSON once it is ready.

    Example: auscult sim up --host 127.0.0.2 --ready-file /tmp/rig.json
    """
    from simulator.config import SimConfig
    from simulator.up import serve

    sim_config = SimConfig.load(config) if config is not None else SimConfig()
    if host is not None:
        sim_config = sim_config.with_host(host)
    err_console.print(
        f"starting the virtual rig on {sim_config.host} (body, camera, servers)...",
        highlight=False,
    )
    serve(
        sim_config,
        ready_file=ready_file,
        config_path=config,
        servo_link=servo_link,
        announce=console.print_json,
        exit_with_parent=exit_with_parent,
    )
