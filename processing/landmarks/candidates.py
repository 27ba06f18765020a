"""Landmark candidates of one view: dark spots found in the colour image, lifted to 3-D.

Either detector (:mod:`~processing.landmarks.blobs`, the default, or the paper's
:mod:`~processing.landmarks.template`) proposes spots in pixels; each is then lifted onto the
view's own depth (:mod:`~processing.landmarks.lifting`), moved to ``base`` with the view's
registered pose, and kept only if its size **in millimetres** fits a landmark: from a 6 mm
navel or sticker radius down to about 3 mm, up to a 30 mm areola. Sizes in pixels cannot
tell a sticker from a mole or a shadow, because the scale changes with the camera's height and
the viewing angle; millimetres can.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from formats.geometry import transform_points
from processing.landmarks.blobs import WORK_SCALE, Blob, find_blobs
from processing.landmarks.darkness import darkness_map
from processing.landmarks.detector_kind import Detector
from processing.landmarks.lifting import DepthInColor
from processing.landmarks.model import Detection, LandmarkView
from processing.landmarks.template import match_templates

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class CandidateParams:
    """Parameters of the per-view search (defaults: see each field's comment).

    Attributes
    ----------
    min_radius_mm, max_radius_mm : float
        Physical size window of a landmark spot: the smallest generated navel dip is 6 mm in
        radius and appears as ~4 mm of shading seen obliquely; the largest areola is 22 mm.
    closing_radius_mm : float
        Background scale of the darkness map: larger than any landmark.
    min_cos_incidence : float
        Spots seen more obliquely than this (about 72 degrees) are not lifted: foreshortening
        and the chest's own shading bias their centre by several millimetres.
    max_per_view : int
        Candidates kept per view (the strongest).

    """

    min_radius_mm: float = 2.5
    max_radius_mm: float = 30.0
    closing_radius_mm: float = 32.0
    min_cos_incidence: float = 0.3
    max_per_view: int = 12


def search_radii_px(fx: float, depth_m: float, params: CandidateParams) -> tuple[float, ...]:
    """Blob radii to search (pixels at the blob search's resolution) for one view.

    From ``min_radius_mm`` seen from 25 % farther than the view's median depth to
    ``max_radius_mm`` seen from 20 % nearer (the chest's relief and the outer views' tilt put
    landmarks within that range), in steps of 32 % (a blob answers within about +-20 % of its
    scale, so neighbouring scales overlap).
    """
    lo = max(2.5, params.min_radius_mm * fx / (1000.0 * 1.25 * depth_m) * WORK_SCALE)
    hi = params.max_radius_mm * fx / (1000.0 * 0.8 * depth_m) * WORK_SCALE
    n = max(2, math.ceil(math.log(hi / lo) / math.log(1.32)) + 1)
    return tuple(float(r) for r in np.geomspace(lo, hi, n))


def _spots(
    view: LandmarkView, lifter: DepthInColor, detector: Detector, params: CandidateParams
) -> list[Blob]:
    c = view.camera.color
    z = lifter.median_depth_m if np.isfinite(lifter.median_depth_m) else 0.3
    px_per_mm = c.fx / (1000.0 * z)
    small_shape = (round(c.height * WORK_SCALE), round(c.width * WORK_SCALE))
    # Fill sticker holes in the depth coverage: a 15 mm sticker radius, in blob-grid pixels.
    mask = lifter.coverage(small_shape, fill_radius_px=15.0 * px_per_mm * WORK_SCALE)
    radii = search_radii_px(c.fx, z, params)
    if detector is Detector.TEMPLATE:
        return match_templates(
            view.color_bgr, mask=mask, radii_px=radii, max_blobs=3 * params.max_per_view
        )
    dark = darkness_map(view.color_bgr, closing_radius_px=params.closing_radius_mm * px_per_mm)
    return find_blobs(dark, mask=mask, radii_px=radii, max_blobs=3 * params.max_per_view)


def view_detections(
    view: LandmarkView,
    detector: Detector = Detector.BLOB,
    params: CandidateParams | None = None,
) -> list[Detection]:
    """The landmark candidates of one view, strongest first."""
    p = params or CandidateParams()
    lifter = DepthInColor(view.depth_m, view.camera)
    if not np.isfinite(lifter.median_depth_m):
        logger.warning(
            "view %d (%s): no depth at all; no landmarks from it", view.index, view.label
        )
        return []
    T = view.T_base_color
    fx = view.camera.color.fx
    out: list[Detection] = []
    for spot in _spots(view, lifter, detector, p):
        lifted = lifter.lift_spot(spot.u, spot.v, spot_radius_px=spot.radius_px)
        if lifted is None or lifted.cos_incidence < p.min_cos_incidence:
            continue
        radius_mm = 1e3 * spot.radius_px * float(lifted.point[2]) / fx
        if not p.min_radius_mm <= radius_mm <= p.max_radius_mm:
            continue
        out.append(
            Detection(
                view=view.index,
                u=spot.u,
                v=spot.v,
                radius_px=spot.radius_px,
                radius_mm=radius_mm,
                score=spot.response * spot.roundness,
                roundness=spot.roundness,
                position=transform_points(T, lifted.point)[0],
                normal=T[:3, :3] @ lifted.normal,
                cos_incidence=lifted.cos_incidence,
                method=detector,
                hole=lifted.hole,
            )
        )
        if len(out) >= p.max_per_view:
            break
    logger.debug("view %d: %d landmark candidates", view.index, len(out))
    return out
