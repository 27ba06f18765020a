"""S1/S2 segmentation and heart rate against the generator's true beat times."""

import numpy as np
import pytest
from sound_clips import EQUAL, RATE, heart_clip, site_listening

from processing.sound.envelope import heart_envelope, heart_rate
from processing.sound.heart import score_heart
from processing.sound.segmentation import phase_durations_s, segment_heart_sounds
from processing.sound.sites import SiteKind

TOLERANCE_S = 0.03
"""Onsets within 30 ms: the envelope has 20 ms frames every 10 ms (a run's edge is known to
about a hop), and the generator's bursts rise as sin^2, so their first ~15 ms lie more than
15 dB below their peak and vanish under the noise at 10 dB SNR (the onset is found late by up
to that much). 30 ms is also well under the shortest gap between sounds (~140 ms of systole at
130 bpm), so a match cannot be the neighbouring sound."""


def nearest(true: np.ndarray, found: list[float]) -> np.ndarray:
    found_a = np.asarray(found)
    return np.array([np.min(np.abs(found_a - t)) for t in true])


@pytest.mark.parametrize("bpm", [50.0, 72.0, 100.0, 130.0])
@pytest.mark.parametrize(("snr_db", "seed"), [(10.0, 1), (20.0, 2)])
def test_onsets_match_the_true_beats(bpm: float, snr_db: float, seed: int) -> None:
    clip = heart_clip(seed, bpm, snr_db)
    envelope = heart_envelope(clip.samples, RATE)
    seg = segment_heart_sounds(envelope, heart_rate(envelope).cycle_s)
    beats = seg.beats
    s1 = nearest(clip.s1_onsets_s, [b.s1_onset_s for b in beats])
    s2 = nearest(clip.s2_onsets_s, [b.s2_onset_s for b in beats])
    # Whole beats only: a true S1 whose S2 falls past the clip's end has no decoded beat.
    whole = clip.s1_onsets_s[clip.s1_onsets_s < clip.s2_onsets_s.max()]
    assert len(beats) >= whole.size - 1
    assert len(beats) <= whole.size + 1
    assert np.mean(s1[: whole.size] <= TOLERANCE_S) >= 0.9
    assert np.mean(s2[clip.s2_onsets_s > clip.s1_onsets_s.min()] <= TOLERANCE_S) >= 0.9
    for beat in beats:
        assert beat.s1_onset_s < beat.s1_offset_s < beat.s2_onset_s < beat.s2_offset_s


def test_offsets_follow_the_sounds() -> None:
    clip = heart_clip(4, 72.0, 20.0)
    envelope = heart_envelope(clip.samples, RATE)
    beats = segment_heart_sounds(envelope, heart_rate(envelope).cycle_s).beats
    # Offsets within 50 ms: the bursts' tails decay as exp(-3 t / duration) and sink under the
    # noise some 20-40 ms before the generator's nominal end.
    assert np.median(nearest(clip.s1_offsets_s, [b.s1_offset_s for b in beats])) <= 0.05
    assert np.median(nearest(clip.s2_offsets_s, [b.s2_offset_s for b in beats])) <= 0.05


@pytest.mark.parametrize("bpm", [45.0, 72.0, 110.0, 160.0])
def test_heart_rate_from_autocorrelation(bpm: float) -> None:
    clip = heart_clip(5, bpm, 10.0)
    true_bpm = 60.0 / np.diff(clip.s1_onsets_s).mean()
    rate = heart_rate(heart_envelope(clip.samples, RATE))
    # 3 %: the lag is interpolated between 10 ms frames; the generator's 2 % beat-to-beat jitter
    # over the 4-12 beats of a clip moves the mean interval, which ``true_bpm`` follows.
    assert rate.bpm == pytest.approx(true_bpm, rel=0.03)
    assert rate.periodicity > 0.7


@pytest.mark.parametrize("site", [None, "mitral", "tricuspid", "erb", "aortic", "pulmonary"])
def test_dominance_follows_the_valves(site: str | None) -> None:
    listening = EQUAL if site is None else site_listening(site)
    quality = score_heart(
        heart_clip(6, 72.0, 20.0, listening=listening).samples, RATE, SiteKind.CARDIAC
    )
    # The generator's own S2 is 0.7 of S1 (+3 dB for S1); the site's gains add their ratio.
    expected_db = 3.0 + 20 * np.log10(listening.s1_gain / listening.s2_gain)
    assert quality.dominance_db == pytest.approx(expected_db, abs=1.5)


def test_phase_durations_fill_the_cycle() -> None:
    for cycle_s in (0.4, 0.8, 1.3):
        durations = phase_durations_s(cycle_s)
        assert sum(mean for mean, _ in durations) == pytest.approx(cycle_s)
        assert durations[1][0] < durations[3][0]  # systole shorter than diastole


def test_segmentation_needs_a_cycle() -> None:
    envelope = heart_envelope(heart_clip(7, 72.0, 20.0).samples, RATE)
    with pytest.raises(ValueError, match="heart rate"):
        segment_heart_sounds(envelope, float("nan"))
