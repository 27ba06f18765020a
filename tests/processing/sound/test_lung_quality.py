"""Breath-sound quality over at least one full breath."""

import pytest
from sound_clips import RATE, breath_clip, noise_clip, room_noise_clip, rubbing_clip

from processing.sound import SiteKind, score_clip, score_lung
from processing.sound.lung import NO_BREATH_SOUND_DB


@pytest.mark.parametrize("per_min", [12.0, 20.0])
def test_breath_score_orders_by_snr(per_min: float) -> None:
    scores = [score_lung(breath_clip(3, per_min, s), RATE).score_db for s in (0, 5, 10, 20)]
    assert scores == sorted(scores)
    assert all(score_lung(breath_clip(3, per_min, s), RATE).breath_sound for s in (0, 10))


@pytest.mark.parametrize("per_min", [10.0, 15.0, 24.0])
def test_breathing_rate_is_found(per_min: float) -> None:
    quality = score_lung(breath_clip(4, per_min, 10.0, seconds=10.0), RATE)
    # 10 %: a 10 s clip holds 1.7-4 breaths; the fit's resolution is a fraction of a breath.
    assert quality.breaths_per_min == pytest.approx(per_min, rel=0.1)
    assert quality.modulation_db > 6.0
    assert quality.periodicity > 0.7
    assert quality.good_enough


@pytest.mark.parametrize("seed", [21, 22])
def test_noise_no_contact_and_rubbing_are_no_breath_sound(seed: int) -> None:
    for clip in (noise_clip(seed), room_noise_clip(seed), rubbing_clip(seed)):
        quality = score_clip(clip, RATE, SiteKind.LUNG)
        assert not quality.good_enough
        assert quality.score_db == NO_BREATH_SOUND_DB
        assert quality.reason.startswith("no breath sound")
    assert "rubbing" in score_lung(rubbing_clip(seed), RATE).reason


def test_short_clip_is_refused() -> None:
    with pytest.raises(ValueError, match="one breath"):
        score_lung(breath_clip(1, 15.0, 10.0, seconds=1.0), RATE)
