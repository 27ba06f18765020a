"""The quality of a heart-sound clip from the audio alone, in dB.

The clip is segmented (:mod:`processing.sound.segmentation`) and four things are measured:

- **SNR**: the heart sounds' in-band power over the noise power, the noise measured in the
  decoded gaps (systole and diastole frames at least 20 ms from an S1 or S2), the heart power as
  the clip's mean power less that noise. It estimates the in-band SNR that
  ``rig.stethoscope.quality.estimate_snr_db`` estimates from a percentile, but from frames known
  to be gaps. S1-to-gap and S2-to-gap: the same for the S1 and the S2 frames alone (how far each
  sound stands out); their difference is the **dominance** of S1 over S2.
- **Periodicity**: the envelope's autocorrelation at the cycle lag (1: a perfect loop; noise:
  ~0.1) and the beat-to-beat spread of the S1-S1 intervals.
- **Valve**: the sound the site should hear best (:mod:`processing.sound.sites`); a clip whose
  other sound dominates loses the dominance in dB (a mitral clip whose S2 is 4 dB louder than
  its S1 was not taken at the mitral area), up to 10 dB.
- **Broadband excess**: the 1.2-3 kHz power in the S1 and S2 frames over that in the gaps.
  Heart sounds carry almost nothing there, so for them it is ~0 dB; rubbing of the diaphragm on
  skin or cloth is a broadband burst and stands out there as much as in the heart band.

``score_db = snr_db + 10 log10(periodicity) - valve penalty - (broadband excess - 1 dB)``: the
SNR loses 3 dB when the cycle is only half as regular as a loop. A clip has **no heart sound**
(``score_db = NO_HEART_SOUND_DB``, below every need) when it is silent, when no cycle is found
between 40 and 180 bpm, when fewer than two whole beats are decoded, when the periodicity is
below ``MIN_PERIODICITY`` (noise: ~0.1-0.2; heart sounds at 0 dB SNR: ~0.5), when the SNR is below
``MIN_SNR_DB`` or when the loud frames are broadband (rubbing). ``reason`` then says which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np

from processing.sound.envelope import (
    FLOOR_DB,
    Envelope,
    HeartRate,
    excess_db,
    heart_envelope,
    heart_rate,
)
from processing.sound.segmentation import Beat, Phase, Segmentation, segment_heart_sounds
from processing.sound.sites import NEEDS_DB, SiteKind
from rig.stethoscope.quality import band_power_frames

if TYPE_CHECKING:
    import numpy.typing as npt

NO_HEART_SOUND_DB: Final = -20.0
MIN_PERIODICITY: Final = 0.35
MIN_SNR_DB: Final = 0.0
MAX_BROADBAND_EXCESS_DB: Final = 6.0
"""Loud frames this much louder at 1.2-3 kHz than the gaps are rubbing, not heart sounds."""
RUB_BAND_HZ: Final = (1200.0, 3000.0)
GAP_MARGIN_S: Final = 0.02
MAX_VALVE_PENALTY_DB: Final = 10.0


@dataclass(frozen=True, kw_only=True)
class HeartQuality:
    """The quality of one heart-site clip (module notes for each component).

    Attributes
    ----------
    kind : SiteKind
        The site kind it was scored for.
    score_db : float
        The single figure: compare with :attr:`needs_db`.
    heart_sound : bool
        False when the clip has no heart sound; ``reason`` says why.
    reason : str
        Empty when ``heart_sound``.
    heart_rate_bpm : float
        From the autocorrelation (``nan`` if none).
    snr_db, s1_to_gap_db, s2_to_gap_db : float
        In-band SNRs against the decoded gaps.
    dominance_db : float
        ``s1_to_gap_db - s2_to_gap_db``.
    periodicity : float
        Autocorrelation peak at the cycle lag.
    interval_cv : float
        Coefficient of variation of the S1-S1 intervals (``nan`` with fewer than 3 beats).
    broadband_excess_db : float
        1.2-3 kHz power of the loud frames over the gaps'.
    valve_penalty_db : float
        What the valve term took off the score.
    beats : tuple of Beat
        The decoded whole beats.
    """

    kind: SiteKind
    score_db: float
    heart_sound: bool
    reason: str
    heart_rate_bpm: float
    snr_db: float
    s1_to_gap_db: float
    s2_to_gap_db: float
    dominance_db: float
    periodicity: float
    interval_cv: float
    broadband_excess_db: float
    valve_penalty_db: float
    beats: tuple[Beat, ...]

    @property
    def needs_db(self) -> float:
        """The score this site kind needs (``NEEDS_DB``)."""
        return NEEDS_DB[self.kind]

    @property
    def good_enough(self) -> bool:
        """Whether the clip meets its site's need."""
        return self.heart_sound and self.score_db >= self.needs_db


def _gap_frames(phases: npt.NDArray[np.int64], hop_s: float) -> npt.NDArray[np.bool_]:
    sound = np.isin(phases, (Phase.S1, Phase.S2))
    margin = max(1, round(GAP_MARGIN_S / hop_s))
    near = np.convolve(sound.astype(np.float64), np.ones(2 * margin + 1), mode="same") > 0
    return np.asarray(~near, dtype=np.bool_)


def _valve_penalty_db(kind: SiteKind, dominance_db: float) -> float:
    signed = {SiteKind.S1_VALVE: dominance_db, SiteKind.S2_VALVE: -dominance_db}.get(kind, 0.0)
    return min(max(0.0, -signed), MAX_VALVE_PENALTY_DB)


def _no_heart_sound(
    kind: SiteKind, rate: HeartRate, reason: str, **measured: float
) -> HeartQuality:
    values = {
        "snr_db": FLOOR_DB,
        "s1_to_gap_db": FLOOR_DB,
        "s2_to_gap_db": FLOOR_DB,
        "dominance_db": 0.0,
        "interval_cv": math.nan,
        "broadband_excess_db": 0.0,
        "valve_penalty_db": 0.0,
    } | measured
    return HeartQuality(
        kind=kind,
        score_db=NO_HEART_SOUND_DB,
        heart_sound=False,
        reason=reason,
        heart_rate_bpm=rate.bpm,
        periodicity=rate.periodicity,
        beats=(),
        **values,
    )


def _measure(
    envelope: Envelope, segmentation: Segmentation, rub_power: npt.NDArray[np.float64]
) -> dict[str, float]:
    phases = segmentation.phases
    gap = _gap_frames(phases, envelope.hop_s)
    sound = np.isin(phases, (Phase.S1, Phase.S2))
    if not gap.any() or not sound.any():
        return {}
    noise = float(envelope.power[gap].mean())
    s1 = excess_db(envelope.power[phases == Phase.S1], noise)
    s2 = excess_db(envelope.power[phases == Phase.S2], noise)
    onsets = np.array([b.s1_onset_s for b in segmentation.beats])
    intervals = np.diff(onsets)
    rub_gap = float(rub_power[gap].mean())
    rub_loud = float(rub_power[sound].mean())
    return {
        "snr_db": excess_db(envelope.power, noise),
        "s1_to_gap_db": s1,
        "s2_to_gap_db": s2,
        "dominance_db": s1 - s2,
        "interval_cv": float(intervals.std() / intervals.mean())
        if intervals.size > 1
        else math.nan,
        "broadband_excess_db": 10.0 * math.log10(rub_loud / rub_gap) if rub_gap > 0 else 0.0,
    }


def score_heart(
    samples: npt.NDArray[np.int16] | npt.NDArray[np.float64],
    sample_rate_hz: float,
    kind: SiteKind,
) -> HeartQuality:
    """Score a heart-site clip (at least ~3 cardiac cycles; see the module notes)."""
    if kind is SiteKind.LUNG:
        raise ValueError("a lung site's clip is scored by processing.sound.lung.score_lung")
    if sample_rate_hz <= 2.0 * RUB_BAND_HZ[1]:
        raise ValueError(
            f"sample rate {sample_rate_hz} Hz is too low: the rubbing check needs content up to "
            f"{RUB_BAND_HZ[1]} Hz; record at 8 kHz or more"
        )
    envelope = heart_envelope(samples, sample_rate_hz)
    rate = heart_rate(envelope)
    if envelope.silent:
        return _no_heart_sound(kind, rate, "the clip is silent (no contact, or muted input)")
    if not math.isfinite(rate.bpm):
        return _no_heart_sound(kind, rate, "no cardiac cycle between 40 and 180 bpm")
    segmentation = segment_heart_sounds(envelope, rate.cycle_s)
    rub_power = band_power_frames(samples, sample_rate_hz, RUB_BAND_HZ)
    measured = _measure(envelope, segmentation, rub_power)
    snr = measured.get("snr_db", FLOOR_DB)
    broadband = measured.get("broadband_excess_db", 0.0)
    checks = (
        (len(segmentation.beats) < 2, f"{len(segmentation.beats)} whole beats decoded"),
        (
            rate.periodicity < MIN_PERIODICITY,
            f"periodicity {rate.periodicity:.2f} < {MIN_PERIODICITY}",
        ),
        (snr < MIN_SNR_DB, f"SNR {snr:.1f} dB < {MIN_SNR_DB} dB"),
        (
            broadband > MAX_BROADBAND_EXCESS_DB,
            f"loud frames are broadband ({broadband:.1f} dB at 1.2-3 kHz over the gaps): rubbing",
        ),
    )
    failed = [text for bad, text in checks if bad]
    if failed:
        return _no_heart_sound(kind, rate, "no heart sound: " + "; ".join(failed), **measured)
    penalty = _valve_penalty_db(kind, measured["dominance_db"])
    rub = max(0.0, measured["broadband_excess_db"] - 1.0)
    score = measured["snr_db"] + 10.0 * math.log10(rate.periodicity) - penalty - rub
    return HeartQuality(
        kind=kind,
        score_db=score,
        heart_sound=True,
        reason="",
        heart_rate_bpm=rate.bpm,
        periodicity=rate.periodicity,
        valve_penalty_db=penalty,
        beats=segmentation.beats,
        **measured,
    )
