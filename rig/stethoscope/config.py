"""Configuration of the stethoscope audio input (the ``[stethoscope]`` table of the rig config)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final, Literal

from formats.config import ConfigTable
from rig.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Mapping


_TABLE: Final = ConfigTable("stethoscope")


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
        _TABLE.check_range("port", self.port, 1, 65535)
        _TABLE.check_range("sample_rate_hz", self.sample_rate_hz, 8000, 192_000)
        _TABLE.check_range("chunk_frames", self.chunk_frames, 16, 65536)
        _TABLE.check_range("queue_chunks", self.queue_chunks, 1, 1_000_000)
        _TABLE.check_range("timeout_s", self.timeout_s, 0.01, 60.0)

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> StethoscopeConfig:
        """Build from the ``[stethoscope]`` TOML table; unknown keys are refused by name."""
        return _TABLE.build(cls, table)
