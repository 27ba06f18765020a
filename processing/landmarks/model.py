"""The data that crosses the landmark stage's boundary: its input views and its results.

Inputs are :class:`LandmarkView` (one colour image, the depth image of the same scan pose, the
camera model and the *registered* pose of the depth sensor), whatever produced them: the session
loader, or tests and benchmarks rendering with the virtual L515. Results are per-view
:class:`Detection` s (a blob lifted to 3-D), the :class:`LandmarkEstimate` fused across views for
each of the three landmarks, and the :class:`LandmarkResult` that says whether the set is usable
and, if not, why (``needs_review`` with :class:`ReviewReason` s). Nothing here is ever invented:
a landmark that was not found is absent from ``estimates`` and named in the reasons.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from formats.geometry import Matrix, Vector, check_transform, invert
from processing.errors import ProcessingError
from processing.landmarks.detector_kind import Detector

if TYPE_CHECKING:
    from formats.camera import CameraModel
    from formats.targets import ReviewReason


class Landmark(StrEnum):
    """The three landmarks of the anatomical map (``formats.sitemap``), named as there."""

    NIPPLE_LEFT = "nipple_left"
    NIPPLE_RIGHT = "nipple_right"
    NAVEL = "navel"


@dataclass(frozen=True, kw_only=True, eq=False)
class LandmarkView:
    """One scan pose as the landmark stage sees it.

    Attributes
    ----------
    index : int
        Scan pose index.
    label : str
        Human-readable name of the pose.
    color_bgr : ndarray, shape (Hc, Wc, 3), uint8
        A colour image taken at the pose, ideally at the same breathing phase as ``depth_m``.
    depth_m : ndarray, shape (H, W)
        Depth along the depth sensor's optical axis, metres; NaN (or 0) where nothing returned.
    camera : CameraModel
        Intrinsics of both sensors and the depth-to-colour extrinsic.
    T_base_depth : ndarray, shape (4, 4)
        Pose of ``camera_depth_optical_frame`` in ``base``: the registered pose when
        registration ran, the kinematic chain otherwise.

    """

    index: int
    label: str
    color_bgr: npt.NDArray[np.uint8]
    depth_m: npt.NDArray[np.floating]
    camera: CameraModel
    T_base_depth: Matrix

    def __post_init__(self) -> None:
        c, d = self.camera.color, self.camera.depth
        if self.color_bgr.shape != (c.height, c.width, 3):
            raise ProcessingError(
                f"view {self.index}: colour image is {self.color_bgr.shape} but the colour "
                f"intrinsics say {c.height}x{c.width}x3; the session's camera_info does not "
                "match its frames"
            )
        if self.depth_m.shape != (d.height, d.width):
            raise ProcessingError(
                f"view {self.index}: depth image is {self.depth_m.shape} but the depth "
                f"intrinsics say {d.height}x{d.width}"
            )
        object.__setattr__(
            self, "T_base_depth", check_transform(self.T_base_depth, name="T_base_depth")
        )

    @property
    def T_base_color(self) -> Matrix:
        """Pose of the colour optical frame in ``base``."""
        return self.T_base_depth @ invert(self.camera.depth_to_color.T_color_depth)


@dataclass(frozen=True, kw_only=True)
class Detection:
    """A landmark candidate of one view, lifted to 3-D.

    Attributes
    ----------
    view : int
        The view's index.
    u, v : float
        Centre in the colour image, pixels.
    radius_px, radius_mm : float
        Size of the blob in the image and on the body.
    score : float
        Detector strength (blob: LoG response x roundness; template: normalised correlation).
    roundness : float
        1 for a circle, towards 0 for an elongated spot.
    position : ndarray, shape (3,)
        Lifted surface point in ``base``.
    normal : ndarray, shape (3,)
        Local surface normal in ``base``, towards the camera.
    cos_incidence : float
        Cosine of the viewing angle on the surface (1: head-on).
    method : Detector
        Which detector produced it.
    hole : bool
        No depth at the spot's centre (a dark sticker): lifted onto the skin around it.

    """

    view: int
    u: float
    v: float
    radius_px: float
    radius_mm: float
    score: float
    roundness: float
    position: Vector
    normal: Vector
    cos_incidence: float
    method: Detector
    hole: bool = False


@dataclass(frozen=True, kw_only=True)
class LandmarkEstimate:
    """One landmark fused across views.

    Attributes
    ----------
    name : Landmark
        Which landmark.
    position : ndarray, shape (3,)
        Fused surface point in ``base``.
    normal : ndarray, shape (3,)
        Mean outward surface normal there.
    covariance : ndarray, shape (3, 3)
        Covariance of ``position`` (m^2): the scatter across views and a floor for what does
        not average out across views (see :mod:`processing.landmarks.fusion`).
    used : tuple of Detection
        The detections fused.
    rejected : tuple of Detection
        Detections of the same spot rejected as outliers.
    radius_mm : float
        Median size of the spot.

    """

    name: Landmark
    position: Vector
    normal: Vector
    covariance: Matrix
    used: tuple[Detection, ...]
    rejected: tuple[Detection, ...]
    radius_mm: float

    @property
    def views(self) -> tuple[int, ...]:
        """Indices of the views whose detections were fused."""
        return tuple(d.view for d in self.used)

    @property
    def scatter_mm(self) -> float:
        """RMS distance (mm) of the fused detections from the fused position."""
        P = np.array([d.position for d in self.used])
        return float(1e3 * np.sqrt(np.mean(np.sum((P - self.position) ** 2, axis=1))))

    @property
    def sigma_mm(self) -> float:
        """Root of the covariance's largest eigenvalue, mm."""
        return float(1e3 * np.sqrt(max(np.linalg.eigvalsh(self.covariance)[-1], 0.0)))


@dataclass(frozen=True, kw_only=True)
class LandmarkResult:
    """The landmark stage's outcome for one session.

    Attributes
    ----------
    estimates : dict
        The landmarks found, by name (all three, or fewer when ``needs_review``).
    detections : tuple of Detection
        Every candidate of every view (for overlays and diagnosis).
    reasons : tuple of ReviewReason
        Why the result needs review (empty: it does not).
    usable : bool
        Whether all three landmarks were found and are consistent enough to place sites.
    method : Detector
        Detector used.
    views : tuple of int
        Indices of the views searched.

    """

    estimates: dict[Landmark, LandmarkEstimate]
    detections: tuple[Detection, ...]
    reasons: tuple[ReviewReason, ...] = field(default_factory=tuple)
    usable: bool = False
    method: Detector = Detector.BLOB
    views: tuple[int, ...] = ()

    @property
    def needs_review(self) -> bool:
        """Whether anything here needs a person's look."""
        return bool(self.reasons) or not self.usable
