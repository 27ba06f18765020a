"""Clips with known truth for the sound-quality tests: the virtual stethoscope's heart sounds.

Heart sounds come from the simulator's generator (``simulator.stethoscope.heart``), rendered
cycle by cycle (:meth:`~simulator.stethoscope.heart.HeartSoundSynth.cycle`) so that every S1
and S2 onset and offset is known to the sample, S1 and S2 at a chest point's gains; white noise is
added at an exact in-band SNR (the same band-pass filter applied to the heart signal and to the
noise alone). Noise, no-contact, rubbing and breath clips are made here too.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import signal

from processing.sound.envelope import HEART_BAND_HZ
from simulator.anatomy.sources import SoundSources
from simulator.bodies import make_body, place_body
from simulator.bodies.torso_mesh import MeshResolution
from simulator.ground_truth import compute_ground_truth
from simulator.stethoscope.heart import HeartSoundSynth
from simulator.stethoscope.listening import Listening

RATE = 44100
NOISE_RMS = 200.0
"""The virtual stethoscope's default broadband noise (int16 counts)."""
EQUAL = Listening(s1_gain=1.0, s2_gain=1.0)
"""S1 and S2 at the generator's own ratio, as the body-less :meth:`Listening.at` gives them."""


@dataclass(frozen=True)
class HeartClip:
    samples: npt.NDArray[np.int16]
    true_snr_db: float
    s1_onsets_s: npt.NDArray[np.float64]
    s2_onsets_s: npt.NDArray[np.float64]
    s1_offsets_s: npt.NDArray[np.float64]
    s2_offsets_s: npt.NDArray[np.float64]


def band_power(x: npt.NDArray[np.float64], band_hz: tuple[float, float] = HEART_BAND_HZ) -> float:
    sos = signal.butter(4, band_hz, btype="bandpass", fs=RATE, output="sos")
    return float(np.mean(signal.sosfiltfilt(sos, x) ** 2))


def heart_clip(
    seed: int,
    bpm: float,
    snr_db: float,
    seconds: float = 5.0,
    listening: Listening = EQUAL,
) -> HeartClip:
    """A clip starting at a random phase, heart sounds at exactly ``snr_db`` in 25-400 Hz.

    ``listening`` gives S1's and S2's gains, as the anatomy does at a point of the chest
    (``simulator.anatomy.sources``); only their ratio matters, the sum being scaled to the SNR.
    """
    rng = np.random.default_rng(seed)
    synth = HeartSoundSynth(RATE, bpm, rng)
    n = round(seconds * RATE)
    start = int(rng.integers(round(synth.cycle_s * RATE)))
    parts: list[npt.NDArray[np.float64]] = []
    bounds: list[tuple[int, int, int, int]] = []
    offset = 0
    while offset < start + n:
        cycle = synth.cycle()
        s1, s2 = cycle.sounds
        parts.append(listening.s1_gain * s1 + listening.s2_gain * s2)
        bounds.append(
            (offset, offset + cycle.s1_end, offset + cycle.s2_start, offset + cycle.s2_end)
        )
        offset += s1.size
    clean = np.concatenate(parts)[start : start + n]
    noise = rng.normal(0.0, NOISE_RMS, n)
    scale = math.sqrt(band_power(noise) * 10 ** (snr_db / 10) / band_power(clean))
    samples = np.clip(np.rint(scale * clean + noise), -32768, 32767).astype(np.int16)
    times = (np.array(bounds, dtype=np.float64) - start) / RATE
    s1 = times[(times[:, 0] >= 0.0) & (times[:, 1] <= seconds)]
    s2 = times[(times[:, 2] >= 0.0) & (times[:, 3] <= seconds)]
    return HeartClip(samples, snr_db, s1[:, 0], s2[:, 2], s1[:, 1], s2[:, 3])


def noise_clip(seed: int, seconds: float = 5.0, rms: float = NOISE_RMS) -> npt.NDArray[np.int16]:
    """The stethoscope's white noise alone (lifted off the skin, or its gain at zero)."""
    rng = np.random.default_rng(seed)
    return np.rint(rng.normal(0.0, rms, round(seconds * RATE))).astype(np.int16)


def room_noise_clip(seed: int, seconds: float = 5.0) -> npt.NDArray[np.int16]:
    """No contact in a room: pink noise (1/f power) with 50 Hz mains hum, no heart sound."""
    rng = np.random.default_rng(seed)
    n = round(seconds * RATE)
    spectrum = np.fft.rfft(rng.normal(size=n))
    f = np.fft.rfftfreq(n, 1.0 / RATE)
    spectrum[1:] /= np.sqrt(f[1:])
    spectrum[0] = 0.0
    pink = np.fft.irfft(spectrum, n)
    pink *= 400.0 / pink.std()
    hum = 150.0 * np.sin(2 * np.pi * 50.0 * np.arange(n) / RATE)
    return np.rint(pink + hum).astype(np.int16)


def rubbing_clip(
    seed: int, seconds: float = 5.0, with_heart: HeartClip | None = None
) -> npt.NDArray[np.int16]:
    """The diaphragm rubbing on skin or cloth: broadband bursts (30-250 ms, ~3 per second).

    Friction noise is broadband and irregular; each burst is white noise under a Hann window at
    10-30 times the noise floor. ``with_heart`` adds the bursts to that clip instead of noise.
    """
    rng = np.random.default_rng(seed)
    n = round(seconds * RATE)
    base = (
        with_heart.samples.astype(np.float64)
        if with_heart is not None
        else rng.normal(0.0, NOISE_RMS, n)
    )
    t = 0.0
    while True:
        t += rng.exponential(1.0 / 3.0)
        length = round(rng.uniform(0.03, 0.25) * RATE)
        first = round(t * RATE)
        if first + length >= n:
            break
        burst = rng.normal(0.0, NOISE_RMS * rng.uniform(10.0, 30.0), length)
        base[first : first + length] += burst * np.hanning(length)
    return np.clip(np.rint(base), -32768, 32767).astype(np.int16)


def breath_clip(
    seed: int, breaths_per_min: float, snr_db: float, seconds: float = 8.0
) -> npt.NDArray[np.int16]:
    """Vesicular breath sounds: 100-800 Hz noise, loud on inspiration, fainter on expiration.

    Inspiration takes the first ~40 % of each breath, expiration a quieter (-10 dB) rest; the
    breath sound's mean in-band power is ``snr_db`` over the white noise's in 100-800 Hz.
    """
    rng = np.random.default_rng(seed)
    n = round(seconds * RATE)
    t = np.arange(n) / RATE
    sos = signal.butter(4, (100.0, 800.0), btype="bandpass", fs=RATE, output="sos")
    hiss = signal.sosfiltfilt(sos, rng.normal(size=n))
    phase = (t * breaths_per_min / 60.0 + rng.uniform()) % 1.0
    inspiration = np.where(phase < 0.4, np.sin(np.pi * phase / 0.4), 0.0)
    expiration = np.where(phase >= 0.4, 0.3 * np.sin(np.pi * (phase - 0.4) / 0.6), 0.0)
    breath = hiss * (inspiration + expiration)
    noise = rng.normal(0.0, NOISE_RMS, n)
    band = (100.0, 800.0)
    breath *= math.sqrt(band_power(noise, band) * 10 ** (snr_db / 10) / band_power(breath, band))
    return np.clip(np.rint(breath + noise), -32768, 32767).astype(np.int16)


@functools.cache
def site_listening(site: str) -> Listening:
    """What the chest piece hears right over ``site`` on a seeded body (its anatomy's sources).

    One body of the simulator (ground truth with acoustic sites), so the S1/S2 ratio of each
    valve's point is the anatomy's own: S1 dominant at the mitral and tricuspid points, S2 at
    the aortic and pulmonary points.
    """
    resolution = MeshResolution(front_m=0.004, fine_m=0.002, back_m=0.008)
    truth = compute_ground_truth(place_body(make_body("male", 4, resolution=resolution), seed=4))
    sites = truth.acoustic_sites
    points = np.stack([a.position for a in sites])
    here = truth.acoustic_site(site).position
    return SoundSources.of(sites).listening(np.linalg.norm(points - here, axis=1), 0.0)
