"""Configuration of the virtual stethoscope (the ``[stethoscope]`` table of the sim config)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Final

from formats.config import ConfigTable
from rig.errors import ConfigError

if TYPE_CHECKING:
    from collections.abc import Mapping


_TABLE: Final = ConfigTable("stethoscope", document="sim")


@dataclass(frozen=True, kw_only=True)
class StethoscopeSimConfig:
    """Heart sounds, how their SNR depends on placement and force, and the stream.

    SNR (in the 25-400 Hz heart band) is ``best_snr_db`` at the best point of the reference
    body (heart-sound gains of 1, :mod:`simulator.stethoscope.listening`) within the good force
    range; where the chest piece is, and the body's chest wall, set the gains by the sound law
    (``docs/anatomy-model.md``). The amplitude falls linearly below ``good_force_n[0]`` down to
    nothing at zero force (a diaphragm barely touching), where muscle and contact rumble rises
    instead (``contact_noise_rms`` at the lightest touch, none from ``good_force_n[0]`` on), and
    decays above ``good_force_n[1]`` with ``overforce_scale_n`` (the diaphragm pressed too hard
    damps the sounds). Breath sounds follow the breathing phase, ``breath_snr_db`` above the
    noise in the heart band at full flow over a lung zone. Without contact only noise is heard.
    """

    host: str = "127.0.0.1"
    port: int = 0
    """0 picks a free port (read it from the server)."""
    sample_rate_hz: int = 44100
    chunk_frames: int = 1024
    heart_rate_bpm: float = 72.0
    best_snr_db: float = 25.0
    good_force_n: tuple[float, float] = (2.0, 8.0)
    overforce_scale_n: float = 6.0
    noise_rms: float = 200.0
    """Broadband room and electronic noise, in int16 counts (about -44 dBFS)."""
    breath_snr_db: float = 10.0
    contact_noise_rms: float = 300.0
    """Muscle and contact rumble (below about 40 Hz) at the lightest touch, int16 counts."""
    seed: int = 0
    catch_up_chunks: int = 8
    """Chunks due while the host descheduled the server are rendered and sent late, up to this;
    a longer stall skips audio (a gap in the sample index)."""

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or not self.host:
            raise ConfigError(f"sim stethoscope.host = {self.host!r} must be an address to bind")
        _TABLE.check_range("port", self.port, 0, 65535)
        _TABLE.check_range("sample_rate_hz", self.sample_rate_hz, 8000, 192_000)
        _TABLE.check_range("chunk_frames", self.chunk_frames, 16, 65536)
        _TABLE.check_range("heart_rate_bpm", self.heart_rate_bpm, 30.0, 220.0)
        _TABLE.check_range("best_snr_db", self.best_snr_db, -20.0, 80.0)
        low, high = self.good_force_n
        if not 0.0 < low < high:
            raise ConfigError(
                f"sim stethoscope.good_force_n = {self.good_force_n}: need 0 < low < high"
            )
        _TABLE.check_range("overforce_scale_n", self.overforce_scale_n, 0.01, 1000.0)
        _TABLE.check_range("noise_rms", self.noise_rms, 1.0, 10_000.0)
        _TABLE.check_range("breath_snr_db", self.breath_snr_db, -40.0, 60.0)
        _TABLE.check_range("contact_noise_rms", self.contact_noise_rms, 0.0, 10_000.0)
        _TABLE.check_range("catch_up_chunks", self.catch_up_chunks, 0, 1000)

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> StethoscopeSimConfig:
        """Build from a TOML table; unknown keys are refused by name."""
        _TABLE.refuse_unknown(table, (f.name for f in fields(cls)))
        values = dict(table)
        if "good_force_n" in values:
            values["good_force_n"] = tuple(values["good_force_n"])
        return cls(**values)
