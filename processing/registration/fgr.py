"""Registration without pose feedback: FPFH features and fast global registration (Zhou 2016).

The paper's comparison condition: the clouds stay in their camera frames and every pair is
aligned from its geometry alone. A smooth chest has few distinctive features, which is why the
paper found this misaligned at every height; it is kept to reproduce that comparison, not as
a way to process real sessions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import open3d as o3d

if TYPE_CHECKING:
    from formats.geometry import Matrix
    from processing.clouds import ViewCloud

_reg = o3d.pipelines.registration


@dataclass(frozen=True, kw_only=True, eq=False)
class FeatureCloud:
    """A coarser copy of a view's cloud with its FPFH features (camera frame)."""

    pcd: Any
    features: Any


def feature_cloud(cloud: ViewCloud, *, voxel_m: float, feature_radius_m: float) -> FeatureCloud:
    """Downsample ``cloud`` to ``voxel_m``, re-estimate normals and compute FPFH features."""
    pcd = cloud.pcd.voxel_down_sample(voxel_m)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2.0 * voxel_m, max_nn=30))
    features = _reg.compute_fpfh_feature(
        pcd,
        o3d.geometry.KDTreeSearchParamHybrid(radius=feature_radius_m, max_nn=100),
        list(range(len(pcd.points))),
    )
    return FeatureCloud(pcd=pcd, features=features)


def fgr_pair(source: FeatureCloud, target: FeatureCloud, *, voxel_m: float, seed: int) -> Matrix:
    """``T_target_source`` from fast global registration of the two feature clouds."""
    del seed  # FGR is deterministic for given inputs
    option = _reg.FastGlobalRegistrationOption(maximum_correspondence_distance=0.5 * voxel_m)
    result = _reg.registration_fgr_based_on_feature_matching(
        source.pcd, target.pcd, source.features, target.features, option
    )
    return np.asarray(result.transformation, dtype=np.float64).copy()
