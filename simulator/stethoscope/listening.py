"""What the stethoscope's chest piece hears at one place and moment: the world's input to it.

The world (``simulator.world``) knows where the diaphragm touches the skin and the breathing
phase; :class:`simulator.anatomy.sources.SoundSources` turns the touch point into the level of
each sound there. The stethoscope model only mixes and renders them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from simulator.anatomy.sound import REFERENCE_CHEST_WALL_MM, relative_amplitude

REFERENCE_SOURCE_DEPTH_MM: Final = 15.0
"""Depth behind the inner chest wall of the one source of :meth:`Listening.at` (*chosen*: the
tricuspid's, between the apex's 5 mm and the aortic valve's 30 mm)."""
PEAK_FLOW_PER_S: Final = 1.2
"""Rate of the breathing waveform (0 at rest, 1 at inspiration) at which breath sounds are at
full level: about the peak of a quintic rise over 1.6 s (*chosen*)."""
EXPIRATION_LEVEL: Final = 0.5
"""Breath sounds while breathing out, relative to breathing in at the same flow (*chosen*:
vesicular sounds are softer and shorter in expiration)."""


@dataclass(frozen=True, kw_only=True)
class Listening:
    """Levels at the chest piece (amplitude factors; 1 = the reference body's best point).

    Attributes
    ----------
    s1_gain, s2_gain : float
        The first and second heart sound.
    breath_gain : float
        Breath sounds at full flow.
    breath_flow : float
        How much of that the breathing phase gives now, 0-1 (:func:`breath_flow`).

    """

    s1_gain: float = 0.0
    s2_gain: float = 0.0
    breath_gain: float = 0.0
    breath_flow: float = 0.0

    @classmethod
    def at(cls, distance_m: float) -> Listening:
        """A body-less stand-in: both heart sounds from one source ``distance_m`` away.

        For the device run on its own (``python -m simulator.stethoscope``) and device tests:
        the reference chest wall, a source :data:`REFERENCE_SOURCE_DEPTH_MM` behind it.
        """
        g = float(
            relative_amplitude(
                1000.0 * distance_m, REFERENCE_SOURCE_DEPTH_MM, REFERENCE_CHEST_WALL_MM
            )
        )
        return cls(s1_gain=g, s2_gain=g)


SILENT: Final = Listening()
"""Nothing to hear (the chest piece off the body, or no body)."""


def breath_flow(waveform_rate_per_s: float) -> float:
    """Share of full breath-sound level for the breathing waveform's rate of change."""
    level = min(1.0, abs(waveform_rate_per_s) / PEAK_FLOW_PER_S)
    return level if waveform_rate_per_s >= 0.0 else EXPIRATION_LEVEL * level
