"""The body's sound sources and what they give at the chest piece (heart sounds, breath sounds).

S1 is the closure of the mitral and tricuspid valves, S2 of the aortic and pulmonary valves:
each valve is a source under its acoustic site, with its own depth and chest wall
(:mod:`simulator.anatomy.sites`), and the level at a skin point is the sum of its sources by the
sound law (:func:`simulator.anatomy.sound.relative_amplitude`). So S1 is loudest over the
mitral and tricuspid points and S2 over the aortic and pulmonary points, as observed ("S1 at the
apex in most; S2 usually at the pulmonic area, rarely the aortic"), and both fall with the chest
wall's thickness. Breath sounds come the same way from the six anterior lung zones.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np
import numpy.typing as npt

from simulator.anatomy.sound import relative_amplitude
from simulator.stethoscope.listening import Listening, breath_flow

if TYPE_CHECKING:
    from collections.abc import Sequence

    from simulator.anatomy.sites import AcousticSite

FloatArray = npt.NDArray[np.float64]

VALVE_LEVELS: Final = {
    "mitral": (1.0, 0.0),
    "tricuspid": (0.6, 0.0),
    "pulmonary": (0.0, 1.0),
    "aortic": (0.0, 0.8),
}
"""(S1, S2) source strength per valve (*chosen*: S1 strongest at the apex, S2 at the pulmonic
area, then the aortic; the tricuspid's S1 softer than the mitral's)."""
LUNG_PREFIX: Final = "lung_"
"""Acoustic sites whose names start so are breath-sound sources (strength 1)."""


@dataclass(frozen=True, kw_only=True)
class SoundSources:
    """Per acoustic site: (S1, S2, breath) strength, source depth and chest wall.

    ``weights`` has shape (S, 3) in the order of the acoustic sites it was made from.
    """

    weights: FloatArray
    source_depth_mm: FloatArray
    chest_wall_mm: FloatArray

    @classmethod
    def of(cls, sites: Sequence[AcousticSite]) -> SoundSources:
        """The sources under a body's acoustic sites."""
        weights = np.array(
            [
                (*VALVE_LEVELS.get(s.name, (0.0, 0.0)), float(s.name.startswith(LUNG_PREFIX)))
                for s in sites
            ],
            dtype=np.float64,
        ).reshape(-1, 3)
        return cls(
            weights=weights,
            source_depth_mm=np.array([s.source_depth_mm for s in sites], dtype=np.float64),
            chest_wall_mm=np.array([s.chest_wall_mm for s in sites], dtype=np.float64),
        )

    def listening(self, distances_m: FloatArray, waveform_rate_per_s: float) -> Listening:
        """What a chest piece hears at these distances (S,) from each acoustic site."""
        amplitude = relative_amplitude(
            1000.0 * np.asarray(distances_m), self.source_depth_mm, self.chest_wall_mm
        )
        s1, s2, breath = (amplitude @ self.weights).tolist()
        return Listening(
            s1_gain=float(s1),
            s2_gain=float(s2),
            breath_gain=float(breath),
            breath_flow=breath_flow(waveform_rate_per_s),
        )
