"""The heart-band envelope of a clip and the heart rate from its autocorrelation.

Everything downstream (segmentation, quality) works on one envelope: the power of 20 ms frames
every 10 ms of the 25-400 Hz band, where heart sounds live (``rig.stethoscope.quality``, the
same frames the replay's SNR figure uses), in dB above the clip's 20th-percentile frame. The dB
scale makes S1 and S2 look alike whatever the clip's level and compresses the bursts' long
tails; the reference percentile is a quiet frame in any clip whose sounds fill less than ~80 %
of the time, so the gaps sit near 0 dB.

The heart rate is the lag of the highest autocorrelation peak of the envelope (clipped at 0 dB,
mean removed) between 40 and 180 bpm. Both S1-S1 and S2-S2 line up at one cycle, so that peak
beats the part-cycle lags (S1-S2, S2-S1), which line up only one pair; but two or three cycles
line up nearly as well as one, so the shortest lag within 80 % of the highest peak is kept.
The peak height (the normalised autocorrelation, 1 for a perfect loop, near 0 for noise) is the
clip's periodicity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np
from scipy import signal

from rig.stethoscope.quality import HOP_S, band_power_frames

if TYPE_CHECKING:
    import numpy.typing as npt

HEART_BAND_HZ: Final = (25.0, 400.0)
"""Where S1 and S2 carry their energy; SNRs are defined in this band."""
RATE_RANGE_BPM: Final = (40.0, 180.0)
MULTIPLE_LAG_RATIO: Final = 0.8
"""The shortest-lag peak at least this high (relative to the highest) is the cycle: the part-cycle
peaks (S1 against S2) reach about half, whole multiples of the cycle nearly all."""
FLOOR_DB: Final = -30.0
"""Value of an SNR-like ratio whose signal part is not above the noise at all."""
_REFERENCE_PERCENTILE: Final = 20.0
_TINY_POWER: Final = 1e-12
"""Frame power treated as digital silence (int16 samples that are all but zero)."""


@dataclass(frozen=True, kw_only=True)
class Envelope:
    """Frame powers of a clip's heart band.

    Attributes
    ----------
    power : ndarray, shape (F,)
        Mean power of each 20 ms frame (hop ``hop_s``) of the band-passed clip, in squared
        sample units.
    level_db : ndarray, shape (F,)
        ``power`` in dB above its 20th percentile.
    hop_s : float
        Frame hop; frame ``i`` is centred at ``(i + 1) * hop_s``.
    reference_power : float
        The 20th-percentile frame power (0 dB of ``level_db``).
    """

    power: npt.NDArray[np.float64]
    level_db: npt.NDArray[np.float64]
    hop_s: float
    reference_power: float

    @property
    def silent(self) -> bool:
        """Whether the clip is digital silence (no noise floor to measure anything against)."""
        return self.reference_power <= _TINY_POWER

    def frame_time_s(self, index: float) -> float:
        """Centre time of frame ``index`` from the clip's first sample."""
        return (index + 1.0) * self.hop_s


@dataclass(frozen=True, kw_only=True)
class HeartRate:
    """The cardiac cycle found by autocorrelation.

    Attributes
    ----------
    bpm : float
        Heart rate (``nan`` when the clip has no usable envelope).
    periodicity : float
        Normalised autocorrelation at the cycle lag, in [-1, 1]: near 1 for a regular heart
        sound, near 0 for noise.
    """

    bpm: float
    periodicity: float

    @property
    def cycle_s(self) -> float:
        """Mean cycle length."""
        return 60.0 / self.bpm


def heart_envelope(
    samples: npt.NDArray[np.int16] | npt.NDArray[np.float64], sample_rate_hz: float
) -> Envelope:
    """The heart-band envelope of a clip (at least 0.2 s; ``ValueError`` otherwise)."""
    power = band_power_frames(samples, sample_rate_hz, HEART_BAND_HZ)
    reference = float(np.percentile(power, _REFERENCE_PERCENTILE))
    floor = max(reference, _TINY_POWER)
    level = 10.0 * np.log10(np.maximum(power, floor * 1e-3) / floor)
    return Envelope(power=power, level_db=level, hop_s=HOP_S, reference_power=reference)


def excess_db(power: npt.NDArray[np.float64], noise: float) -> float:
    """``10 log10((mean power - noise) / noise)``, floored at ``FLOOR_DB`` (also for no frames).

    The in-band SNR of frames whose power is signal plus a noise of power ``noise``.
    """
    if power.size == 0 or noise <= 0.0:
        return FLOOR_DB
    excess = float(power.mean()) - noise
    if excess <= noise * 10 ** (FLOOR_DB / 10):
        return FLOOR_DB
    return 10.0 * math.log10(excess / noise)


def _parabolic_peak(values: npt.NDArray[np.float64], index: int) -> float:
    """Sub-frame position of a local maximum from a parabola through it and its neighbours."""
    if index <= 0 or index >= values.size - 1:
        return float(index)
    left, centre, right = values[index - 1], values[index], values[index + 1]
    curvature = left - 2.0 * centre + right
    return float(index) if curvature >= 0.0 else index + 0.5 * (left - right) / curvature


def heart_rate(envelope: Envelope) -> HeartRate:
    """Heart rate and periodicity from the envelope's autocorrelation (module notes)."""
    x = np.clip(envelope.level_db, 0.0, None)
    x = x - x.mean()
    energy = float(np.dot(x, x))
    shortest = math.floor(60.0 / RATE_RANGE_BPM[1] / envelope.hop_s)
    longest = math.ceil(60.0 / RATE_RANGE_BPM[0] / envelope.hop_s)
    if envelope.silent or energy <= 0.0 or x.size < 2 * longest:
        return HeartRate(bpm=math.nan, periodicity=0.0)
    # Unbiased normalisation: each lag's sum has fewer terms, so divide by their count.
    full = signal.correlate(x, x, mode="full", method="fft")[x.size - 1 :]
    acf = full / (energy / x.size) / (x.size - np.arange(x.size))
    peaks, _ = signal.find_peaks(acf[: longest + 1])
    peaks = peaks[peaks >= shortest]
    if peaks.size == 0:
        return HeartRate(bpm=math.nan, periodicity=0.0)
    # The shortest lag nearly as high as the highest: two or three cycles line up as well as one.
    best = int(peaks[np.flatnonzero(acf[peaks] >= MULTIPLE_LAG_RATIO * acf[peaks].max())[0]])
    lag = _parabolic_peak(acf, best) * envelope.hop_s
    return HeartRate(bpm=60.0 / lag, periodicity=float(min(acf[best], 1.0)))
