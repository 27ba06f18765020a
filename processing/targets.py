"""From a landing outcome to the documents ``auscult process`` writes: targets and landmarks.

``targets.json`` (schema and loader in :mod:`formats.targets`, because replay and review read it
too) says where to put the stethoscope; ``landmarks.json`` (schema ``auscult-landmarks``, written
and read only by processing and the review page, specified in ``docs/targets-format.md``) says
what the landmark stage saw: every candidate of every view, which ones were fused, which rejected,
and the fused landmarks with their covariances. Review reasons are gathered here: the session is
``needs_review`` when any landmark or site reason exists or any site could not be placed.
"""

from __future__ import annotations

import datetime as dt
from typing import TYPE_CHECKING

import numpy as np

from formats.documents import LANDMARKS
from formats.session_folder import SESSION_FILE
from formats.targets import (
    LANDMARK_NAMES,
    LandmarkSummary,
    ReviewReason,
    TargetsDocument,
    TargetSite,
    UnplacedSite,
)
from processing.uncertainty import gaussian_radius

if TYPE_CHECKING:
    from collections.abc import Mapping

    from formats.sitemap import SiteMap
    from processing.landing.run import LandingOutcome
    from processing.landmarks.model import Detection, LandmarkEstimate


def _vec(v: object) -> list[float]:
    return [float(c) for c in np.asarray(v, dtype=np.float64).reshape(-1)]


def landmark_radius_m(est: LandmarkEstimate, coverage: float = 0.95) -> float:
    """95 % radius of a fused landmark's position."""
    return gaussian_radius(est.covariance, coverage, samples=20000, seed=0)


def _unique(reasons: list[ReviewReason]) -> tuple[ReviewReason, ...]:
    seen: dict[tuple[str, str, str], ReviewReason] = {}
    for r in reasons:
        seen.setdefault((r.code, r.subject, r.message), r)
    return tuple(seen.values())


def method_description(outcome: LandingOutcome) -> dict[str, object]:
    """The ``method`` object of ``targets.json``."""
    return {
        "landmarks": {
            "detector": outcome.landmarks.method.value,
            "lifting": "local depth plane per view, registered pose",
            "fusion": "robust cos^2-weighted mean across views",
            "selection": "geometric consistency of nipples and navel",
        },
        "projection": (
            "formats.sitemap.locate_sites on a height field of the reconstructed surface"
        ),
        "approach": "minus the surface normal",
        "uncertainty": {
            "model": "Monte Carlo over landmark covariances + registration + surface",
            "coverage": 0.95,
            "registration_sigma_m": outcome.registration_sigma_m,
        },
    }


def build_targets(
    outcome: LandingOutcome,
    *,
    site_map: SiteMap,
    session_sha256: str,
    session_id: str = "",
    session_file: str = SESSION_FILE,
    inputs: Mapping[str, dict[str, str]] | None = None,
    extra_reasons: tuple[ReviewReason, ...] = (),
    software_version: str = "",
) -> TargetsDocument:
    """The targets document of a landing outcome.

    ``extra_reasons`` are session-level reasons from earlier stages (e.g. registration's
    hand-eye warning).
    """
    lm = outcome.landmarks
    land = outcome.landing
    method = f"{lm.method.value} landmarks; formats.sitemap projection on the reconstruction"
    sites = tuple(
        TargetSite(
            name=p.site.name,
            groups=p.site.groups,
            up_mm=p.site.up_mm,
            across_mm=p.site.across_mm,
            tolerance_mm=p.site.tolerance_mm,
            position=p.position,
            normal=p.normal,
            approach=p.approach,
            uncertainty_95_m=p.uncertainty.radius_m,
            uncertainty_components_m=dict(p.uncertainty.components_m),
            landmarks=LANDMARK_NAMES,
            method=method,
            needs_review=bool(p.reasons),
            review_reasons=p.reasons,
            normal_tilt_deg=p.normal_tilt_deg,
        )
        for p in land.placed
    )
    unplaced = tuple(UnplacedSite(name=s.name, reason=r) for s, r in land.unplaced)
    session_reasons = _unique([*extra_reasons, *lm.reasons, *land.reasons])
    needs_review = bool(session_reasons) or bool(unplaced) or any(s.needs_review for s in sites)
    frame = land.frame
    return TargetsDocument(
        session_sha256=session_sha256,
        session_file=session_file,
        session_id=session_id,
        sites=sites,
        unplaced=unplaced,
        needs_review=needs_review,
        review_reasons=session_reasons,
        landmarks={
            name.value: LandmarkSummary(
                name=name.value,
                position=e.position,
                normal=e.normal,
                uncertainty_95_m=landmark_radius_m(e),
                views=e.views,
            )
            for name, e in lm.estimates.items()
        },
        body_frame=None
        if frame is None
        else {
            "origin": frame.origin,
            "across": frame.across,
            "up": frame.up,
            "anterior": frame.anterior,
        },
        site_map=site_map.as_dict(),
        method=method_description(outcome),
        inputs=dict(inputs or {}),
        created_utc=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        software_version=software_version,
    )


def _detection(d: Detection) -> dict[str, object]:
    return {
        "view": d.view,
        "u": round(d.u, 2),
        "v": round(d.v, 2),
        "radius_px": round(d.radius_px, 2),
        "radius_mm": round(d.radius_mm, 2),
        "score": round(d.score, 4),
        "roundness": round(d.roundness, 3),
        "cos_incidence": round(d.cos_incidence, 3),
        "position": _vec(d.position),
        "normal": _vec(d.normal),
        "method": d.method.value,
        "hole": d.hole,
    }


def landmarks_document(outcome: LandingOutcome, *, session_sha256: str) -> dict[str, object]:
    """The ``landmarks.json`` document (schema ``auscult-landmarks`` 1.0)."""
    lm = outcome.landmarks
    return {
        **LANDMARKS.header(),
        "frame": "base",
        "units": "m",
        "session_sha256": session_sha256,
        "detector": lm.method.value,
        "views": list(lm.views),
        "usable": lm.usable,
        "needs_review": lm.needs_review,
        "review_reasons": [r.as_dict() for r in lm.reasons],
        "landmarks": {
            name.value: {
                "position": _vec(e.position),
                "normal": _vec(e.normal),
                "covariance_m2": [_vec(row) for row in e.covariance],
                "uncertainty_95_m": landmark_radius_m(e),
                "scatter_mm": e.scatter_mm,
                "radius_mm": e.radius_mm,
                "views": list(e.views),
                "used": [_detection(d) for d in e.used],
                "rejected": [_detection(d) for d in e.rejected],
            }
            for name, e in lm.estimates.items()
        },
        "detections": [_detection(d) for d in lm.detections],
    }
