"""Sound quality of a stethoscope clip from the audio alone (``docs/sound-quality.md``).

Heart sites: the heart-band envelope (:mod:`.envelope`), its heart rate by autocorrelation, S1
and S2 beat by beat with a cyclic HMM (:mod:`.segmentation`), and a score combining SNR,
periodicity and the sound the valve should hear (:mod:`.heart`). Lung sites: breath-sound
modulation at the breathing rate (:mod:`.lung`). What each site kind expects and needs:
:mod:`.sites`. :func:`score_clip` picks the right one for a site kind.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from processing.sound.heart import HeartQuality, score_heart
from processing.sound.lung import LungQuality, score_lung
from processing.sound.sites import NEEDS_DB, SiteKind, site_kind

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt

__all__ = [
    "NEEDS_DB",
    "HeartQuality",
    "LungQuality",
    "SiteKind",
    "score_clip",
    "score_heart",
    "score_lung",
    "site_kind",
]


def score_clip(
    samples: npt.NDArray[np.int16] | npt.NDArray[np.float64],
    sample_rate_hz: float,
    kind: SiteKind,
) -> HeartQuality | LungQuality:
    """Score a site's clip as its kind needs: breath sounds for lungs, heart sounds otherwise."""
    if kind is SiteKind.LUNG:
        return score_lung(samples, sample_rate_hz)
    return score_heart(samples, sample_rate_hz, kind)
