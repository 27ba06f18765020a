"""Configuration of the stethoscope audio input (the ``[stethoscope]`` table of the rig config)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Literal

from rig.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Mapping


def _check(name: str, value: object, low: float, high: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not low <= value <= high:
        raise ConfigError(f"stethoscope.{name} = {value!r} must be a number in [{low}, {high}]")


@dataclass(frozen=True, kw_only=True)
class StethoscopeConfig:
    """Which audio input, and how audio is chunked (44.1 kHz, 16-bit mono, as the authors)."""

    backend: Literal["sounddevice", "virtual"] = "sounddevice"
    device: str = ""
    """``sounddevice``: input device name (substring) or index; empty for the default input."""
    host: str = "127.0.0.1"
    """``virtual``: where the simulator's audio server listens."""
    port: int = 49170
    sample_rate_hz: int = 44100
    chunk_frames: int = 1024
    """Samples per chunk (23 ms at 44.1 kHz)."""
    queue_chunks: int = 2048
    """Chunks kept for a consumer (47 s); older ones are dropped and counted beyond."""
    timeout_s: float = 1.0

    def __post_init__(self) -> None:
        if self.backend not in ("sounddevice", "virtual"):
            raise ConfigError(
                f"stethoscope.backend = {self.backend!r} must be 'sounddevice' or 'virtual'"
            )
        _check("port", self.port, 1, 65535)
        _check("sample_rate_hz", self.sample_rate_hz, 8000, 192_000)
        _check("chunk_frames", self.chunk_frames, 16, 65536)
        _check("queue_chunks", self.queue_chunks, 1, 1_000_000)
        _check("timeout_s", self.timeout_s, 0.01, 60.0)

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> StethoscopeConfig:
        """Build from the ``[stethoscope]`` TOML table; unknown keys are refused by name."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(table) - known)
        if unknown:
            raise ConfigError(f"unknown stethoscope config keys {unknown}; known: {sorted(known)}")
        return cls(**dict(table))
