"""Landing for one scan in memory: landmarks, surface, sites — no files.

:func:`land` is what the session stage (:mod:`processing.landing.stage`), the tests and the
benchmark all call: views with their registered poses and the reconstructed cloud in, the
landmark result, the surface and the placed sites out.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from formats.progress import ProgressCallback, no_progress
from processing.landing.sites import LandingParams, LandingResult, place_sites
from processing.landing.surface import HeightFieldSurface
from processing.landmarks.detect import LandmarkParams, detect_landmarks, view_axes

if TYPE_CHECKING:
    from collections.abc import Sequence

    import numpy as np
    import numpy.typing as npt

    from formats.sitemap import SiteMap
    from processing.landmarks.model import LandmarkResult, LandmarkView

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class LandingOutcome:
    """Everything the landing of one scan produced."""

    landmarks: LandmarkResult
    landing: LandingResult
    surface: HeightFieldSurface
    outward: npt.NDArray[np.float64]
    registration_sigma_m: float
    timings_s: dict[str, float] = field(default_factory=dict)


def land(
    views: Sequence[LandmarkView],
    surface_points: npt.ArrayLike,
    site_map: SiteMap,
    *,
    registration_sigma_m: float,
    rest_phase_known: bool = True,
    landmark_params: LandmarkParams | None = None,
    landing_params: LandingParams | None = None,
    progress: ProgressCallback = no_progress,
) -> LandingOutcome:
    """Detect the landmarks in ``views`` and place ``site_map``'s sites on the cloud.

    Parameters
    ----------
    views : sequence of LandmarkView
        Every scan view with its registered pose.
    surface_points : array_like, shape (N, 3)
        The reconstructed cloud in ``base`` (registration's merged cloud).
    site_map : SiteMap
        The sites to place (already selected).
    registration_sigma_m : float
        Per-axis SD of the reconstruction's pose error, for the uncertainty.
    rest_phase_known : bool
        Whether the views show the end of expiration (see :func:`place_sites`).
    landmark_params, landing_params : optional
        Stage parameters.
    progress : ProgressCallback
        Called as views are searched and when the sites are placed.

    """
    total = len(views) + 1
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    landmarks = detect_landmarks(
        views, landmark_params, progress=lambda done, _n: progress(done, total)
    )
    timings["landmarks"] = time.perf_counter() - t0
    outward, _ = view_axes(views)
    t1 = time.perf_counter()
    surface = HeightFieldSurface(surface_points, outward)
    timings["surface"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    landing = place_sites(
        landmarks,
        site_map,
        surface,
        outward=outward,
        registration_sigma_m=registration_sigma_m,
        rest_phase_known=rest_phase_known,
        params=landing_params,
    )
    timings["sites"] = time.perf_counter() - t2
    progress(total, total)
    logger.info(
        "landing: %s (landmarks %.2f s, surface %.2f s, sites %.2f s)",
        "usable" if landmarks.usable else "landmarks missing",
        timings["landmarks"],
        timings["surface"],
        timings["sites"],
    )
    return LandingOutcome(
        landmarks=landmarks,
        landing=landing,
        surface=surface,
        outward=outward,
        registration_sigma_m=registration_sigma_m,
        timings_s=timings,
    )
