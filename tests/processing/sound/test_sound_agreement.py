"""The heart score's SNR agrees with the generator's true in-band SNR (sampled)."""

from sound_agreement import measure_agreement


def test_snr_component_agrees_with_the_truth() -> None:
    agreement = measure_agreement(n=30, seed=1)
    # docs/sound-quality.md gives the 200-clip figures; 30 clips leave a margin for sampling.
    assert agreement.pearson > 0.97
    assert agreement.median_abs_error_db < 1.0
    assert agreement.heart_sound_share > 0.9
    assert agreement.no_heart_sound_share == 1.0
