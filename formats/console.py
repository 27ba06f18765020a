"""The rich consoles and progress bars of the command line and the benchmarks.

Libraries never print; they accept a progress callback. The CLI (and ``bench``, which prints its
measured figures) turns that callback into a bar. Here, below every package, so both can share it.
"""

from __future__ import annotations

from contextlib import ExitStack, contextmanager
from typing import TYPE_CHECKING

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

if TYPE_CHECKING:
    from collections.abc import Iterator

    from formats.progress import ProgressCallback

console = Console()
err_console = Console(stderr=True)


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


@contextmanager
def lazy_progress_bar(description: str) -> Iterator[ProgressCallback]:
    """A progress bar that appears on the first update, so early errors print alone."""
    with ExitStack() as stack:
        bar: list[ProgressCallback] = []

        def update(done: int, total: int) -> None:
            if not bar:
                bar.append(stack.enter_context(progress_bar(description)))
            bar[0](done, total)

        yield update
