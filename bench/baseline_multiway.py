"""The baseline for ``auscult bench registration``: Open3D's documented multiway recipe.

What Open3D's "Multiway registration" tutorial does, given the same views, the same kinematic
initial poses and the same voxel size as :func:`processing.registration.register.register_views`:

* every view deprojected in full, voxel-downsampled, normals estimated (radius 2 voxels, 30
  neighbours), moved to ``base`` with its kinematic pose (the tutorial's clouds start roughly
  aligned; here the robot aligns them);
* point-to-plane ICP over **all** view pairs, coarse (gate 15 voxels) then fine (1.5 voxels),
  from the identity, with the default convergence criteria; the information matrix from
  ``get_information_matrix_from_point_clouds``;
* a pose graph with odometry edges between consecutive views (certain) and loop closures for
  every other pair (uncertain), optimised by ``global_optimization`` with Levenberg-Marquardt,
  default criteria and the tutorial's options (gate 1.5 voxels, prune 0.25, reference node 0).

It is a faithful reimplementation for measurement, not a processing mode.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import open3d as o3d

from processing.clouds import deproject

if TYPE_CHECKING:
    from collections.abc import Sequence

    from formats.geometry import Matrix
    from processing.views import ScanView

_reg = o3d.pipelines.registration


def baseline_multiway(
    views: Sequence[ScanView], T_tool0_camera: Matrix, *, voxel_m: float
) -> list[Matrix]:
    """``T_base_camera`` of every view after Open3D's multiway recipe (see the module docstring)."""
    kinematic = [v.T_base_tool0 @ T_tool0_camera for v in views]
    clouds = []
    for view, K in zip(views, kinematic, strict=True):
        points, _ = deproject(view)
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        pcd = pcd.voxel_down_sample(voxel_m)
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel_m, max_nn=30))
        pcd.transform(K)
        clouds.append(pcd)
    coarse, fine = 15.0 * voxel_m, 1.5 * voxel_m
    estimation = _reg.TransformationEstimationPointToPlane()
    graph = _reg.PoseGraph()
    odometry = np.eye(4)
    graph.nodes.append(_reg.PoseGraphNode(odometry))
    n = len(clouds)
    for s in range(n):
        for t in range(s + 1, n):
            icp_coarse = _reg.registration_icp(clouds[s], clouds[t], coarse, np.eye(4), estimation)
            icp_fine = _reg.registration_icp(
                clouds[s], clouds[t], fine, icp_coarse.transformation, estimation
            )
            T = np.asarray(icp_fine.transformation)
            info = _reg.get_information_matrix_from_point_clouds(clouds[s], clouds[t], fine, T)
            if t == s + 1:
                odometry = T @ odometry
                graph.nodes.append(_reg.PoseGraphNode(np.linalg.inv(odometry)))
                graph.edges.append(_reg.PoseGraphEdge(s, t, T, info, uncertain=False))
            else:
                graph.edges.append(_reg.PoseGraphEdge(s, t, T, info, uncertain=True))
    option = _reg.GlobalOptimizationOption(
        max_correspondence_distance=fine, edge_prune_threshold=0.25, reference_node=0
    )
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        _reg.global_optimization(
            graph,
            _reg.GlobalOptimizationLevenbergMarquardt(),
            _reg.GlobalOptimizationConvergenceCriteria(),
            option,
        )
    return [np.asarray(graph.nodes[i].pose) @ kinematic[i] for i in range(n)]
