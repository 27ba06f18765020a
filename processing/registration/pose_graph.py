"""The pose graph of a scan and its robust optimisation (Open3D's line process, Choi et al. 2015).

Nodes are the camera poses ``T_base_camera`` of the views (a node's pose maps its camera frame to
``base``). Edges are measured relative poses between views
(:class:`~processing.registration.pairwise.PairEdge`),
optimised by Open3D's ``global_optimization`` with Levenberg-Marquardt: each *uncertain* edge
carries a line-process weight ``l = (mu / (mu + r^2))^2``, ``r^2`` its Mahalanobis residual, and
edges whose weight falls below ``edge_prune_threshold`` are pruned before a second pass.

Robot pose feedback enters as **prior edges**: an extra anchor node fixed at the identity
(``base``) with one certain edge to every view carrying its kinematic pose and an information
matrix from the chain's uncertainty. The registration can then move a view only as far as the
ICP evidence outweighs the robot, and the part of a hand-eye error that all views share (which
no pairwise registration can see) stays where the kinematics put it instead of drifting.

Open3D derives ``mu`` from ``preference_loop_closure * max_correspondence_distance^2 *`` the mean
``information[5, 5]`` of all edges. Here the information matrices are calibrated
(inverse covariances), so ``mu`` is set directly as a chi-square value
(:attr:`GraphSettings.line_process_chi2`) and the Open3D option is computed from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import open3d as o3d

from formats.geometry import invert

if TYPE_CHECKING:
    from formats.geometry import Matrix
    from processing.registration.pairwise import PairEdge

FloatArray = npt.NDArray[np.float64]
_reg = o3d.pipelines.registration


@dataclass(frozen=True, kw_only=True)
class GraphSettings:
    """Parameters of the optimisation.

    Attributes
    ----------
    line_process_chi2 : float
        ``mu``: the Mahalanobis residual at which an uncertain edge's weight falls to 1/4.
    edge_prune_threshold : float
        Uncertain edges whose weight ends below this are removed (Open3D's default 0.25).
    max_iterations : int
        Levenberg-Marquardt iterations per pass.

    """

    line_process_chi2: float = 100.0
    edge_prune_threshold: float = 0.25
    max_iterations: int = 100


@dataclass(frozen=True, kw_only=True, eq=False)
class GraphResult:
    """Optimised poses and what became of each edge.

    Attributes
    ----------
    T_base_camera : list of ndarray, shape (4, 4)
        One per view, in input order.
    confidence : dict
        ``(source, target)`` -> final line-process weight of every edge that survived (certain
        edges keep 1.0).
    pruned : set
        ``(source, target)`` of the uncertain edges that were removed.

    """

    T_base_camera: list[Matrix]
    confidence: dict[tuple[int, int], float]
    pruned: set[tuple[int, int]]


def prior_information(sigma_translation_m: float, sigma_rotation_rad: float) -> FloatArray:
    """Diagonal information (rotation first) of a pose known to the given standard deviations."""
    return np.diag([1.0 / sigma_rotation_rad**2] * 3 + [1.0 / sigma_translation_m**2] * 3).astype(
        np.float64
    )


def optimise(
    initial_T_base_camera: list[Matrix],
    edges: list[PairEdge],
    *,
    settings: GraphSettings,
    certain: set[tuple[int, int]] | None = None,
    priors: list[Matrix] | None = None,
    prior_info: FloatArray | None = None,
    reference: int | None = None,
) -> GraphResult:
    """Optimise the graph of ``edges`` between views starting from ``initial_T_base_camera``.

    Parameters
    ----------
    initial_T_base_camera : list of ndarray, shape (4, 4)
        Start poses (the kinematic chain, or the global registration's chain).
    edges : list of PairEdge
        Measured relative poses; those whose ``(source, target)`` is in ``certain`` are kept
        at full weight (odometry), all others are loop closures under the line process.
    settings : GraphSettings
        Optimiser parameters.
    certain : set of (int, int), optional
        Edges exempt from the line process.
    priors : list of ndarray, shape (4, 4), optional
        Kinematic pose of every view: adds the anchor node and a certain prior edge per view.
    prior_info : ndarray, shape (6, 6), optional
        Information of each prior edge (required with ``priors``).
    reference : int, optional
        Without priors: the view whose pose is kept (the gauge). Ignored with priors (the anchor
        is the reference).

    """
    n = len(initial_T_base_camera)
    certain = certain or set()
    graph = _reg.PoseGraph()
    for T in initial_T_base_camera:
        graph.nodes.append(_reg.PoseGraphNode(np.asarray(T, dtype=np.float64)))
    anchor = None
    if priors is not None:
        if prior_info is None:
            raise ValueError("priors need prior_info")
        anchor = n
        graph.nodes.append(_reg.PoseGraphNode(np.eye(4)))
    usable = [e for e in edges if np.any(e.information)]
    for e in usable:
        graph.edges.append(
            _reg.PoseGraphEdge(
                e.source,
                e.target,
                np.asarray(e.T_target_source, dtype=np.float64),
                np.asarray(e.information, dtype=np.float64),
                uncertain=(e.source, e.target) not in certain,
            )
        )
    if priors is not None and anchor is not None and prior_info is not None:
        for i, K in enumerate(priors):
            graph.edges.append(
                _reg.PoseGraphEdge(
                    i, anchor, np.asarray(K, dtype=np.float64), prior_info, uncertain=False
                )
            )
    mean_info55 = float(np.mean([np.asarray(e.information)[5, 5] for e in graph.edges] or [1.0]))
    option = _reg.GlobalOptimizationOption(
        max_correspondence_distance=1.0,
        edge_prune_threshold=settings.edge_prune_threshold,
        preference_loop_closure=settings.line_process_chi2 / max(mean_info55, 1e-12),
        reference_node=anchor
        if anchor is not None
        else (reference if reference is not None else 0),
    )
    criteria = _reg.GlobalOptimizationConvergenceCriteria()
    criteria.max_iteration = settings.max_iterations
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        _reg.global_optimization(
            graph, _reg.GlobalOptimizationLevenbergMarquardt(), criteria, option
        )
    poses = [np.asarray(graph.nodes[i].pose, dtype=np.float64).copy() for i in range(n)]
    if anchor is not None:
        # The anchor is the reference node, so it stays at the identity; guard anyway.
        A = np.asarray(graph.nodes[anchor].pose, dtype=np.float64)
        poses = [invert(A) @ T for T in poses]
    confidence = {
        (int(e.source_node_id), int(e.target_node_id)): float(e.confidence)
        for e in graph.edges
        if anchor is None or int(e.target_node_id) != anchor
    }
    pruned = {(e.source, e.target) for e in usable} - set(confidence)
    return GraphResult(T_base_camera=poses, confidence=confidence, pruned=pruned)
