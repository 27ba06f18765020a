"""The ``auscult`` typer app: one entry point composing every command group.

Only ``AuscultError`` (and its subclasses) is caught here and printed as one ``error:`` line with
a non-zero exit; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import logging
import sys

import typer

from formats.console import err_console
from formats.errors import AuscultError
from formats.version import software_version

app = typer.Typer(
    name="auscult",
    help=(
        "Robotic auscultation toolchain: record a session on the rig, process it offline, "
        "let a clinician approve the sites, replay them with the spring-force loop.\n\n"
        "Example: auscult demo --out demo-output"
    ),
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"auscult {software_version()}")
        raise typer.Exit


@app.callback()
def _root(
    verbose: int = typer.Option(
        0, "--verbose", "-v", count=True, help="More log output (-v info, -vv debug)."
    ),
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    del version
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")


sim_app = typer.Typer(
    help="The virtual rig: start it, generate sample sessions.", no_args_is_help=True
)
bench_app = typer.Typer(
    help="Benchmarks that print measured figures (medians, and ratios to baselines).",
    no_args_is_help=True,
)
calibrate_app = typer.Typer(help="Calibrations of the rig (hand-eye, ...).", no_args_is_help=True)
app.add_typer(sim_app, name="sim")
app.add_typer(bench_app, name="bench")
app.add_typer(calibrate_app, name="calibrate")


def _register_commands() -> None:
    """Add every command. Explicit, so the whole command set is visible in one place.

    Each ``auscult.commands`` module (and :mod:`bench.cli`) exposes ``register(...)`` taking the
    typer app(s) it adds to. They import only typer and light modules at the top: ``auscult
    --help`` and every ``--help`` must not pay for Open3D, OpenCV or the web app.
    """
    from auscult.commands import (  # noqa: PLC0415
        approve,
        calibrate,
        demo,
        evaluate,
        files,
        process,
        record,
        replay,
        review,
        sim,
        sim_session,
    )
    from bench import cli as bench_cli  # noqa: PLC0415

    demo.register(app)
    files.register(app)
    record.register(app)
    approve.register(app)
    replay.register(app)
    review.register(app)
    bench_cli.register(bench_app)
    process.register(app)
    evaluate.register(app)
    calibrate.register(calibrate_app)
    sim.register(sim_app)
    sim_session.register(sim_app, bench_app)


_register_commands()


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except AuscultError as err:
        err_console.print(f"[bold red]error:[/] {err}", highlight=False, soft_wrap=True)
        sys.exit(1)
