"""Audio backends: where chunks come from (a sound card through PortAudio, or the virtual rig).

Each backend calls ``sink(chunk)`` from its own thread for every block it acquires; the driver
(``rig.stethoscope.driver``) queues them. Backends are chosen by an explicit map in the driver.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from rig.errors import DeviceConnectionError, DeviceError, MissingSdkError
from rig.stethoscope.chunks import AudioChunk
from rig.stethoscope.protocol import HEADER, AudioProtocolError, decode_header, decode_samples

if TYPE_CHECKING:
    from collections.abc import Callable

    from rig.stethoscope.config import StethoscopeConfig

logger = logging.getLogger(__name__)


class AudioSource(Protocol):
    """A backend: ``start`` begins delivering chunks to ``sink``; ``stop`` ends it."""

    def start(self, sink: Callable[[AudioChunk], None]) -> None:
        """Open the input and deliver every chunk to ``sink`` (from a backend thread)."""
        ...

    def stop(self) -> None:
        """Close the input."""
        ...


class SoundDeviceSource:
    """A real audio input through ``sounddevice`` (PortAudio), imported only when started."""

    def __init__(self, config: StethoscopeConfig) -> None:
        self.config = config
        self._stream: Any = None
        self._index = 0
        self.overflows = 0
        """PortAudio input overflows: audio lost in the driver, of unknown length."""

    def start(self, sink: Callable[[AudioChunk], None]) -> None:
        """Open the input stream (16-bit mono at the configured rate)."""
        try:
            import sounddevice  # noqa: PLC0415 (optional SDK)
        except ImportError as err:
            raise MissingSdkError(
                "sounddevice is not installed: pip install 'auscult[audio]'"
            ) from err
        except OSError as err:  # the package is there but PortAudio is not
            raise MissingSdkError(
                f"PortAudio is missing ({err}): install it (Debian: apt-get install "
                "libportaudio2), or use stethoscope.backend = 'virtual' with the virtual rig"
            ) from err
        cfg = self.config
        device: int | str | None = None
        if cfg.device:
            device = int(cfg.device) if cfg.device.isdigit() else cfg.device
        rate = cfg.sample_rate_hz
        self._index = 0

        def callback(indata: Any, frames: int, time_info: Any, status: Any) -> None:
            now = time.monotonic_ns()
            if status.input_overflow:
                self.overflows += 1
            latency_s = max(0.0, float(time_info.currentTime - time_info.inputBufferAdcTime))
            if latency_s > 1.0:  # a host API without timing information
                latency_s = frames / rate
            samples = np.array(indata[:, 0], dtype=np.int16)
            sink(AudioChunk(now - round(latency_s * 1e9), self._index, rate, samples))
            self._index += frames

        try:
            self._stream = sounddevice.InputStream(
                samplerate=rate,
                channels=1,
                dtype="int16",
                blocksize=cfg.chunk_frames,
                device=device,
                callback=callback,
            )
            self._stream.start()
        except Exception as err:
            raise DeviceConnectionError(
                f"cannot open audio input {cfg.device or '(default)'} at {rate} Hz mono: {err}; "
                "check stethoscope.device (python -m sounddevice lists the devices)"
            ) from err

    def stop(self) -> None:
        """Stop and close the stream."""
        if self._stream is not None:
            self._stream.stop()
            self._stream.close()
        self._stream = None


class SimAudioSource:
    """Receives AUD1 frames from the virtual rig's stethoscope server."""

    def __init__(self, config: StethoscopeConfig) -> None:
        self.config = config
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self.error: DeviceError | None = None
        """Why the receive thread ended, if it ended on its own."""

    def start(self, sink: Callable[[AudioChunk], None]) -> None:
        """Connect and start the receive thread."""
        cfg = self.config
        try:
            sock = socket.create_connection((cfg.host, cfg.port), timeout=cfg.timeout_s)
        except OSError as err:
            raise DeviceConnectionError(
                f"cannot connect to the virtual stethoscope at {cfg.host}:{cfg.port}: {err}; "
                "is the simulator running (auscult sim up) and stethoscope.port right?"
            ) from err
        sock.settimeout(0.1)
        self._sock = sock
        self._stopping.clear()
        self._thread = threading.Thread(
            target=self._receive, args=(sock, sink), name="stethoscope-rx", daemon=True
        )
        self._thread.start()

    def stop(self) -> None:
        """Close the connection and join the thread."""
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._sock is not None:
            self._sock.close()
        self._sock = None
        self._thread = None

    def _read_exactly(self, sock: socket.socket, size: int) -> bytes | None:
        data = bytearray()
        while len(data) < size:
            if self._stopping.is_set():
                return None
            try:
                chunk = sock.recv(size - len(data))
            except TimeoutError:
                continue
            if not chunk:
                raise DeviceConnectionError(
                    f"the virtual stethoscope at {self.config.host}:{self.config.port} closed "
                    "the stream"
                )
            data += chunk
        return bytes(data)

    def _receive(self, sock: socket.socket, sink: Callable[[AudioChunk], None]) -> None:
        try:
            while not self._stopping.is_set():
                head = self._read_exactly(sock, HEADER.size)
                if head is None:
                    return
                header = decode_header(head)
                payload = self._read_exactly(sock, 2 * header.n_samples)
                if payload is None:
                    return
                arrived = time.monotonic_ns()
                samples = decode_samples(header, payload)
                duration_ns = round(1e9 * header.n_samples / header.sample_rate_hz)
                sink(
                    AudioChunk(
                        arrived - duration_ns,
                        header.first_sample_index,
                        header.sample_rate_hz,
                        samples,
                    )
                )
        except (DeviceConnectionError, AudioProtocolError, OSError) as err:
            if not self._stopping.is_set():
                self.error = (
                    err if isinstance(err, DeviceError) else DeviceConnectionError(str(err))
                )
                logger.warning("virtual stethoscope stream ended: %s", err)
