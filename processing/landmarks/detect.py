"""The landmark stage: nipples and navel in 3-D from every view of a scan.

1. In every view, find dark spots (default :data:`Detector.BLOB`, or the paper's
   :data:`Detector.TEMPLATE`), lift each to 3-D with the view's depth and registered pose, and keep
   those of a landmark's size in millimetres (:mod:`~processing.landmarks.candidates`).
2. Group the same spot across views (:func:`~processing.landmarks.fusion.cluster_detections`).
   No single colour view has to show all three landmarks: a body off its marks or a long torso
   can put one outside a view even with the colour camera's long side along the body.
3. Choose the triple that fits the nipples-and-navel arrangement best
   (:mod:`~processing.landmarks.selection`) and label it.
4. Fuse each chosen spot's detections into one landmark with a covariance, rejecting outliers
   (:func:`~processing.landmarks.fusion.fuse_cluster`).

Missing, ambiguous or atypical landmarks come back as review reasons; a missing landmark is
never replaced by a guess.
"""

from __future__ import annotations

import logging
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from formats.progress import ProgressCallback, no_progress
from formats.targets import ReviewCode, ReviewReason
from processing.errors import ProcessingError
from processing.landmarks.candidates import CandidateParams, view_detections
from processing.landmarks.detector_kind import Detector
from processing.landmarks.fusion import Cluster, FusionParams, cluster_detections, fuse_cluster
from processing.landmarks.model import (
    Detection,
    Landmark,
    LandmarkEstimate,
    LandmarkResult,
    LandmarkView,
)
from processing.landmarks.selection import GeometryPrior, select_landmarks

if TYPE_CHECKING:
    from collections.abc import Sequence

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]

WORKERS = min(4, os.cpu_count() or 1)
"""Threads searching views in parallel."""
MAX_SCATTER_MM = 6.0
"""A fused landmark whose detections scatter more than this (RMS) is flagged: views disagree by
more than registration and detection explain (~2 mm), so something else was mixed in."""
ATYPICAL_SD = 3.0
"""A chosen arrangement further than this many SDs from a prior's mean is flagged atypical."""


@dataclass(frozen=True, kw_only=True)
class LandmarkParams:
    """Everything the landmark stage can be tuned with (defaults documented per part)."""

    detector: Detector = Detector.BLOB
    candidates: CandidateParams = field(default_factory=CandidateParams)
    fusion: FusionParams = field(default_factory=FusionParams)
    prior: GeometryPrior = field(default_factory=GeometryPrior)
    use_head_hint: bool = True
    """Take the scan's motion as a hint of where the head is: this rig's scans step across the
    body from the patient's right to their left (``rig.scan_poses``), so the head lies along
    ``outward x (last camera - first camera)``. Switch off for recordings made otherwise."""


MIN_SWEEP_M = 0.05
"""Cameras closer together than this show no direction across the body: no head hint."""


def view_axes(views: Sequence[LandmarkView]) -> tuple[FloatArray, FloatArray | None]:
    """``(outward, head)`` in ``base``: the views' mean ``-z`` colour axis, and the head hint.

    The head follows from the scan's sweep, not from how the images are rolled (which changed
    in 2026-12; sessions of either roll sweep from the patient's right to left): it is
    ``outward x (last camera centre - first)``, the body frame's ``y = z x x``. ``None`` when
    the cameras did not sweep (:data:`MIN_SWEEP_M`).
    """
    R = [v.T_base_color[:3, :3] for v in views]
    outward = -np.mean([r[:, 2] for r in R], axis=0)
    outward = outward / float(np.linalg.norm(outward))
    sweep = views[-1].T_base_color[:3, 3] - views[0].T_base_color[:3, 3]
    sweep = sweep - float(sweep @ outward) * outward
    if float(np.linalg.norm(sweep)) < MIN_SWEEP_M:
        return outward, None
    head = np.cross(outward, sweep)
    return outward, head / float(np.linalg.norm(head))


def _missing_reasons(
    clusters: list[Cluster], prior: GeometryPrior, head: FloatArray | None
) -> list[ReviewReason]:
    """Say what was found when no triple fits, and which landmark is most likely missing.

    Two spots side by side (their line within 30 degrees of square to the head direction, or
    any two when the head direction is unknown) spaced like nipples: the navel is missing. A
    spot with another one 100-360 mm towards the head: a nipple is missing.
    """
    lo, hi = prior.nipple_distance_limits_mm
    mlo, mhi = prior.midline_limits_mm
    side_by_side = stacked = 0
    spots = clusters[: prior.max_candidates]
    for i, a in enumerate(spots):
        for b in spots[i + 1 :]:
            d = b.centre - a.centre
            dist = 1e3 * float(np.linalg.norm(d))
            along = 0.0 if head is None else abs(float(d @ head)) * 1e3 / max(dist, 1e-9)
            if lo <= dist <= hi and along < 0.5:  # within 30 degrees of square to the head
                side_by_side += 1
            elif head is not None and along > 0.6 and mlo <= dist <= mhi:
                stacked += 1
    if not clusters:
        text, subject = "no landmark-like spot was found in any view", ""
    elif side_by_side:
        text = (
            f"{len(clusters)} spot(s) found and {side_by_side} pair(s) side by side like "
            "nipples, but no third spot where the navel should be (below the nipple midpoint, "
            "equidistant from both)"
        )
        subject = Landmark.NAVEL.value
    elif stacked:
        text = (
            f"{len(clusters)} spot(s) found but only one nipple: no second spot beside it at "
            f"{lo:g}-{hi:g} mm (it may lie outside every view; a higher scan shows more)"
        )
        subject = "nipples"
    else:
        text = f"{len(clusters)} spot(s) found but none in a nipples-and-navel arrangement"
        subject = ""
    return [
        ReviewReason(
            code=ReviewCode.LANDMARK_MISSING,
            subject=subject,
            message=(
                f"landmarks not found: {text}; no sites were placed. Check the overlays, mark "
                "the landmarks, or rescan"
            ),
        )
    ]


def _geometry_reasons(geometry: dict[str, float], prior: GeometryPrior) -> list[ReviewReason]:
    checks = (
        ("nipple distance", geometry["nipple_distance_mm"], *prior.nipple_distance_mm),
        ("nipple-midpoint-to-navel distance", geometry["midline_mm"], *prior.midline_mm),
    )
    out = []
    for what, value, mean, sd in checks:
        if abs(value - mean) > ATYPICAL_SD * sd:
            out.append(
                ReviewReason(
                    code=ReviewCode.GEOMETRY_ATYPICAL,
                    message=(
                        f"the {what} is {value:.0f} mm, unusual for an adult "
                        f"({mean:g} +- {sd:g} mm); check that the right spots were taken"
                    ),
                )
            )
    return out


def detect_landmarks(
    views: Sequence[LandmarkView],
    params: LandmarkParams | None = None,
    *,
    progress: ProgressCallback = no_progress,
) -> LandmarkResult:
    """Find, lift, fuse and label the three landmarks of a scan (see the module docstring).

    Raises
    ------
    ProcessingError
        If there are no views at all.

    """
    p = params or LandmarkParams()
    if not views:
        raise ProcessingError("no views to detect landmarks in; the session has no scan poses")
    detections: list[Detection] = []
    # Views are independent and OpenCV releases the GIL: two threads use both cores.
    with ThreadPoolExecutor(max_workers=WORKERS) as pool:
        futures = [pool.submit(view_detections, v, p.detector, p.candidates) for v in views]
        for i, fut in enumerate(futures):
            detections += fut.result()
            progress(i + 1, len(views))
    clusters = cluster_detections(detections, p.fusion)
    outward, head = view_axes(views)
    hint = head if p.use_head_hint else None
    selection = select_landmarks(clusters, outward=outward, head_hint=hint, prior=p.prior)
    searched = tuple(v.index for v in views)
    best = selection.best
    if best is None:
        reasons = _missing_reasons(clusters, p.prior, hint)
        logger.warning("%s", reasons[0].message)
        return LandmarkResult(
            estimates={},
            detections=tuple(detections),
            reasons=tuple(reasons),
            usable=False,
            method=p.detector,
            views=searched,
        )
    estimates: dict[Landmark, LandmarkEstimate] = {
        name: fuse_cluster(c, name, p.fusion) for name, c in best.clusters.items()
    }
    reasons = _geometry_reasons(best.geometry, p.prior)
    if selection.rival is not None:
        gap = best.log_score - selection.rival.log_score
        reasons.append(
            ReviewReason(
                code=ReviewCode.LANDMARK_AMBIGUOUS,
                message=(
                    "two different sets of spots fit the nipples-and-navel arrangement almost "
                    f"equally well (log-likelihood gap {gap:.1f} < "
                    f"{p.prior.ambiguity_margin:g}); the better one was used. Check the "
                    "overlays"
                ),
            )
        )
    for name, est in estimates.items():
        if est.scatter_mm > MAX_SCATTER_MM:
            reasons.append(
                ReviewReason(
                    code=ReviewCode.LANDMARK_SCATTER,
                    subject=name.value,
                    message=(
                        f"the views disagree on the {name.value.replace('_', ' ')} by "
                        f"{est.scatter_mm:.1f} mm RMS (> {MAX_SCATTER_MM:g} mm)"
                    ),
                )
            )
    return LandmarkResult(
        estimates=estimates,
        detections=tuple(detections),
        reasons=tuple(reasons),
        usable=True,
        method=p.detector,
        views=searched,
    )
