"""How long a monitor's condition has held: a monitor trips only on a lasting one."""

from __future__ import annotations


class Held:
    """How long a condition has held without a break (reset when it stops holding)."""

    def __init__(self, hold_s: float) -> None:
        self.hold_s = hold_s
        self._since_ns: int | None = None

    def update(self, holds: bool, now_ns: int) -> bool:
        """Whether the condition has now held at every update for at least ``hold_s``."""
        if not holds:
            self._since_ns = None
            return False
        if self._since_ns is None:
            self._since_ns = now_ns
        return (now_ns - self._since_ns) / 1e9 >= self.hold_s

    def reset(self) -> None:
        """Forget the condition (it cannot be judged now)."""
        self._since_ns = None
