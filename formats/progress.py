"""The progress callback that long processing calls accept.

The same alias as ``formats.console.ProgressCallback``, defined here because ``processing`` may not
import the CLI package: ``callback(done, total)`` is called as work completes; the CLI draws the
bar, libraries only report.
"""

from collections.abc import Callable
from typing import TypeAlias

ProgressCallback: TypeAlias = Callable[[int, int], None]
"""``callback(done, total)``."""


def no_progress(done: int, total: int) -> None:
    """A callback that ignores progress (the default)."""
    del done, total
