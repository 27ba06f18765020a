"""The lifecycle every driver of the rig shares: connect, describe, close.

The recorder opens six drivers at once and the replay five; both must close exactly what they
opened, in any order, when one of them fails, and both write one rig record from what each
device said about itself. That works through one small contract instead of a per-driver
``if isinstance`` ladder:

* ``connect()`` opens the device (socket, serial port, SDK session, audio stream) and reads
  what the driver needs from it; what it returns is driver-specific (the F/T calibration, the
  servo's settings), and callers that only manage the lifecycle ignore it.
* ``describe()`` is the device's entry in the rig record (``formats.metadata.DeviceInfo``),
  built by ``rig.description`` so every device formats its numbers the same way.
* ``close()`` releases it and is safe to call twice or after a failed ``connect()``.

:class:`DeviceLifecycle` writes the context manager once for every driver: entering connects,
leaving closes.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Protocol, Self, runtime_checkable

if TYPE_CHECKING:
    from types import TracebackType

    from formats.metadata import DeviceInfo


@runtime_checkable
class Device(Protocol):
    """What the recorder, the replay and the preflight need from any driver."""

    def connect(self) -> object:
        """Open the device and read what the driver needs from it."""
        ...

    def close(self) -> None:
        """Release the device (safe to call twice)."""
        ...

    def describe(self) -> DeviceInfo:
        """The device's entry in the rig record, as it reported itself; after ``connect()``."""
        ...

    def __enter__(self) -> Self:
        """Connect."""
        ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close."""
        ...


class DeviceLifecycle(ABC):
    """Base of every driver: the :class:`Device` context manager, written once."""

    @abstractmethod
    def connect(self) -> object:
        """Open the device and read what the driver needs from it."""

    @abstractmethod
    def close(self) -> None:
        """Release the device (safe to call twice)."""

    @abstractmethod
    def describe(self) -> DeviceInfo:
        """The device's entry in the rig record; after ``connect()``."""

    def __enter__(self) -> Self:
        """Connect; a failed connect propagates and leaves nothing to close."""
        self.connect()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close, whatever happened inside the block."""
        self.close()
