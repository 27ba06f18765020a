"""The heart score: ordering by SNR, position and force; valves; noise, no contact, rubbing."""

import math

import numpy as np
import pytest
from sound_clips import (
    RATE,
    heart_clip,
    noise_clip,
    room_noise_clip,
    rubbing_clip,
    site_listening,
)

from processing.sound import NEEDS_DB, SiteKind, score_clip, score_heart
from processing.sound.heart import MAX_VALVE_PENALTY_DB, NO_HEART_SOUND_DB
from simulator.stethoscope.listening import Listening
from simulator.stethoscope.model import force_gain

BEST_SNR_DB = 25.0
"""The virtual stethoscope's SNR on a true site in the good force range."""


def score(snr_db: float, seed: int = 1, kind: SiteKind = SiteKind.S1_VALVE) -> float:
    return score_heart(heart_clip(seed, 72.0, snr_db).samples, RATE, kind).score_db


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_score_orders_by_snr(seed: int) -> None:
    scores = [score(s, seed) for s in (-5.0, 0.0, 5.0, 10.0, 15.0, 20.0, 25.0)]
    assert scores == sorted(scores)
    # From 5 dB up (well clear of MIN_SNR_DB, where a clip may count as no heart sound), 5 dB
    # steps in true SNR are 5 dB steps in the score, give or take the periodicity term.
    assert np.diff(scores[2:]) == pytest.approx(np.full(4, 5.0), abs=1.5)


def test_score_orders_by_distance_and_force() -> None:
    by_distance = [
        score(BEST_SNR_DB + 20 * math.log10(Listening.at(d_mm / 1000).s1_gain), seed=2)
        for d_mm in (0.0, 10.0, 20.0, 30.0, 40.0)
    ]
    assert by_distance == sorted(by_distance, reverse=True)
    by_force = [
        score(BEST_SNR_DB + 20 * math.log10(force_gain(f, (2.0, 8.0), 6.0)), seed=2)
        for f in (4.0, 12.0, 18.0, 24.0)
    ]
    assert by_force == sorted(by_force, reverse=True)


def test_on_site_clip_meets_the_need() -> None:
    quality = score_heart(heart_clip(3, 72.0, BEST_SNR_DB).samples, RATE, SiteKind.S1_VALVE)
    assert quality.heart_sound
    assert quality.reason == ""
    assert quality.good_enough
    assert quality.needs_db == NEEDS_DB[SiteKind.S1_VALVE]
    assert quality.snr_db == pytest.approx(BEST_SNR_DB, abs=1.0)
    assert quality.heart_rate_bpm == pytest.approx(72.0, rel=0.05)
    assert quality.interval_cv < 0.05
    assert abs(quality.broadband_excess_db) < 1.0


@pytest.mark.parametrize(
    ("site", "right", "wrong"),
    [
        ("aortic", SiteKind.S2_VALVE, SiteKind.S1_VALVE),
        ("mitral", SiteKind.S1_VALVE, SiteKind.S2_VALVE),
    ],
)
def test_valve_expectation(site: str, right: SiteKind, wrong: SiteKind) -> None:
    # The anatomy's S1/S2 ratio over the valve: S2 dominant at the aortic point, S1 at the apex.
    clip = heart_clip(4, 72.0, 20.0, listening=site_listening(site)).samples
    expected = score_heart(clip, RATE, right)
    mistaken = score_heart(clip, RATE, wrong)
    erb = score_heart(clip, RATE, SiteKind.CARDIAC)
    assert expected.valve_penalty_db == 0.0
    assert erb.valve_penalty_db == 0.0
    assert mistaken.valve_penalty_db == pytest.approx(
        min(abs(mistaken.dominance_db), MAX_VALVE_PENALTY_DB)
    )
    assert mistaken.score_db == pytest.approx(expected.score_db - mistaken.valve_penalty_db)
    assert mistaken.score_db < expected.score_db - 2.0


NON_HEART = {
    "noise": noise_clip,
    "near_silence": lambda seed: noise_clip(seed, rms=2.0),
    "room_noise": room_noise_clip,
    "rubbing": rubbing_clip,
}


@pytest.mark.parametrize("name", sorted(NON_HEART))
@pytest.mark.parametrize("seed", [11, 12, 13])
def test_no_heart_sound_is_said_clearly(name: str, seed: int) -> None:
    quality = score_heart(NON_HEART[name](seed), RATE, SiteKind.S1_VALVE)
    assert not quality.heart_sound
    assert quality.reason.startswith("no heart sound")
    assert quality.score_db == NO_HEART_SOUND_DB
    assert not quality.good_enough
    assert quality.beats == ()
    if name == "rubbing":
        assert "rubbing" in quality.reason or "periodicity" in quality.reason


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_rubbing_over_heart_sounds_is_never_good(seed: int) -> None:
    heart = heart_clip(seed, 72.0, 20.0)
    clean = score_heart(heart.samples, RATE, SiteKind.S1_VALVE)
    rubbed = score_heart(rubbing_clip(seed, with_heart=heart), RATE, SiteKind.S1_VALVE)
    # Either no heart sound at all, or the broadband excess takes the score far below the need.
    assert not rubbed.good_enough
    assert rubbed.score_db < clean.score_db - 10.0


def test_silence_is_no_heart_sound() -> None:
    quality = score_clip(np.zeros(5 * RATE, np.int16), RATE, SiteKind.S2_VALVE)
    assert not quality.good_enough
    assert "silent" in quality.reason


def test_bad_input_is_refused() -> None:
    clip = heart_clip(1, 72.0, 20.0).samples
    with pytest.raises(ValueError, match="lung"):
        score_heart(clip, RATE, SiteKind.LUNG)
    with pytest.raises(ValueError, match="8 kHz"):
        score_heart(clip[::8], RATE / 8, SiteKind.S1_VALVE)
    with pytest.raises(ValueError, match="too short"):
        score_heart(clip[:1000], RATE, SiteKind.S1_VALVE)
