"""The stethoscope as the rest of the rig sees it: a stream of timestamped, indexed chunks.

Usage::

    with Stethoscope(StethoscopeConfig(backend="virtual", port=49170)) as steth:
        clip = steth.record(5.0)            # the authors' 5 s per site
        print(clip.missing_samples, estimate_snr_db(clip.samples, clip.sample_rate_hz))

Chunk indices are rebased so the stream starts at 0 when :meth:`Stethoscope.connect` is called;
a jump between chunks is audio lost on the way (``health().dropped_samples``), never hidden.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

from rig.description import describe_stethoscope
from rig.device import DeviceLifecycle
from rig.errors import DeviceError, DeviceTimeoutError
from rig.stethoscope.chunks import AudioChunk, AudioClip, assemble
from rig.stethoscope.sources import AudioSource, SimAudioSource, SoundDeviceSource

if TYPE_CHECKING:
    from collections.abc import Callable

    from formats.metadata import DeviceInfo
    from rig.stethoscope.config import StethoscopeConfig

BACKENDS: Final[dict[str, Callable[[StethoscopeConfig], AudioSource]]] = {
    "sounddevice": SoundDeviceSource,
    "virtual": SimAudioSource,
}
"""Every audio backend, by the name ``stethoscope.backend`` uses."""


@dataclass(frozen=True, kw_only=True)
class AudioHealth:
    """Accounting of the stream since :meth:`Stethoscope.connect`."""

    chunks: int
    samples: int
    dropped_samples: int
    """Samples missing between consecutive chunks (index gaps)."""
    queue_dropped: int
    """Chunks pushed out of the bounded queue because no one consumed them."""
    age_s: float | None
    """Time since the last chunk arrived."""


class Stethoscope(DeviceLifecycle):
    """Audio input of the stethoscope. Thread-safe; use as a context manager."""

    def __init__(self, config: StethoscopeConfig, *, source: AudioSource | None = None) -> None:
        self.config = config
        self._source = source if source is not None else BACKENDS[config.backend](config)
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        self._queue: deque[AudioChunk] = deque(maxlen=config.queue_chunks)
        self._running = False
        self._reset()

    def _reset(self) -> None:
        self._base: int | None = None
        self._next_index: int | None = None
        self._chunks = 0
        self._samples = 0
        self._dropped = 0
        self._queue_dropped = 0
        self._last_arrival: int | None = None
        self._queue.clear()

    def connect(self) -> None:
        """Open the audio input and start acquiring (an input has no idle connected state)."""
        with self._lock:
            self._reset()
        self._source.start(self._on_chunk)
        self._running = True

    def close(self) -> None:
        """Stop acquiring and release the input."""
        self._source.stop()
        self._running = False

    def describe(self) -> DeviceInfo:
        """The stethoscope's rig-record entry."""
        return describe_stethoscope(self.config)

    def _on_chunk(self, chunk: AudioChunk) -> None:
        with self._arrived:
            if self._base is None:
                self._base = chunk.first_sample_index
            index = chunk.first_sample_index - self._base
            if self._next_index is not None and index > self._next_index:
                self._dropped += index - self._next_index
            self._next_index = index + chunk.samples.size
            if len(self._queue) == self._queue.maxlen:
                self._queue_dropped += 1
            self._queue.append(chunk._replace(first_sample_index=index))
            self._chunks += 1
            self._samples += chunk.samples.size
            self._last_arrival = time.monotonic_ns()
            self._arrived.notify_all()

    def read(self, timeout_s: float | None = None) -> AudioChunk:
        """The oldest queued chunk, waiting up to ``timeout_s`` (default ``config.timeout_s``)."""
        limit = self.config.timeout_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + limit
        with self._arrived:
            while not self._queue:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise DeviceTimeoutError(
                        f"no stethoscope audio within {limit} s "
                        f"(backend {self.config.backend}); is the input running?"
                    )
                self._arrived.wait(remaining)
            return self._queue.popleft()

    def drain(self) -> list[AudioChunk]:
        """Remove and return every queued chunk, oldest first."""
        with self._lock:
            chunks = list(self._queue)
            self._queue.clear()
            return chunks

    def record(self, duration_s: float) -> AudioClip:
        """Audio from now for ``duration_s`` (queued older chunks are discarded first)."""
        if not self._running:
            raise DeviceError("stethoscope is not connected; call connect() first")
        self.drain()
        wanted = round(duration_s * self.config.sample_rate_hz)
        chunks: list[AudioChunk] = []
        covered = 0
        while covered < wanted:
            chunk = self.read()
            if chunks:
                covered = (
                    chunk.first_sample_index + chunk.samples.size - chunks[0].first_sample_index
                )
            else:
                covered = chunk.samples.size
            chunks.append(chunk)
        return assemble(chunks, max_samples=wanted)

    def health(self) -> AudioHealth:
        """Counters since connect."""
        with self._lock:
            age = (
                None
                if self._last_arrival is None
                else (time.monotonic_ns() - self._last_arrival) / 1e9
            )
            return AudioHealth(
                chunks=self._chunks,
                samples=self._samples,
                dropped_samples=self._dropped,
                queue_dropped=self._queue_dropped,
                age_s=age,
            )
