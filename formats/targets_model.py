"""The landing targets as data: what ``targets.json`` holds, as frozen dataclasses.

The document, its JSON schema, writer and validating loader are in :mod:`formats.targets`
(which re-exports everything here); this module holds only the types, so that they stay small
and importable on their own.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Final

from formats.errors import AuscultError
from formats.session_folder import SESSION_FILE

if TYPE_CHECKING:
    import os

    from formats.geometry import Vector

LANDMARK_NAMES: Final = ("nipple_left", "nipple_right", "navel")
MAX_UNCERTAINTY_M: Final = 0.1
UNIT_TOLERANCE: Final = 1e-3
"""How far from 1 a unit vector's norm may be in a targets file."""


class TargetsError(AuscultError):
    """A targets document is missing, malformed, from a newer schema, or of another session."""


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


class ReviewCode(StrEnum):
    """The review codes this version writes (readers keep unknown codes as plain strings)."""

    LANDMARK_MISSING = "landmark_missing"
    """Fewer than three landmarks found: no site was placed."""
    LANDMARK_AMBIGUOUS = "landmark_ambiguous"
    """Another set of spots fits the landmark arrangement almost as well."""
    LANDMARK_SCATTER = "landmark_scatter"
    """The views disagree on a landmark by more than detection and registration explain."""
    GEOMETRY_ATYPICAL = "geometry_atypical"
    """The landmark distances are unusual for an adult."""
    SITE_MISSED = "site_missed"
    """The site's ray missed the reconstructed surface (the site is unplaced)."""
    SITE_UNCERTAIN = "site_uncertain"
    """The site's 95 % radius exceeds the review threshold."""
    SITE_STEEP = "site_steep"
    """The surface normal there tilts far from the body's anterior axis."""
    SITE_UNMEASURED = "site_unmeasured"
    """The surface there was interpolated over a hole, not measured."""
    REGISTRATION = "registration"
    """The registration stage flagged a problem (e.g. a suspect hand-eye calibration)."""


@dataclass(frozen=True, kw_only=True)
class ReviewReason:
    """Why something needs a person's look.

    Attributes
    ----------
    code : str
        Stable machine-readable code (``landmark_missing``, ``site_missed``, ...; the list is in
        ``docs/targets-format.md``; readers keep unknown codes as they are).
    message : str
        One sentence for people: what was found and what to do.
    subject : str
        The landmark or site concerned; empty for the session as a whole.

    """

    code: str
    message: str
    subject: str = ""

    def as_dict(self) -> dict[str, str]:
        """JSON-ready form."""
        return {"code": self.code, "subject": self.subject, "message": self.message}


@dataclass(frozen=True, kw_only=True, eq=False)
class TargetSite:
    """One placed auscultation site.

    Attributes
    ----------
    name : str
        Map site name (``aortic``, ``mitral``, ...).
    groups : tuple of str
        Map groups.
    up_mm, across_mm, tolerance_mm : float
        The map entry it was placed from.
    position : ndarray, shape (3,)
        Surface point, ``base``, metres.
    normal : ndarray, shape (3,)
        Outward unit surface normal there.
    approach : ndarray, shape (3,)
        Unit direction the stethoscope travels into the body (``-normal``).
    uncertainty_95_m : float
        Radius around ``position`` containing the true site with 95 % probability.
    uncertainty_components_m : dict
        The radius's parts (e.g. ``landmarks``, ``registration``, ``surface``), metres.
    landmarks : tuple of str
        Landmarks the site was placed from.
    method : str
        How it was placed (detector and projection).
    needs_review : bool
        Whether this site needs a look; ``review_reasons`` say why.
    review_reasons : tuple of ReviewReason
        Site-level reasons.
    normal_tilt_deg : float
        Angle between the normal and the body frame's anterior axis.

    """

    name: str
    groups: tuple[str, ...]
    up_mm: float
    across_mm: float
    tolerance_mm: float
    position: Vector
    normal: Vector
    approach: Vector
    uncertainty_95_m: float
    uncertainty_components_m: dict[str, float] = field(default_factory=dict)
    landmarks: tuple[str, ...] = LANDMARK_NAMES
    method: str = ""
    needs_review: bool = False
    review_reasons: tuple[ReviewReason, ...] = ()
    normal_tilt_deg: float = 0.0


@dataclass(frozen=True, kw_only=True)
class UnplacedSite:
    """A requested site that was not placed, and why."""

    name: str
    reason: ReviewReason


@dataclass(frozen=True, kw_only=True, eq=False)
class LandmarkSummary:
    """A landmark as the targets were placed from it (details in ``landmarks.json``)."""

    name: str
    position: Vector
    normal: Vector
    uncertainty_95_m: float
    views: tuple[int, ...]


@dataclass(frozen=True, kw_only=True, eq=False)
class TargetsDocument:
    """The whole ``targets.json``.

    Attributes
    ----------
    session_sha256 : str
        SHA-256 of ``session.mcap``.
    session_file : str
        Its name, relative to the session folder.
    session_id : str
        The recording's session id (from its metadata).
    sites : tuple of TargetSite
        Placed sites (empty when the landmarks were not found).
    unplaced : tuple of UnplacedSite
        Requested sites not placed.
    needs_review : bool
        True if anything here (session or site) needs review.
    review_reasons : tuple of ReviewReason
        Session-level reasons.
    landmarks : dict
        The landmarks used, by name (fewer than three when some were not found).
    body_frame : dict or None
        ``origin``, ``across``, ``up``, ``anterior`` (``base``), ``None`` without landmarks.
    site_map : dict
        The anatomical map used (``formats.sitemap.SiteMap.as_dict``).
    method : dict
        Detector, projection, uncertainty model and their parameters.
    inputs : dict
        Other files the targets depend on: ``{name: {"file": ..., "sha256": ...}}``.
    created_utc, software_version : str
        When and by what it was made.

    """

    session_sha256: str
    session_file: str = SESSION_FILE
    session_id: str = ""
    sites: tuple[TargetSite, ...] = ()
    unplaced: tuple[UnplacedSite, ...] = ()
    needs_review: bool = False
    review_reasons: tuple[ReviewReason, ...] = ()
    landmarks: dict[str, LandmarkSummary] = field(default_factory=dict)
    body_frame: dict[str, Vector] | None = None
    site_map: dict[str, object] = field(default_factory=dict)
    method: dict[str, object] = field(default_factory=dict)
    inputs: dict[str, dict[str, str]] = field(default_factory=dict)
    created_utc: str = ""
    software_version: str = ""

    def site(self, name: str) -> TargetSite:
        """The placed site called ``name``."""
        for s in self.sites:
            if s.name == name:
                return s
        placed = ", ".join(s.name for s in self.sites) or "none"
        raise TargetsError(f"no placed site {name!r}; placed: {placed}")

    @property
    def names(self) -> tuple[str, ...]:
        """Placed site names, in order."""
        return tuple(s.name for s in self.sites)
