"""What each kind of site should sound like, and how good a clip it needs.

The valve areas are named after the sound they hear best: S1 (the closure of the mitral and
tricuspid valves) dominates at the mitral and tricuspid areas, S2 (aortic and pulmonary
closure) at the aortic and pulmonary areas. Other cardiac sites (Erb's point) hear both about
equally; lung sites hear breath sounds, scored differently (:mod:`processing.sound.lung`).
"""

from __future__ import annotations

from enum import StrEnum
from typing import TYPE_CHECKING, Final

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping


class SiteKind(StrEnum):
    """What a site should hear."""

    S1_VALVE = "s1_valve"
    """Mitral and tricuspid areas: S1 louder than S2."""
    S2_VALVE = "s2_valve"
    """Aortic and pulmonary areas: S2 louder than S1."""
    CARDIAC = "cardiac"
    """Other heart sites: S1 and S2, neither expected to dominate."""
    LUNG = "lung"
    """Breath sounds over at least one full breath."""


NEEDS_DB: Final[Mapping[SiteKind, float]] = {
    # A clinician hears S1 and S2 clearly when they stand ~10 dB over the gaps; the virtual
    # stethoscope gives 25 dB on a site and 19 dB 30 mm off it (its 6 dB radius), so 12 dB asks
    # for a landing within about 40 mm of the acoustic point.
    SiteKind.S1_VALVE: 12.0,
    SiteKind.S2_VALVE: 12.0,
    SiteKind.CARDIAC: 12.0,
    # Breath sounds are fainter and noisier than heart sounds: 6 dB over the end-expiratory
    # pause is enough to hear inspiration and expiration.
    SiteKind.LUNG: 6.0,
}
"""Score a clip must reach for its site to need no further search."""

_VALVES: Final[Mapping[str, SiteKind]] = {
    "mitral": SiteKind.S1_VALVE,
    "tricuspid": SiteKind.S1_VALVE,
    "aortic": SiteKind.S2_VALVE,
    "pulmonary": SiteKind.S2_VALVE,
}


def site_kind(name: str, groups: Iterable[str] = ()) -> SiteKind:
    """The kind of a map site from its name and groups (``formats.sitemap.Site``).

    Raises ``ValueError`` for a site that is neither in the ``cardiac`` nor the ``lung`` group
    and not a valve: there is nothing to expect from it.
    """
    if name in _VALVES:
        return _VALVES[name]
    group_set = set(groups)
    if "lung" in group_set:
        return SiteKind.LUNG
    if "cardiac" in group_set:
        return SiteKind.CARDIAC
    raise ValueError(
        f"site {name!r} (groups {sorted(group_set)}) is neither a valve nor in the cardiac or "
        "lung group: give it one of those groups in the site map to score its sound"
    )
