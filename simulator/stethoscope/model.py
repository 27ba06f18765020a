"""What the virtual stethoscope hears: heart and breath sounds from the anatomy, and noise.

The world sets the inputs each tick (:meth:`StethoscopeModel.set_contact`): the contact force
and what the chest piece's place on the skin gives (:class:`~simulator.stethoscope.listening.
Listening`: the S1, S2 and breath-sound gains from the body's sound sources, and the breathing
phase's share of breath sound). The output is the sum of

* S1 and S2, each at its gain, times the force factor (:func:`force_gain`);
* breath sounds, band-limited noise (100-800 Hz) at the breath gain times the flow;
* muscle and contact rumble (noise below about 40 Hz) when the diaphragm barely touches;
* room and electronic noise (white, ``noise_rms``).

The server renders chunks from this model in its own thread; every level change is ramped
across a chunk so that a moving stethoscope does not click.
"""

from __future__ import annotations

import math
import threading
from typing import TYPE_CHECKING, Final

import numpy as np
from scipy import signal

from simulator.stethoscope.heart import HeartSoundSynth
from simulator.stethoscope.listening import SILENT, Listening

if TYPE_CHECKING:
    import numpy.typing as npt

    from simulator.stethoscope.config import StethoscopeSimConfig

HEART_BAND_HZ = (25.0, 400.0)
"""Band in which SNRs are defined (and estimated by ``rig.stethoscope.quality``)."""
BREATH_BAND_HZ: Final = (100.0, 800.0)
"""Vesicular breath sounds: most energy between these (*chosen* band edges)."""
CONTACT_CUTOFF_HZ: Final = 40.0
"""Muscle and contact rumble lies below this (*chosen*)."""


def force_gain(
    force_n: float, good_force_n: tuple[float, float], overforce_scale_n: float
) -> float:
    """Amplitude factor of the heart sounds for a contact force (1 inside the good range)."""
    low, high = good_force_n
    if force_n <= 0.0:
        return 0.0
    if force_n < low:
        return force_n / low
    if force_n <= high:
        return 1.0
    return math.exp(-(force_n - high) / overforce_scale_n)


def contact_noise_share(force_n: float, good_force_n: tuple[float, float]) -> float:
    """Muscle/contact rumble, 1 at the lightest touch, 0 without contact and from the good range."""
    if force_n <= 0.0:
        return 0.0
    return max(0.0, 1.0 - force_n / good_force_n[0])


class _ColouredNoise:
    """Endless unit-RMS noise through a filter, and the share of its RMS inside a band."""

    def __init__(
        self, sos: npt.NDArray[np.float64], rate_hz: int, rng: np.random.Generator
    ) -> None:
        self._sos = sos
        self._rng = rng
        self._state = signal.sosfilt_zi(sos) * 0.0
        freqs, h = signal.sosfreqz(sos, worN=8192, fs=rate_hz)
        power = np.abs(h) ** 2
        # White noise of unit variance has a flat density of 2 / fs per hertz.
        total = float(np.trapezoid(power, freqs)) * 2.0 / rate_hz
        in_band = (freqs >= HEART_BAND_HZ[0]) & (freqs <= HEART_BAND_HZ[1])
        self._scale = 1.0 / math.sqrt(total)
        self.in_band_rms = math.sqrt(
            float(np.trapezoid(power[in_band], freqs[in_band])) * 2.0 / rate_hz / total
        )

    def render(self, n: int) -> npt.NDArray[np.float64]:
        out, self._state = signal.sosfilt(self._sos, self._rng.normal(0.0, 1.0, n), zi=self._state)
        return np.asarray(out * self._scale, dtype=np.float64)


class StethoscopeModel:
    """Renders the stethoscope's audio from the current contact state."""

    def __init__(self, config: StethoscopeSimConfig) -> None:
        self.config = config
        rate = config.sample_rate_hz
        rng = np.random.default_rng(config.seed)
        self._noise_rng = np.random.default_rng(rng.integers(1 << 62))
        self._heart = HeartSoundSynth(rate, config.heart_rate_bpm, rng)
        self._breath = _ColouredNoise(
            signal.butter(2, BREATH_BAND_HZ, btype="bandpass", fs=rate, output="sos"),
            rate,
            np.random.default_rng([config.seed, 1]),
        )
        self._rumble = _ColouredNoise(
            signal.butter(2, CONTACT_CUTOFF_HZ, btype="lowpass", fs=rate, output="sos"),
            rate,
            np.random.default_rng([config.seed, 2]),
        )
        # White noise of RMS sigma puts sigma^2 * B / (fs / 2) of its power into the heart band.
        band = HEART_BAND_HZ[1] - HEART_BAND_HZ[0]
        self._noise_rms_in_band = config.noise_rms * math.sqrt(band / (rate / 2))
        self._lock = threading.Lock()
        self._force_n = 0.0
        self._listening = SILENT
        self._last_levels = np.zeros(4)

    def set_contact(self, force_n: float, listening: Listening) -> None:
        """Inputs from the world: contact force and what the chest piece's place gives."""
        with self._lock:
            self._force_n = force_n
            self._listening = listening

    def _levels(self) -> tuple[float, float, float, float]:
        """Amplitudes (int16 counts) of S1, S2, breath sounds and contact rumble now."""
        with self._lock:
            force, li = self._force_n, self._listening
        cfg = self.config
        heart = self._noise_rms_in_band * 10 ** (cfg.best_snr_db / 20.0)
        heart *= force_gain(force, cfg.good_force_n, cfg.overforce_scale_n)
        touching = 1.0 if force > 0.0 else 0.0
        breath = self._noise_rms_in_band * 10 ** (cfg.breath_snr_db / 20.0)
        breath *= touching * li.breath_gain * li.breath_flow / self._breath.in_band_rms
        rumble = cfg.contact_noise_rms * contact_noise_share(force, cfg.good_force_n)
        return heart * li.s1_gain, heart * li.s2_gain, breath, rumble

    def gain(self) -> float:
        """Heart-sound amplitude factor now, S1 and S2 weighted by their power (0 off contact)."""
        s1, s2, _, _ = self._levels()
        p1, p2 = self._heart.power_share
        reference = self._noise_rms_in_band * 10 ** (self.config.best_snr_db / 20.0)
        return math.sqrt(p1 * s1 * s1 + p2 * s2 * s2) / reference

    def expected_snr_db(self) -> float:
        """The in-band SNR of the heart sounds over the steady noise (``-inf`` off contact).

        Steady noise is the room's and the contact rumble's; breath sounds come and go with the
        breathing phase and are left out (``rig.stethoscope.quality`` takes its noise from the
        quietest frames, too).
        """
        g = self.gain()
        if g <= 0.0:
            return -math.inf
        rumble = self._levels()[3] * self._rumble.in_band_rms
        noise = math.hypot(self._noise_rms_in_band, rumble) / self._noise_rms_in_band
        return self.config.best_snr_db + 20.0 * math.log10(g / noise)

    def render(self, n: int) -> npt.NDArray[np.int16]:
        """The next ``n`` samples of 16-bit audio."""
        levels = np.array(self._levels())
        if n > 1:
            ramp = np.linspace(self._last_levels, levels, n, endpoint=False).T
        else:
            ramp = levels[:, None]
        self._last_levels = levels
        heart = self._heart.render(n)
        mix: npt.NDArray[np.float64] = ramp[0] * heart[0] + ramp[1] * heart[1]
        mix += ramp[2] * self._breath.render(n) + ramp[3] * self._rumble.render(n)
        mix += self._noise_rng.normal(0.0, self.config.noise_rms, n)
        return np.clip(np.rint(mix), -32768, 32767).astype(np.int16)
