"""What a registration returns: every view's pose and the report of every edge."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from formats.geometry import Matrix
    from processing.registration.params import Mode, RegistrationParams


@dataclass(frozen=True, kw_only=True, eq=False)
class ViewPose:
    """One view's result.

    Attributes
    ----------
    index, label : int, str
        The scan pose.
    T_base_camera_kinematic, T_base_camera : ndarray, shape (4, 4)
        The chain's pose and the registered pose of ``camera_depth_optical_frame``.
    disagreement_mm, disagreement_deg : float
        Translation and rotation between the two poses (at the camera).
    surface_disagreement_mm : float
        Mean displacement of the view's points between the two poses (at the body).
    points : int
        Points of the view's registration cloud.

    """

    index: int
    label: str
    stamp_ns: int
    T_base_tool0: Matrix
    T_base_camera_kinematic: Matrix
    T_base_camera: Matrix
    disagreement_mm: float
    disagreement_deg: float
    surface_disagreement_mm: float
    points: int
    frames_used: int
    frames_total: int


@dataclass(frozen=True, kw_only=True)
class EdgeReport:
    """One view pair: what ICP measured and how the final poses agree.

    ``fitness``/``inlier_rmse_mm`` are the pairwise registration's own figures (for the
    kinematic mode, the chain's poses measured); ``final_*`` are measured again under the final
    poses; ``residual_*`` is the difference between the edge's relative pose and the final one.
    """

    source: int
    target: int
    method: str
    overlap: float
    fitness: float
    inlier_rmse_mm: float
    correspondences: int
    confidence: float
    pruned: bool
    final_fitness: float
    final_rmse_mm: float
    residual_mm: float
    residual_deg: float


@dataclass(frozen=True, kw_only=True, eq=False)
class RegistrationResult:
    """Poses of every view and the report of the registration."""

    mode: Mode
    views: tuple[ViewPose, ...]
    edges: tuple[EdgeReport, ...]
    params: RegistrationParams
    T_tool0_camera: Matrix
    warnings: tuple[str, ...] = ()
    hand_eye_suspect: bool = False
    dropped_views: tuple[int, ...] = ()
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def poses(self) -> list[Matrix]:
        """Registered ``T_base_camera`` of each view, in view order."""
        return [v.T_base_camera for v in self.views]
