"""The plan under review: each site as the clinician has it now, and what was changed.

:class:`ReviewPlan` starts from a targets document, every placed site enabled at
:data:`DEFAULT_FORCE_N` (``auscult approve``'s default, capped at the rig's limit), and keeps
the clinician's changes in memory; nothing is written until a decision
(:mod:`review.decision`). Every change bumps :attr:`ReviewPlan.version`, which the page
sends back with its decision, so a decision always concerns the plan the page showed.

:meth:`ReviewPlan.edits` gives the *net* changes (a site dragged away and back is no edit) as
:class:`replay.approval.Edit` entries, original -> new with the reason, and
:meth:`ReviewPlan.problems` every reason an approval would be refused now. Review flags follow
the site: a moved site loses the flags that described its old place (steep, unmeasured) and is
checked again at the new one with the landing stage's thresholds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from formats.targets import ReviewCode, ReviewReason
from processing.landing.sites import LandingParams
from replay.approval import Edit
from review.errors import EditRefusedError

if TYPE_CHECKING:
    from collections.abc import Callable

    from formats.geometry import Vector
    from formats.targets import TargetsDocument, TargetSite
    from review.reprojection import Placement

DEFAULT_FORCE_N: Final = 5.0
"""Contact force a site starts with (as ``auscult approve --force-n``; the paper used 5 N)."""
MAX_REASON_CHARS: Final = 500
POSITIONAL_CODES: Final = frozenset({ReviewCode.SITE_STEEP, ReviewCode.SITE_UNMEASURED})
"""Flags that describe a site's place on the surface: re-evaluated when it moves."""
_THRESHOLDS: Final = LandingParams()


def _vec(v: Vector) -> list[float]:
    return [float(x) for x in np.asarray(v, dtype=np.float64)]


@dataclass(kw_only=True, eq=False)
class SiteState:
    """One site as the clinician has it now (mutable; owned by :class:`ReviewPlan`)."""

    original: TargetSite
    position: Vector
    normal: Vector
    up_mm: float
    across_mm: float
    tilt_deg: float
    measured_fraction: float | None = None
    """Of the new place (``None`` while unmoved: processing judged the original)."""
    moved_by: str = ""
    """How it was moved last (``drag in view 2``, ``nudge``), empty while unmoved."""
    enabled: bool = True
    force_n: float = DEFAULT_FORCE_N
    reason: str = ""
    acknowledged: bool = False
    """The clinician has looked at this site's review flags."""

    @property
    def name(self) -> str:
        """Site name."""
        return self.original.name

    @property
    def moved(self) -> bool:
        """Whether it stands elsewhere than in the targets under review."""
        return bool(np.any(self.position != self.original.position))

    @property
    def moved_mm(self) -> float:
        """Distance from the original position, mm."""
        return 1e3 * float(np.linalg.norm(self.position - self.original.position))

    def review_reasons(self) -> tuple[ReviewReason, ...]:
        """The flags that apply where the site stands now."""
        if not self.moved:
            return self.original.review_reasons
        kept = [r for r in self.original.review_reasons if r.code not in POSITIONAL_CODES]
        if self.tilt_deg > _THRESHOLDS.max_tilt_deg:
            kept.append(
                ReviewReason(
                    code=ReviewCode.SITE_STEEP,
                    subject=self.name,
                    message=(
                        f"the surface at the moved site tilts {self.tilt_deg:.0f} degrees from "
                        f"the body's anterior axis (> {_THRESHOLDS.max_tilt_deg:g})"
                    ),
                )
            )
        measured = self.measured_fraction
        if measured is not None and measured < _THRESHOLDS.min_measured_fraction:
            kept.append(
                ReviewReason(
                    code=ReviewCode.SITE_UNMEASURED,
                    subject=self.name,
                    message=(
                        f"only {measured:.0%} of the surface within 5 mm of the moved site was "
                        "measured; the rest is interpolated over a hole in the scan"
                    ),
                )
            )
        return tuple(kept)


@dataclass(kw_only=True, eq=False)
class ReviewPlan:
    """Every site of a targets document with the clinician's changes (see the module docstring).

    Parameters
    ----------
    targets : TargetsDocument
        The targets under review.
    max_force_n : float
        The rig's largest site force (``[safety] max_site_force_n``).

    """

    targets: TargetsDocument
    max_force_n: float
    sites: dict[str, SiteState] = field(init=False)
    acknowledged_session: set[int] = field(init=False, default_factory=set)
    """Indices into ``targets.review_reasons`` the clinician has acknowledged."""
    version: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.default_force_n = min(DEFAULT_FORCE_N, self.max_force_n)
        self.sites = {
            s.name: SiteState(
                original=s,
                position=np.array(s.position, dtype=np.float64),
                normal=np.array(s.normal, dtype=np.float64),
                up_mm=s.up_mm,
                across_mm=s.across_mm,
                tilt_deg=s.normal_tilt_deg,
                force_n=self.default_force_n,
            )
            for s in self.targets.sites
        }

    def site(self, name: str) -> SiteState:
        """The site called ``name``."""
        try:
            return self.sites[name]
        except KeyError:
            raise EditRefusedError(
                f"there is no placed site {name!r}; sites: {', '.join(self.sites) or 'none'}"
            ) from None

    # --- changes ---------------------------------------------------------------------------

    def _changed(self) -> int:
        self.version += 1
        return self.version

    def set_enabled(self, name: str, enabled: bool) -> None:
        """Include the site in the plan or leave it out."""
        self.site(name).enabled = bool(enabled)
        self._changed()

    def set_force(self, name: str, force_n: float) -> None:
        """Set the contact force; refused outside ``(0, max_force_n]``."""
        if isinstance(force_n, bool) or not (
            isinstance(force_n, int | float) and math.isfinite(force_n)
        ):
            raise EditRefusedError(f"{name}: force {force_n!r} is not a number of newtons")
        if not 0.0 < force_n <= self.max_force_n:
            raise EditRefusedError(
                f"{name}: {force_n:g} N is outside the rig's limit (0, {self.max_force_n:g}] N; "
                "choose a force within it"
            )
        self.site(name).force_n = float(force_n)
        self._changed()

    def set_reason(self, name: str, reason: str) -> None:
        """Why the site was changed (kept with each of its edits)."""
        if len(reason) > MAX_REASON_CHARS:
            raise EditRefusedError(f"{name}: keep the reason under {MAX_REASON_CHARS} characters")
        self.site(name).reason = reason.strip()
        self._changed()

    def acknowledge(self, name: str, acknowledged: bool) -> None:
        """Record that the clinician has (or has not) looked at the site's flags."""
        self.site(name).acknowledged = bool(acknowledged)
        self._changed()

    def acknowledge_session(self, index: int, acknowledged: bool) -> None:
        """The same for session-level review reason ``index``."""
        if not 0 <= index < len(self.targets.review_reasons):
            raise EditRefusedError(f"there is no session review reason {index}")
        if acknowledged:
            self.acknowledged_session.add(index)
        else:
            self.acknowledged_session.discard(index)
        self._changed()

    def move(self, name: str, placement: Placement, how: str) -> None:
        """Put the site where ``placement`` says (a nudge or a drag, described by ``how``)."""
        s = self.site(name)
        s.position = np.array(placement.position, dtype=np.float64)
        s.normal = np.array(placement.normal, dtype=np.float64)
        s.up_mm, s.across_mm = placement.up_mm, placement.across_mm
        s.tilt_deg = placement.tilt_deg
        s.measured_fraction = placement.measured_fraction
        s.moved_by = how
        s.acknowledged = False  # new place, new look
        self._changed()

    def reset(self, name: str) -> None:
        """Back to the site as the targets have it (force, flags and reason too)."""
        s = self.site(name)
        self.sites[name] = SiteState(
            original=s.original,
            position=np.array(s.original.position, dtype=np.float64),
            normal=np.array(s.original.normal, dtype=np.float64),
            up_mm=s.original.up_mm,
            across_mm=s.original.across_mm,
            tilt_deg=s.original.normal_tilt_deg,
            force_n=self.default_force_n,
        )
        self._changed()

    # --- what the decision needs -----------------------------------------------------------

    @property
    def enabled(self) -> tuple[SiteState, ...]:
        """Sites in the plan, in targets order."""
        return tuple(s for s in self.sites.values() if s.enabled)

    @property
    def moved(self) -> tuple[SiteState, ...]:
        """Sites standing elsewhere than in the targets (enabled or not)."""
        return tuple(s for s in self.sites.values() if s.moved)

    def edits(self) -> list[Edit]:
        """Net changes against the targets, each original -> new with its reason."""
        out: list[Edit] = []
        for i, r in enumerate(self.targets.review_reasons):
            if i in self.acknowledged_session:
                out.append(_acknowledgement("", r.message))
        for s in self.sites.values():
            out += self._site_edits(s)
        return out

    def _site_edits(self, s: SiteState) -> list[Edit]:
        def edit(field: str, original: Any, new: Any, reason: str) -> Edit:
            return Edit(site=s.name, field=field, original=original, new=new, reason=reason)

        if not s.enabled:
            return [edit("enabled", True, False, s.reason or "not selected for this examination")]
        out = []
        if s.moved:
            o = s.original
            out += [
                edit("position", _vec(o.position), _vec(s.position), s.reason),
                edit("normal", _vec(o.normal), _vec(s.normal), s.reason),
                edit(
                    "offsets_mm",
                    {"up": o.up_mm, "across": o.across_mm},
                    {"up": round(s.up_mm, 2), "across": round(s.across_mm, 2)},
                    f"{s.reason} ({s.moved_by}, {s.moved_mm:.1f} mm)",
                ),
            ]
        if s.force_n != self.default_force_n:
            reason = s.reason or "set on the review page"
            out.append(edit("force_n", self.default_force_n, s.force_n, reason))
        flags = s.review_reasons()
        if flags and s.acknowledged:
            out.append(_acknowledgement(s.name, "; ".join(r.message for r in flags)))
        return out

    def problems(self, off_surface: Callable[[Vector], str | None]) -> list[str]:
        """Every reason an approval of the plan as it stands would be refused.

        ``off_surface(position)`` says why a position is not on the body's reconstructed
        surface (:meth:`review.reprojection.BodySurface.problem`), or ``None``.
        """
        chosen = self.enabled
        if not chosen:
            return ["no site is selected: enable at least one, or reject the plan"]
        out = []
        for i, r in enumerate(self.targets.review_reasons):
            if i not in self.acknowledged_session:
                out.append(f"the session needs review ({r.message}): tick that you have seen it")
        for s in chosen:
            if not 0.0 < s.force_n <= self.max_force_n:
                out.append(
                    f"{s.name}: {s.force_n:g} N is above the rig's limit {self.max_force_n:g} N"
                )
            if s.moved and not s.reason:
                out.append(f"{s.name} was moved: say why (the reason is recorded)")
            flags = s.review_reasons()
            if flags and not s.acknowledged:
                text = "; ".join(r.message for r in flags)
                out.append(f"{s.name} needs review ({text}): tick that you have looked at it")
            why = off_surface(s.position)
            if why is not None:
                out.append(f"{s.name} is off the body's reconstructed surface: {why}")
        return out


def _acknowledgement(site: str, message: str) -> Edit:
    return Edit(
        site=site,
        field="needs_review",
        original=True,
        new=False,
        reason=f"acknowledged on the review page: {message}",
    )
