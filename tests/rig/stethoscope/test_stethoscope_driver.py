"""Stethoscope driver: AUD1 codec, clip assembly, gap accounting, config, missing PortAudio."""

import ctypes.util
import sys
import threading
import tomllib
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rig.errors import ConfigError, DeviceTimeoutError, MissingSdkError
from rig.stethoscope.chunks import AudioChunk, assemble
from rig.stethoscope.config import StethoscopeConfig
from rig.stethoscope.driver import BACKENDS, Stethoscope
from rig.stethoscope.protocol import (
    HEADER,
    AudioProtocolError,
    decode_header,
    decode_samples,
    encode_frame,
)
from rig.stethoscope.sources import SimAudioSource, SoundDeviceSource

RATE = 44100


@given(
    index=st.integers(0, 2**64 - 1),
    samples=arrays(np.int16, st.integers(0, 2048)),
)
def test_frame_round_trip(index: int, samples: np.ndarray) -> None:
    frame = encode_frame(index, RATE, samples)
    header = decode_header(frame[: HEADER.size])
    assert header == (index, RATE, samples.size)
    np.testing.assert_array_equal(decode_samples(header, frame[HEADER.size :]), samples)


def test_samples_are_little_endian_pcm() -> None:
    frame = encode_frame(0, RATE, np.array([1, -2], dtype=np.int16))
    assert frame[HEADER.size :] == b"\x01\x00\xfe\xff"


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"XXXX" + bytes(16), "magic"),
        (encode_frame(0, RATE, np.zeros(1, np.int16))[:19], "20 bytes"),
        (HEADER.pack(b"AUD1", 0, 10, 4), "implausible rate"),
        (HEADER.pack(b"AUD1", 0, RATE, 1 << 21), "more than"),
    ],
)
def test_malformed_headers(data: bytes, message: str) -> None:
    with pytest.raises(AudioProtocolError, match=message):
        decode_header(data)


def test_truncated_payload() -> None:
    header = decode_header(HEADER.pack(b"AUD1", 0, RATE, 4))
    with pytest.raises(AudioProtocolError, match="payload"):
        decode_samples(header, bytes(7))


def chunk(index: int, n: int, value: int = 1) -> AudioChunk:
    return AudioChunk(index * 1000, index, RATE, np.full(n, value, dtype=np.int16))


def test_assemble_stops_at_max_samples_counting_only_gaps_inside() -> None:
    chunks = [chunk(0, 4), chunk(6, 4), chunk(20, 4)]
    clip = assemble(chunks, max_samples=8)
    np.testing.assert_array_equal(clip.samples, [1, 1, 1, 1, 0, 0, 1, 1])
    assert clip.missing_samples == 2
    assert assemble(chunks, max_samples=5).missing_samples == 1


def test_assemble_zero_fills_gaps() -> None:
    clip = assemble([chunk(0, 4), chunk(4, 4, 2), chunk(10, 2, 3)])
    np.testing.assert_array_equal(clip.samples, [1, 1, 1, 1, 2, 2, 2, 2, 0, 0, 3, 3])
    assert clip.missing_samples == 2
    assert clip.duration_s == pytest.approx(12 / RATE)
    with pytest.raises(ValueError, match="overlaps"):
        assemble([chunk(0, 4), chunk(2, 4)])


class ScriptedSource:
    """Delivers chunks on demand from the test thread (the driver's sink is thread-safe)."""

    def __init__(self) -> None:
        self.sink: Callable[[AudioChunk], None] | None = None

    def start(self, sink: Callable[[AudioChunk], None]) -> None:
        self.sink = sink

    def stop(self) -> None:
        self.sink = None

    def emit(self, index: int, n: int = 100) -> None:
        assert self.sink is not None
        self.sink(chunk(index, n))


def test_indices_are_rebased_and_gaps_counted() -> None:
    source = ScriptedSource()
    with Stethoscope(StethoscopeConfig(), source=source) as steth:
        source.emit(5000)
        source.emit(5100)
        source.emit(5300)  # 100 samples lost
        chunks = steth.drain()
        health = steth.health()
    assert [c.first_sample_index for c in chunks] == [0, 100, 300]
    assert health.dropped_samples == 100
    assert health.samples == 300
    assert health.chunks == 3


def test_full_queue_drops_the_oldest() -> None:
    source = ScriptedSource()
    with Stethoscope(StethoscopeConfig(queue_chunks=2), source=source) as steth:
        for i in range(4):
            source.emit(100 * i)
        assert steth.health().queue_dropped == 2
        assert [c.first_sample_index for c in steth.drain()] == [200, 300]


def test_record_collects_exactly_the_duration_with_gaps_zero_filled() -> None:
    source = ScriptedSource()
    steth = Stethoscope(StethoscopeConfig(), source=source)
    steth.connect()
    drained = threading.Event()
    drain = steth.drain

    def drain_then_signal() -> list[Any]:
        chunks = drain()
        drained.set()
        return chunks

    steth.drain = drain_then_signal  # type: ignore[method-assign]

    def feed() -> None:
        assert drained.wait(5.0)  # record() drops what came before it; feed after that
        for i in range(6):
            source.emit(1000 + 100 * i + (100 if i >= 2 else 0))  # 100 lost before the 3rd

    thread = threading.Thread(target=feed)
    thread.start()
    clip = steth.record(441 / RATE)
    thread.join()
    steth.close()
    assert clip.samples.size == 441
    assert clip.missing_samples == 100
    np.testing.assert_array_equal(np.flatnonzero(clip.samples == 0), np.arange(200, 300))


def test_read_times_out_clearly() -> None:
    with (
        Stethoscope(StethoscopeConfig(), source=ScriptedSource()) as steth,
        pytest.raises(DeviceTimeoutError, match="no stethoscope audio"),
    ):
        steth.read(timeout_s=0.02)


def test_config_from_toml() -> None:
    table = tomllib.loads('[stethoscope]\nbackend = "virtual"\nport = 5100\n')["stethoscope"]
    cfg = StethoscopeConfig.from_toml(table)
    assert (cfg.backend, cfg.port, cfg.sample_rate_hz) == ("virtual", 5100, 44100)
    with pytest.raises(ConfigError, match="backend"):
        StethoscopeConfig(backend="alsa")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="'sim' must be 'sounddevice' or 'virtual'"):
        StethoscopeConfig.from_toml({"backend": "sim"})  # the simulator's backend has one name
    with pytest.raises(
        ConfigError,
        match=r"\[stethoscope\] has unknown key\(s\) \['rate'\]; allowed: \[.*'sample_rate_hz'",
    ):
        StethoscopeConfig.from_toml({"rate": 8000})


def test_backends_are_an_explicit_map() -> None:
    assert {"sounddevice": SoundDeviceSource, "virtual": SimAudioSource} == BACKENDS


@pytest.mark.skipif(
    ctypes.util.find_library("portaudio") is not None, reason="PortAudio is installed here"
)
def test_missing_portaudio_is_named() -> None:
    sys.modules.pop("sounddevice", None)  # a cached failed import would hide the real error
    with pytest.raises(MissingSdkError, match=r"PortAudio.*libportaudio2"):
        SoundDeviceSource(StethoscopeConfig()).start(lambda c: None)
