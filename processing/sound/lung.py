"""The quality of a lung-site clip: breath sounds over at least one full breath.

Breath sounds are broadband hiss (vesicular sounds: mostly 100-1000 Hz), loud on inspiration,
fainter on expiration, nearly absent in the end-expiratory pause; what makes them breath sounds
rather than noise is that their band energy rises and falls at the breathing rate. So:

1. the power of 20 ms frames of the 100-1000 Hz band, smoothed over 200 ms (a breath phase
   lasts a second or more; the smoothing removes the frames' noise spread), in dB above its
   10th percentile (the pause);
2. the breathing rate: the rate between 8 breaths per minute (or the slowest whose whole breath
   fits in the clip) and 40 whose fundamental and second harmonic explain most of the level's
   variance (a least-squares fit per candidate rate; two harmonics follow the uneven inspiration
   and expiration). Because no slower rate is tried, the clip always holds a full breath at the
   rate found; the share of variance explained is the clip's **periodicity**;
3. the **modulation**: peak-to-trough of that fit, in dB; the **SNR**: the band's mean power over
   the pause's, as for the heart sounds; the **broadband excess**: 1.2-3 kHz power of the
   loudest third of the frames over the quietest third (rubbing is broadband and irregular).

``score_db = snr_db + 10 log10(periodicity)``. A clip has **no breath sound** (``score_db =
NO_BREATH_SOUND_DB``) when it is silent, when the modulation is under ``MIN_MODULATION_DB``
(steady noise: well under 1 dB), when the periodicity is under ``MIN_PERIODICITY`` or when the
loud frames are broadband.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np
from scipy import ndimage

from processing.sound.envelope import FLOOR_DB, excess_db
from processing.sound.sites import NEEDS_DB, SiteKind
from rig.stethoscope.quality import HOP_S, band_power_frames

if TYPE_CHECKING:
    import numpy.typing as npt

BREATH_BAND_HZ: Final = (100.0, 1000.0)
RUB_BAND_HZ: Final = (1200.0, 3000.0)
RATE_RANGE_PER_MIN: Final = (8.0, 40.0)
SMOOTHING_S: Final = 0.2
NO_BREATH_SOUND_DB: Final = -20.0
MIN_MODULATION_DB: Final = 3.0
MIN_PERIODICITY: Final = 0.5
MAX_BROADBAND_EXCESS_DB: Final = 6.0
_CANDIDATES: Final = 200
_TINY_POWER: Final = 1e-12


@dataclass(frozen=True, kw_only=True)
class LungQuality:
    """The quality of one lung-site clip (module notes for each component).

    Attributes
    ----------
    score_db : float
        The single figure: compare with :attr:`needs_db`.
    breath_sound : bool
        False when the clip has no breath sound; ``reason`` says why.
    reason : str
        Empty when ``breath_sound``.
    breaths_per_min : float
        Breathing rate found (``nan`` for a silent clip).
    snr_db, modulation_db, periodicity, broadband_excess_db : float
        The components.
    """

    score_db: float
    breath_sound: bool
    reason: str
    breaths_per_min: float
    snr_db: float
    modulation_db: float
    periodicity: float
    broadband_excess_db: float

    @property
    def needs_db(self) -> float:
        """The score a lung site needs (``NEEDS_DB``)."""
        return NEEDS_DB[SiteKind.LUNG]

    @property
    def good_enough(self) -> bool:
        """Whether the clip meets the need."""
        return self.breath_sound and self.score_db >= self.needs_db


def _fit_breathing(level_db: npt.NDArray[np.float64], hop_s: float) -> tuple[float, float, float]:
    """(breaths per minute, share of variance explained, peak-to-trough dB) of the best rate."""
    t = np.arange(level_db.size) * hop_s
    duration_s = level_db.size * hop_s
    slowest = max(RATE_RANGE_PER_MIN[0], 60.0 / duration_s)
    centred = level_db - level_db.mean()
    total = float(np.dot(centred, centred))
    best = (math.nan, 0.0, 0.0)
    for per_min in np.linspace(slowest, RATE_RANGE_PER_MIN[1], _CANDIDATES):
        w = 2.0 * np.pi * per_min / 60.0 * t
        design = np.column_stack([np.cos(w), np.sin(w), np.cos(2 * w), np.sin(2 * w)])
        design -= design.mean(axis=0)
        coefficients, *_ = np.linalg.lstsq(design, centred, rcond=None)
        fitted = design @ coefficients
        explained = float(np.dot(fitted, fitted)) / total if total > 0 else 0.0
        if explained > best[1]:
            best = (float(per_min), explained, float(fitted.max() - fitted.min()))
    return best


def score_lung(
    samples: npt.NDArray[np.int16] | npt.NDArray[np.float64], sample_rate_hz: float
) -> LungQuality:
    """Score a lung-site clip (at least 60 / 40 = 1.5 s; see the module notes)."""
    if sample_rate_hz <= 2.0 * RUB_BAND_HZ[1]:
        raise ValueError(
            f"sample rate {sample_rate_hz} Hz is too low: the rubbing check needs content up to "
            f"{RUB_BAND_HZ[1]} Hz; record at 8 kHz or more"
        )
    frames = round(SMOOTHING_S / HOP_S)
    power = band_power_frames(samples, sample_rate_hz, BREATH_BAND_HZ)
    if power.size * HOP_S < 60.0 / RATE_RANGE_PER_MIN[1]:
        raise ValueError(
            f"clip of {power.size * HOP_S:.1f} s is too short for one breath: record at least "
            f"{60.0 / RATE_RANGE_PER_MIN[0]:.1f} s at a lung site"
        )
    smooth = ndimage.uniform_filter1d(power, frames, mode="nearest")
    pause = float(np.percentile(smooth, 10.0))
    if pause <= _TINY_POWER:
        return LungQuality(
            score_db=NO_BREATH_SOUND_DB,
            breath_sound=False,
            reason="the clip is silent (no contact, or muted input)",
            breaths_per_min=math.nan,
            snr_db=FLOOR_DB,
            modulation_db=0.0,
            periodicity=0.0,
            broadband_excess_db=0.0,
        )
    level = 10.0 * np.log10(np.maximum(smooth, pause * 1e-3) / pause)
    per_min, periodicity, modulation = _fit_breathing(level, HOP_S)
    rub = ndimage.uniform_filter1d(
        band_power_frames(samples, sample_rate_hz, RUB_BAND_HZ), frames, mode="nearest"
    )
    order = np.argsort(smooth)
    third = max(1, order.size // 3)
    rub_quiet, rub_loud = float(rub[order[:third]].mean()), float(rub[order[-third:]].mean())
    broadband = 10.0 * math.log10(rub_loud / rub_quiet) if rub_quiet > 0 else 0.0
    snr = excess_db(power, pause)
    checks = (
        (modulation < MIN_MODULATION_DB, f"modulation {modulation:.1f} dB < {MIN_MODULATION_DB}"),
        (periodicity < MIN_PERIODICITY, f"periodicity {periodicity:.2f} < {MIN_PERIODICITY}"),
        (
            broadband > MAX_BROADBAND_EXCESS_DB,
            f"loud frames are broadband ({broadband:.1f} dB at 1.2-3 kHz): rubbing",
        ),
    )
    failed = [text for bad, text in checks if bad]
    breath_sound = not failed
    return LungQuality(
        score_db=snr + 10.0 * math.log10(periodicity) if breath_sound else NO_BREATH_SOUND_DB,
        breath_sound=breath_sound,
        reason="" if breath_sound else "no breath sound: " + "; ".join(failed),
        breaths_per_min=per_min,
        snr_db=snr,
        modulation_db=modulation,
        periodicity=periodicity,
        broadband_excess_db=broadband,
    )
