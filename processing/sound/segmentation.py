"""S1 and S2, beat by beat: a cyclic hidden Markov model on the envelope, decoded with Viterbi.

A heart cycle is four phases in a fixed order, S1 -> systole -> S2 -> diastole -> S1. Each
phase is a chain of ``k`` sub-states that may each repeat (an "expanded-state" HMM), so a
phase's duration follows a negative binomial law with the mean and spread set from the heart
rate, instead of the geometric law of one state per phase, which would let a 20 ms gap end
systole as readily as a 150 ms one. A mean ``d`` and SD ``s`` (in frames) need
``k = d^2 / (d + s^2)`` sub-states each kept with probability ``1 - k / d``. This is what
tells S1 from S2 when they sound alike: systole is shorter than diastole below ~150 bpm.

Durations (cycle ``T`` from the autocorrelation): S1 0.12 s and S2 0.09 s (SD 0.025 s), S1 to
S2 onset ``0.3 sqrt(T)`` s (the QT-like shortening of systole with the cycle; SD 0.03 s), the
rest diastole (SD 0.1 T). Each frame's observation is its level in dB (the envelope); sub-states
start from the levels of the loud and quiet frames in the shares the durations predict (sounds
loud, gaps quiet), and their means and variances are then fitted to the clip by Baum-Welch
with the transitions held fixed: the model learns how loud this clip's S1 and S2 are and how
their envelopes rise and fall, never how long the phases are. ``hmmlearn`` does the fitting
and the Viterbi decoding.

Only whole beats are reported: an S1 or S2 cut by the clip's start or end has no onset or
offset to report.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, Final

import numpy as np
from hmmlearn.hmm import GaussianHMM

if TYPE_CHECKING:
    import numpy.typing as npt

    from processing.sound.envelope import Envelope

logger = logging.getLogger(__name__)

FIT_ITERATIONS: Final = 10
_MIN_VARIANCE_DB2: Final = 1.0
"""Floor of each sub-state's level variance: frame powers of noise alone spread by ~1.6 dB."""


class Phase(IntEnum):
    """The four phases of a heart cycle, in their order."""

    S1 = 0
    SYSTOLE = 1
    S2 = 2
    DIASTOLE = 3


@dataclass(frozen=True, kw_only=True)
class Beat:
    """One cardiac cycle's heart sounds, in seconds from the clip's first sample."""

    s1_onset_s: float
    s1_offset_s: float
    s2_onset_s: float
    s2_offset_s: float


@dataclass(frozen=True, kw_only=True)
class Segmentation:
    """The decoded phases of a clip.

    Attributes
    ----------
    phases : ndarray of int, shape (F,)
        :class:`Phase` of each envelope frame.
    beats : tuple of Beat
        Every whole beat (an S1 followed by its S2), in time order.
    """

    phases: npt.NDArray[np.int64]
    beats: tuple[Beat, ...]


def phase_durations_s(cycle_s: float) -> tuple[tuple[float, float], ...]:
    """(mean, SD) of each :class:`Phase`'s duration for a cycle length (module notes)."""
    s1, s2 = 0.12, 0.09
    systole = max(0.3 * math.sqrt(cycle_s) - s1, 0.04)
    diastole = max(cycle_s - s1 - systole - s2, 0.04)
    return ((s1, 0.025), (systole, 0.03), (s2, 0.025), (diastole, 0.1 * cycle_s))


def _chain_lengths(cycle_s: float, hop_s: float) -> list[tuple[int, float]]:
    """(sub-states, probability of staying) of each phase."""
    chains = []
    for mean_s, sd_s in phase_durations_s(cycle_s):
        d, s = mean_s / hop_s, sd_s / hop_s
        k = max(1, round(d * d / (d + s * s)))
        chains.append((k, max(0.0, 1.0 - k / d)))
    return chains


def _model(level_db: npt.NDArray[np.float64], cycle_s: float, hop_s: float) -> GaussianHMM:
    chains = _chain_lengths(cycle_s, hop_s)
    n = sum(k for k, _ in chains)
    transmat = np.zeros((n, n))
    phase_of = np.concatenate([np.full(k, p) for p, (k, _) in enumerate(chains)])
    occupancy = np.zeros(n)
    state = 0
    for k, stay in chains:
        for _ in range(k):
            transmat[state, state] = stay
            transmat[state, (state + 1) % n] = 1.0 - stay
            occupancy[state] = 1.0 / (1.0 - stay)
            state += 1
    # Start anywhere, as likely as the time the cycle spends in each sub-state.
    durations = [mean for mean, _ in phase_durations_s(cycle_s)]
    sound_share = (durations[Phase.S1] + durations[Phase.S2]) / sum(durations)
    threshold = float(np.quantile(level_db, 1.0 - sound_share))
    loud, quiet = level_db[level_db >= threshold], level_db[level_db < threshold]
    sound = np.isin(phase_of, (Phase.S1, Phase.S2))
    means = np.where(sound, np.median(loud), np.median(quiet) if quiet.size else 0.0)
    variances = np.where(sound, max(float(loud.var()), _MIN_VARIANCE_DB2), _MIN_VARIANCE_DB2 * 4)
    model = GaussianHMM(
        n_components=n,
        covariance_type="diag",
        min_covar=_MIN_VARIANCE_DB2,
        params="mc",
        init_params="",
        n_iter=FIT_ITERATIONS,
        implementation="log",
    )
    model.startprob_ = occupancy / occupancy.sum()
    model.transmat_ = transmat
    model.means_ = means[:, np.newaxis]
    model.covars_ = variances[:, np.newaxis]
    model.phase_of_ = phase_of
    return model


def _runs(mask: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(first, last) frame of each run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def _beats(phases: npt.NDArray[np.int64], envelope: Envelope) -> tuple[Beat, ...]:
    last = phases.size - 1
    s1_runs = [r for r in _runs(phases == Phase.S1) if r[0] > 0 and r[1] < last]
    s2_runs = [r for r in _runs(phases == Phase.S2) if r[0] > 0 and r[1] < last]
    beats = []
    for s1_first, s1_last in s1_runs:
        # The S2 of this beat is the first one after it, before the next S1.
        following = [r for r in s2_runs if r[0] > s1_last]
        next_s1 = [r[0] for r in s1_runs if r[0] > s1_last]
        if not following or (next_s1 and following[0][0] > next_s1[0]):
            continue
        s2_first, s2_last = following[0]
        # A run of frames spans from the first frame's centre minus half a hop to the last's
        # plus half a hop.
        half = envelope.hop_s / 2.0
        beats.append(
            Beat(
                s1_onset_s=envelope.frame_time_s(s1_first) - half,
                s1_offset_s=envelope.frame_time_s(s1_last) + half,
                s2_onset_s=envelope.frame_time_s(s2_first) - half,
                s2_offset_s=envelope.frame_time_s(s2_last) + half,
            )
        )
    return tuple(beats)


def segment_heart_sounds(envelope: Envelope, cycle_s: float) -> Segmentation:
    """Decode each envelope frame's phase and the whole beats (module notes)."""
    if not math.isfinite(cycle_s) or cycle_s <= 0.0:
        raise ValueError(f"cycle length {cycle_s} s must be positive: find the heart rate first")
    x = envelope.level_db[:, np.newaxis]
    model = _model(envelope.level_db, cycle_s, envelope.hop_s)
    model.fit(x)
    _, states = model.decode(x, algorithm="viterbi")
    phases = np.asarray(model.phase_of_[states], dtype=np.int64)
    return Segmentation(phases=phases, beats=_beats(phases, envelope))
