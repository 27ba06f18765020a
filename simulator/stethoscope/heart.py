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
        cycles = np.concatenate([self._cycle() for _ in range(8)], axis=1)
        self._scale = 1.0 / float(np.sqrt(np.mean(cycles.sum(axis=0) ** 2)))
        power = np.mean(cycles**2, axis=1) * self._scale**2
        self.power_share = (float(power[0]), float(power[1]))
        """Mean power of S1 and S2 (their sum's is 1): how a gain on each sets the total."""

    @property
    def cycle_s(self) -> float:
        """Mean cardiac cycle length."""
        return 60.0 / self.heart_rate_bpm

    def _cycle(self) -> npt.NDArray[np.float64]:
        """One cardiac cycle, shape (2, samples): S1's row, S2's row."""
        rate = self.sample_rate_hz
        rng = self._rng
        length = self.cycle_s * (1.0 + rng.normal(0.0, 0.02))
        cycle = np.zeros((2, round(length * rate)))
        systole = 0.3 * math.sqrt(length) * (1.0 + rng.normal(0.0, 0.02))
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
        return cycle * self._scale

    def render(self, n: int) -> npt.NDArray[np.float64]:
        """The next ``n`` samples of S1 and S2, shape (2, n) (their sum: unit RMS on average)."""
        while self._pending.shape[1] < n:
            self._pending = np.concatenate([self._pending, self._cycle()], axis=1)
        out, self._pending = self._pending[:, :n], self._pending[:, n:]
        return out
