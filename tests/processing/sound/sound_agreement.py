"""Agreement of the heart score's SNR with the generator's true in-band SNR over many clips.

Run ``python tests/processing/sound/sound_agreement.py [N]`` (from the repository root, with it
on ``PYTHONPATH``) for the figures in ``docs/sound-quality.md``; ``test_sound_agreement.py``
checks a smaller sample. The lead may wire :func:`measure_agreement` into ``auscult bench``.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from sound_clips import RATE, heart_clip, noise_clip, room_noise_clip, rubbing_clip

from processing.sound import SiteKind, score_heart
from rig.stethoscope.quality import estimate_snr_db


@dataclass(frozen=True)
class Agreement:
    clips: int
    pearson: float
    median_abs_error_db: float
    p90_abs_error_db: float
    baseline_pearson: float
    baseline_median_abs_error_db: float
    """The same for ``rig.stethoscope.quality.estimate_snr_db`` (percentile noise floor)."""
    heart_sound_share: float
    """Share of clips with a true SNR of at least 0 dB that are found to hold a heart sound."""
    no_heart_sound_share: float
    """Share of the noise, no-contact and rubbing clips scored as no heart sound."""


def measure_agreement(n: int = 200, seed: int = 0) -> Agreement:
    """Score ``n`` seeded clips (50-130 bpm, true SNR -5 to 25 dB) and as many non-heart clips."""
    rng = np.random.default_rng(seed)
    truth, ours, baseline, found = [], [], [], []
    for i in range(n):
        bpm = float(rng.uniform(50.0, 130.0))
        snr = float(rng.uniform(-5.0, 25.0))
        clip = heart_clip(seed * 100_000 + i, bpm, snr)
        quality = score_heart(clip.samples, RATE, SiteKind.CARDIAC)
        truth.append(snr)
        ours.append(quality.snr_db)
        baseline.append(estimate_snr_db(clip.samples, RATE))
        if snr >= 0.0:
            found.append(quality.heart_sound)
    others = [
        make(seed * 100_000 + i)
        for i in range(max(1, n // 10))
        for make in (noise_clip, room_noise_clip, rubbing_clip)
    ]
    rejected = [not score_heart(x, RATE, SiteKind.CARDIAC).heart_sound for x in others]
    t, o, b = np.array(truth), np.array(ours), np.array(baseline)
    return Agreement(
        clips=n,
        pearson=float(np.corrcoef(t, o)[0, 1]),
        median_abs_error_db=float(np.median(np.abs(o - t))),
        p90_abs_error_db=float(np.percentile(np.abs(o - t), 90)),
        baseline_pearson=float(np.corrcoef(t, b)[0, 1]),
        baseline_median_abs_error_db=float(np.median(np.abs(b - t))),
        heart_sound_share=float(np.mean(found)),
        no_heart_sound_share=float(np.mean(rejected)),
    )


if __name__ == "__main__":
    print(measure_agreement(int(sys.argv[1]) if len(sys.argv) > 1 else 200))
