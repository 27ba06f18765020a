"""Shared rich consoles and the progress bar used by long commands.

Libraries never print; they accept a progress callback. The CLI turns that callback into a bar.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

console = Console()
err_console = Console(stderr=True)

ProgressCallback = Callable[[int, int], None]
"""``callback(done, total)``: what long library calls accept to report progress."""


@contextmanager
def progress_bar(description: str, total: int | None = None) -> Iterator[ProgressCallback]:
    """A progress bar on stderr; yields the callback to hand to a library call."""
    progress = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err_console,
        transient=False,
    )
    task = progress.add_task(description, total=total)

    def update(done: int, total_now: int) -> None:
        progress.update(task, completed=done, total=total_now)

    with progress:
        yield update
