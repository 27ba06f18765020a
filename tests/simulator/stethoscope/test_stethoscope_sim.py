"""Virtual stethoscope: SNR against placement and force, noise sources, and the stream."""

import math
import time
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np
import pytest
from machine_baseline import scaled
from virtual_rig import wait_until

from rig.stethoscope.config import StethoscopeConfig
from rig.stethoscope.driver import Stethoscope
from rig.stethoscope.quality import FLOOR_DB, estimate_snr_db
from simulator.anatomy.sound import relative_amplitude
from simulator.stethoscope.config import StethoscopeSimConfig
from simulator.stethoscope.heart import HeartSoundSynth
from simulator.stethoscope.listening import Listening, breath_flow
from simulator.stethoscope.model import StethoscopeModel, contact_noise_share, force_gain
from simulator.stethoscope.server import StethoscopeServer

if TYPE_CHECKING:
    from rig.stethoscope.chunks import AudioChunk

RATE = 44100


def heard(
    model: StethoscopeModel, force_n: float, distance_m: float, seconds: float = 3.0
) -> float:
    model.set_contact(force_n, Listening.at(distance_m))
    model.render(1024)  # let the gain ramp settle, as the first chunk after a move would
    return estimate_snr_db(model.render(round(seconds * RATE)), RATE)


def test_gains() -> None:
    good = (2.0, 8.0)
    assert force_gain(0.0, good, 6.0) == 0.0
    assert force_gain(1.0, good, 6.0) == 0.5
    assert force_gain(5.0, good, 6.0) == 1.0
    assert force_gain(14.0, good, 6.0) == pytest.approx(math.exp(-1.0))
    assert contact_noise_share(0.0, good) == 0.0  # off the skin: no rumble
    assert contact_noise_share(0.5, good) == 0.75
    assert contact_noise_share(2.0, good) == 0.0
    assert Listening.at(0.0).s1_gain == pytest.approx(1.0)  # the reference body's best point
    assert breath_flow(0.0) == 0.0
    assert breath_flow(5.0) == 1.0
    assert breath_flow(-5.0) == 0.5  # breathing out: softer


def test_snr_falls_with_distance_from_the_source_by_the_sound_law() -> None:
    model = StethoscopeModel(StethoscopeSimConfig(seed=11))
    distances = (0.0, 0.02, 0.04, 0.06, 0.09)
    snrs = [heard(model, 5.0, d) for d in distances]
    assert snrs == sorted(snrs, reverse=True)
    assert snrs[0] == pytest.approx(25.0, abs=1.5)  # the configured best, over the source
    for d, snr in zip(distances, snrs, strict=True):
        law = 25.0 + 20 * math.log10(float(relative_amplitude(1000 * d, 15.0, 42.0)))
        assert snr == pytest.approx(law, abs=1.5)
    assert snrs[-1] < 12.0  # 90 mm away: more than 13 dB down


def test_thicker_chest_wall_is_quieter() -> None:
    # The same source under 42 mm and 70 mm of chest wall: spreading and tissue loss.
    thin, thick = (float(relative_amplitude(0.0, 15.0, w)) for w in (42.0, 70.0))
    assert thin == pytest.approx(1.0)
    assert 20 * math.log10(thick) == pytest.approx(-3.47 - 2.8, abs=0.05)


def test_snr_falls_outside_the_good_force_range() -> None:
    model = StethoscopeModel(StethoscopeSimConfig(seed=12))
    below = [heard(model, f, 0.0) for f in (2.0, 1.0, 0.5, 0.2)]
    above = [heard(model, f, 0.0) for f in (8.0, 12.0, 18.0, 24.0)]
    assert below == sorted(below, reverse=True)
    assert above == sorted(above, reverse=True)
    inside = heard(model, 5.0, 0.0)
    assert inside >= max(below[1], above[1])


def test_no_contact_is_noise_only() -> None:
    model = StethoscopeModel(StethoscopeSimConfig(seed=13))
    assert heard(model, 0.0, 0.0) == FLOOR_DB
    assert model.expected_snr_db() == -math.inf
    x = model.render(RATE)
    # Noise alone: RMS is the configured 200 counts within a percent (44100 samples).
    assert np.sqrt(np.mean(x.astype(float) ** 2)) == pytest.approx(200.0, rel=0.01)


def test_heart_energy_is_mostly_below_a_few_hundred_hertz() -> None:
    synth = HeartSoundSynth(RATE, 72.0, np.random.default_rng(14))
    x = synth.render(4 * RATE).sum(axis=0)
    spectrum = np.abs(np.fft.rfft(x)) ** 2
    freqs = np.fft.rfftfreq(x.size, 1 / RATE)
    assert spectrum[freqs < 200].sum() / spectrum.sum() > 0.9
    assert spectrum[freqs < 400].sum() / spectrum.sum() > 0.99
    assert np.sqrt(np.mean(x**2)) == pytest.approx(1.0, rel=0.15)  # unit RMS, beat to beat


@pytest.fixture
def stream() -> Iterator[tuple[StethoscopeModel, StethoscopeServer]]:
    model = StethoscopeModel(StethoscopeSimConfig(seed=15))
    with StethoscopeServer(model) as server:
        yield model, server


def test_driver_records_contiguous_audio_from_the_server(
    stream: tuple[StethoscopeModel, StethoscopeServer],
) -> None:
    model, server = stream
    model.set_contact(5.0, Listening.at(0.0))
    config = StethoscopeConfig(backend="virtual", port=server.port)
    with Stethoscope(config) as steth:
        started = time.monotonic_ns()
        clip = steth.record(1.0)
        health = steth.health()
    assert clip.samples.size == RATE
    assert clip.sample_rate_hz == RATE
    assert clip.missing_samples == 0
    assert health.dropped_samples == 0
    # The first sample was acquired after we asked; stamps are host monotonic time.
    assert clip.stamp_ns >= started - 50_000_000
    assert estimate_snr_db(clip.samples, RATE) > 15.0


def test_stream_is_paced_in_real_time(stream: tuple[StethoscopeModel, StethoscopeServer]) -> None:
    _, server = stream
    with Stethoscope(StethoscopeConfig(backend="virtual", port=server.port)) as steth:
        first = steth.read()
        chunks: list[AudioChunk] = []

        def audio_s() -> float:
            last = chunks[-1]
            return (last.first_sample_index + last.samples.size - first.first_sample_index) / RATE

        def half_a_second() -> bool:
            chunks.extend(steth.drain())
            return bool(chunks) and audio_s() >= 0.5

        wait_until(half_a_second, 10.0, "0.5 s of audio")
    last = chunks[-1]
    wall_s = (last.stamp_ns - first.stamp_ns) / 1e9 + last.samples.size / RATE
    # Real-time: as many seconds of audio as of wall time, give or take a chunk (23 ms) of
    # scheduling on either end on a quiet machine (scaled for this one).
    assert audio_s() == pytest.approx(wall_s, abs=scaled(0.05))
