"""Registration modes and parameters (validated, with the reasons for each default)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from enum import StrEnum
from typing import Any

from processing.errors import ProcessingError


class Mode(StrEnum):
    """How the views are brought into ``base``."""

    KINEMATIC = "kinematic"
    """The chain only: ``T_base_tool0 @ T_tool0_camera`` per view (the paper's Eq. 1)."""
    MULTIWAY = "multiway"
    """The chain as the guess and prior, pairwise ICP, robust pose graph (the default)."""
    GLOBAL = "global"
    """No pose feedback: FPFH + fast global registration, then the pose graph (the paper's
    comparison); the middle view is placed at its kinematic pose so the result is in ``base``."""


@dataclass(frozen=True, kw_only=True)
class RegistrationParams:
    """Every tunable of the registration stage; ``registration.json`` records them.

    Distances in metres, angles in degrees.
    """

    voxel_m: float = 0.003
    """Voxel edge of the registration clouds. 3 mm: a voxel averages ~50 pixels of a 1024x768
    view at 0.3 m (0.4 mm footprint), cutting the ~1 mm depth noise well below the edge
    targets, while the chest's relief (nipples, ribs, sternum: 5-20 mm) stays resolved."""
    normal_span_m: float = 0.006
    """Normals from neighbours about 6 mm to each side (central differences on the block
    grid): noise-robust after block averaging, far smaller than the chest's radius of
    curvature (> 0.1 m)."""
    min_overlap: float = 0.2
    """Least share of one view seen by another for an ICP edge between them."""
    max_correspondence_m: float = 0.006
    """ICP correspondence gate. The chain's guess is within about 3 mm at the surface even with
    a CAD hand-eye (2 mm / 0.5 deg gives 2 + 2.6 mm at 0.3 m); twice that, so good pairs are
    found from the start, while the bed 0.1 m below the chest's edge is never matched to it."""
    icp_max_iterations: int = 30
    icp_source_points: int = 4000
    """Source points per ICP: 4000 samples of a smooth surface fix six parameters to far below
    the noise; the target keeps all points."""
    tukey_k_m: float = 0.005
    """Tukey kernel width: residuals beyond ~5 mm (flying pixels, breathing extremes) get no
    weight."""
    icp_sigma_floor_m: float = 0.001
    """Smallest residual standard deviation an edge may claim (the sensor's 1 mm at 0.3 m)."""
    correlation_length_m: float = 0.03
    """Residuals closer than this are treated as one sample: breathing and the sensor's
    systematic errors vary smoothly over centimetres (see ``processing.registration.pairwise``)."""
    icp_systematic_m: float = 0.0002
    """Error common to a whole overlap when both views show the end of expiration: the L515's
    range bias varies over its field of view by a few tenths of a millimetre."""
    breathing_systematic_m: float = 0.003
    """Error common to a whole overlap when a view's breathing phase is unknown (a capture
    shorter than a breath): quiet breathing moves the chest 3-5 mm, so two views caught at
    random phases differ by about this much over their whole overlap."""
    prior_sigma_translation_m: float = 0.0005
    """Trust in each kinematic camera position: a UR5e is repeatable to 0.03 mm and a calibrated
    hand-eye good to a few tenths of a millimetre."""
    prior_sigma_rotation_deg: float = 0.05
    """Trust in each kinematic camera orientation."""
    line_process_chi2: float = 100.0
    """``mu`` of the line process (see ``processing.registration.pose_graph``)."""
    edge_prune_threshold: float = 0.25
    """Open3D's default."""
    min_fitness: float = 0.3
    """An ICP edge that matched fewer of its source points is dropped."""
    warn_disagreement_mm: float = 0.75
    """Mean displacement at the body surface between the registered and the kinematic pose of
    a view above which the hand-eye calibration is reported as suspect. On the virtual rig
    (arm error included) a CAD mounting 2 mm / 0.5 deg off moves the outer views 1.0-1.1 mm, a
    calibrated or true one 0.1 mm at most; the scan poses' small tilts (18 deg at the outer
    views, ``rig.scan_poses``) leave the error less to show than the former 34 deg did."""
    global_voxel_m: float = 0.008
    """Global mode: voxel of the FPFH clouds. 8 mm keeps ~3000 points per view (FGR's feature
    matching grows faster than linearly with points) with the chest's relief still described."""
    global_feature_radius_m: float = 0.04
    """Global mode: FPFH radius, five voxels as in Open3D's tutorial."""
    global_icp_correspondence_m: float = 0.015
    """Global mode: first ICP gate after FGR (its result is good to about a centimetre)."""
    surface_voxel_m: float = 0.002
    """Voxel of the merged surface written to ``surface.ply``."""
    seed: int = 0
    """Seeds the ICP source sampling and the global matching."""

    def __post_init__(self) -> None:
        ranges: dict[str, tuple[float, float]] = {
            "voxel_m": (0.0005, 0.02),
            "normal_span_m": (0.001, 0.05),
            "min_overlap": (0.0, 1.0),
            "max_correspondence_m": (0.0005, 0.05),
            "icp_max_iterations": (1, 500),
            "icp_source_points": (100, 1_000_000),
            "tukey_k_m": (0.0005, 0.05),
            "icp_sigma_floor_m": (1e-6, 0.01),
            "icp_systematic_m": (0.0, 0.05),
            "breathing_systematic_m": (0.0, 0.05),
            "correlation_length_m": (0.001, 0.5),
            "prior_sigma_translation_m": (1e-6, 0.1),
            "prior_sigma_rotation_deg": (1e-4, 10.0),
            "line_process_chi2": (1e-3, 1e9),
            "edge_prune_threshold": (0.0, 1.0),
            "min_fitness": (0.0, 1.0),
            "warn_disagreement_mm": (0.0, 1000.0),
            "global_voxel_m": (0.001, 0.05),
            "global_feature_radius_m": (0.002, 0.2),
            "global_icp_correspondence_m": (0.001, 0.1),
            "surface_voxel_m": (0.0005, 0.02),
        }
        for name, (lo, hi) in ranges.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ProcessingError(
                    f"registration parameter {name} = {value!r} is outside {lo:g}..{hi:g}"
                )

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready values."""
        return asdict(self)
