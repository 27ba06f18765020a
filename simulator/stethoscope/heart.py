"""Synthetic heart sounds: S1 and S2 per cardiac cycle, energy mostly below 200 Hz.

Each sound is a short burst of a few damped low-frequency tones under a smooth envelope: S1 (the
closure of the mitral and tricuspid valves) about 100 ms around 30-100 Hz, S2 (aortic and
pulmonary) shorter and a little higher, about 0.7 of S1's amplitude. Systole (S1 to S2) lasts
about 0.3 s at 60 bpm and shortens with the square root of the cycle length. Beat-to-beat
jitter in timing, amplitude and pitch keeps the signal from being a pure loop. S1 and S2 come
out as two signals, because each is loudest at its own valves' points on the chest
(:mod:`simulator.anatomy.sources`); scaled together so that their sum has unit RMS over a
cycle, so a gain sets the level directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import numpy.typing as npt

_S1 = ((45.0, 1.0), (70.0, 0.6), (110.0, 0.3))
"""(frequency Hz, relative amplitude) of S1's components."""
_S2 = ((60.0, 1.0), (95.0, 0.6), (150.0, 0.3))
_S1_DURATION_S = 0.11
_S2_DURATION_S = 0.08
_S2_AMPLITUDE = 0.7


def _burst(
    duration_s: float,
    tones: tuple[tuple[float, float], ...],
    pitch: float,
    sample_rate_hz: int,
    rng: np.random.Generator,
) -> npt.NDArray[np.float64]:
    t = np.arange(round(duration_s * sample_rate_hz)) / sample_rate_hz
    envelope = np.sin(np.pi * t / duration_s) ** 2 * np.exp(-3.0 * t / duration_s)
    out = np.zeros_like(t)
    for frequency, amplitude in tones:
        out += amplitude * np.sin(2.0 * np.pi * frequency * pitch * t + rng.uniform(0, 2 * np.pi))
    return np.asarray(envelope * out, dtype=np.float64)


@dataclass(frozen=True, kw_only=True)
class HeartCycle:
    """One cardiac cycle and where its sounds truly lie: the timing truth of what is rendered.

    Sample indices from the cycle's first sample, each end exclusive (a burst's nominal end, cut
    at the cycle's end). S1 starts the cycle.

    Attributes
    ----------
    sounds : ndarray, shape (2, samples)
        S1's row and S2's row, scaled as :meth:`HeartSoundSynth.render` gives them.
    s1_end, s2_start, s2_end : int
        S1's end, S2's start and end.

    """

    sounds: npt.NDArray[np.float64]
    s1_end: int
    s2_start: int
    s2_end: int


class HeartSoundSynth:
    """An endless heart-sound signal, rendered block by block."""

    def __init__(
        self, sample_rate_hz: int, heart_rate_bpm: float, rng: np.random.Generator
    ) -> None:
        self.sample_rate_hz = sample_rate_hz
        self.heart_rate_bpm = heart_rate_bpm
        self._rng = rng
        self._pending = np.zeros((2, 0))
        self._scale = 1.0
        cycles = np.concatenate([self.cycle().sounds for _ in range(8)], axis=1)
        self._scale = 1.0 / float(np.sqrt(np.mean(cycles.sum(axis=0) ** 2)))
        power = np.mean(cycles**2, axis=1) * self._scale**2
        self.power_share = (float(power[0]), float(power[1]))
        """Mean power of S1 and S2 (their sum's is 1): how a gain on each sets the total."""

    @property
    def cycle_s(self) -> float:
        """Mean cardiac cycle length."""
        return 60.0 / self.heart_rate_bpm

    def cycle(self) -> HeartCycle:
        """The next cardiac cycle with its sounds' true timing, as :meth:`render` draws them.

        For clips whose beats must be known to the sample (the sound-quality tests); rendering
        cycle by cycle gives the same signal as :meth:`render` from a synth seeded alike.
        """
        rate = self.sample_rate_hz
        rng = self._rng
        length = self.cycle_s * (1.0 + rng.normal(0.0, 0.02))
        cycle = np.zeros((2, round(length * rate)))
        systole = 0.3 * math.sqrt(length) * (1.0 + rng.normal(0.0, 0.02))
        bounds = []
        for row, (start, duration, tones, amplitude) in enumerate(
            (
                (0.0, _S1_DURATION_S, _S1, 1.0),
                (systole, _S2_DURATION_S, _S2, _S2_AMPLITUDE),
            )
        ):
            sound = _burst(duration, tones, 1.0 + rng.normal(0.0, 0.03), rate, rng)
            sound *= amplitude * (1.0 + rng.normal(0.0, 0.05))
            first = round(start * rate)
            end = min(cycle.shape[1], first + sound.size)
            cycle[row, first:end] += sound[: end - first]
            bounds.append((first, end))
        (_, s1_end), (s2_start, s2_end) = bounds
        return HeartCycle(
            sounds=cycle * self._scale, s1_end=s1_end, s2_start=s2_start, s2_end=s2_end
        )

    def render(self, n: int) -> npt.NDArray[np.float64]:
        """The next ``n`` samples of S1 and S2, shape (2, n) (their sum: unit RMS on average)."""
        while self._pending.shape[1] < n:
            self._pending = np.concatenate([self._pending, self.cycle().sounds], axis=1)
        out, self._pending = self._pending[:, :n], self._pending[:, n:]
        return out
