"""The progress callback that long library calls accept.

``callback(done, total)`` is called as work completes; libraries only report, the CLI draws the
bar (:mod:`formats.console`). Here, without rich, so every package can name the type.
"""

from collections.abc import Callable
from typing import TypeAlias

ProgressCallback: TypeAlias = Callable[[int, int], None]
"""``callback(done, total)``."""


def no_progress(done: int, total: int) -> None:
    """A callback that ignores progress (the default)."""
    del done, total
