"""Pairwise registration of two views: point-to-plane ICP and the edge's information matrix.

Started from a good guess (the kinematic chain is within a few millimetres), one ICP level with a
tight correspondence distance converges in a few iterations; a Tukey kernel keeps what breathing
and flying pixels leave of outliers from pulling. Only a sample of the source points takes part
(the target keeps all its points in its KD-tree), which costs nothing in accuracy for a smooth
surface and most of the time otherwise.

The edge's **information matrix** is the point-to-plane Fisher information of its final
correspondences, in Open3D's order ``(rotation, translation)`` and in the *source* camera frame
(the frame in which Open3D's pose graph linearises an edge's error):
``sum_k J_k^T J_k / sigma^2`` with ``J_k = [(p_k x n_k)^T, n_k^T]``. Point-to-plane, not
point-to-point: a surface constrains sliding along itself only through its curvature, and a
point-to-point matrix would claim a tangential precision the data do not have. Neighbouring
residuals are not independent (breathing and the sensor's systematic errors vary smoothly), so
the sum is scaled to ``N_eff = overlap area / correlation_length^2`` independent samples, and an
error common to the whole overlap (``systematic_m``: e.g. the two views caught the chest at
different breathing phases) is added, which no number of points averages away::

    information = (sum_k J_k^T J_k / N) / (sigma^2 / N_eff + systematic^2)

Otherwise thousands of correspondences would claim micrometre precision and outweigh the robot.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import open3d as o3d

from processing.clouds import subsample

if TYPE_CHECKING:
    from scipy.spatial import cKDTree

    from formats.geometry import Matrix
    from processing.clouds import ViewCloud

FloatArray = npt.NDArray[np.float64]
_reg = o3d.pipelines.registration


@dataclass(frozen=True, kw_only=True)
class IcpSettings:
    """Parameters of one pairwise ICP (see the module docstring)."""

    max_correspondence_m: float
    max_iterations: int
    source_points: int
    tukey_k_m: float
    sigma_floor_m: float
    correlation_length_m: float
    voxel_m: float
    systematic_m: float = 0.0
    """Residual error common to the whole overlap (does not average out): breathing-phase
    differences between the two views, the sensor's range bias."""


@dataclass(frozen=True, kw_only=True, eq=False)
class PairEdge:
    """A measured relative pose between two views.

    Attributes
    ----------
    source, target : int
        Positions of the two views in the registered list.
    T_target_source : ndarray, shape (4, 4)
        Source camera frame to target camera frame.
    information : ndarray, shape (6, 6)
        Information of the edge (rotation first), source frame; zeros for an edge that failed.
    fitness : float
        Share of the (sampled) source points with a correspondence.
    inlier_rmse_m : float
        RMS point-to-plane distance of the correspondences.
    correspondences : int
        Number of correspondences.
    overlap : float
        Share of the source seen by the target, from the pose guess.
    method : str
        ``icp`` or ``fgr+icp`` (global mode).

    """

    source: int
    target: int
    T_target_source: Matrix
    information: FloatArray
    fitness: float
    inlier_rmse_m: float
    correspondences: int
    overlap: float
    method: str = "icp"

    def dropped(self, overlap: float) -> PairEdge:
        """The measurement kept for the record, with no information: the pose graph ignores it."""
        return replace(self, information=np.zeros((6, 6)), overlap=overlap)


def point_to_plane_information(
    source_points: FloatArray,
    target_normals_in_source: FloatArray,
) -> FloatArray:
    """``sum_k J_k^T J_k`` (6, 6) with ``J_k = [(p_k x n_k)^T, n_k^T]`` (rotation first)."""
    J = np.hstack([np.cross(source_points, target_normals_in_source), target_normals_in_source])
    return np.asarray(J.T @ J, dtype=np.float64)


def icp_pair(
    source: ViewCloud,
    target: ViewCloud,
    *,
    source_pos: int,
    target_pos: int,
    T_target_source_guess: Matrix,
    overlap: float,
    settings: IcpSettings,
    seed: int = 0,
    method: str = "icp",
) -> PairEdge:
    """Point-to-plane ICP of ``source`` onto ``target`` from ``T_target_source_guess``."""
    src = subsample(source, settings.source_points, seed)
    estimation = _reg.TransformationEstimationPointToPlane(_reg.TukeyLoss(k=settings.tukey_k_m))
    criteria = _reg.ICPConvergenceCriteria(
        relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=settings.max_iterations
    )
    result = _reg.registration_icp(
        src,
        target.pcd,
        settings.max_correspondence_m,
        np.asarray(T_target_source_guess, dtype=np.float64),
        estimation,
        criteria,
    )
    T = np.asarray(result.transformation, dtype=np.float64).copy()
    corr = np.asarray(result.correspondence_set, dtype=np.intp).reshape(-1, 2)
    if corr.shape[0] < 6:
        return PairEdge(
            source=source_pos,
            target=target_pos,
            T_target_source=T,
            information=np.zeros((6, 6)),
            fitness=float(result.fitness),
            inlier_rmse_m=float(result.inlier_rmse),
            correspondences=int(corr.shape[0]),
            overlap=overlap,
            method=method,
        )
    p_src = np.asarray(src.points)[corr[:, 0]]
    n_tgt = target.normals[corr[:, 1]] @ T[:3, :3]  # target normals rotated into the source frame
    q_tgt = (target.points[corr[:, 1]] - T[:3, 3]) @ T[:3, :3]
    residuals = np.einsum("ij,ij->i", p_src - q_tgt, n_tgt)
    rmse = float(np.sqrt(np.mean(residuals**2)))
    sigma = max(rmse, settings.sigma_floor_m)
    n = corr.shape[0]
    spacing2 = settings.voxel_m**2 * max(1.0, len(source) / max(len(src.points), 1))
    n_eff = max(1.0, n * spacing2 / settings.correlation_length_m**2)
    variance = sigma**2 / n_eff + settings.systematic_m**2
    info = point_to_plane_information(p_src, n_tgt) / (n * variance)
    return PairEdge(
        source=source_pos,
        target=target_pos,
        T_target_source=T,
        information=info,
        fitness=float(result.fitness),
        inlier_rmse_m=rmse,
        correspondences=int(n),
        overlap=overlap,
        method=method,
    )


@dataclass(frozen=True, kw_only=True)
class Alignment:
    """How well two clouds agree under a given relative pose (no optimisation)."""

    fitness: float
    """Share of the sampled source points within the gate of a target point."""
    rmse_m: float
    """RMS point-to-plane distance of those points (nan when none)."""
    correspondences: int


def alignment(
    source: ViewCloud,
    target: ViewCloud,
    target_tree: cKDTree,
    T_target_source: Matrix,
    *,
    max_distance_m: float,
    max_points: int = 4000,
) -> Alignment:
    """Nearest-neighbour agreement of ``source`` moved by ``T_target_source`` with ``target``.

    ``target_tree`` is a KD-tree of ``target.points`` built once per view and reused for every
    pair it takes part in.
    """
    step = max(1, len(source) // max_points)
    p = source.points[::step] @ T_target_source[:3, :3].T + T_target_source[:3, 3]
    dist, idx = target_tree.query(p, k=1, distance_upper_bound=max_distance_m)
    ok = np.isfinite(dist)
    if not np.any(ok):
        return Alignment(fitness=0.0, rmse_m=float("nan"), correspondences=0)
    d = np.einsum("ij,ij->i", p[ok] - target.points[idx[ok]], target.normals[idx[ok]])
    return Alignment(
        fitness=float(ok.mean()),
        rmse_m=float(np.sqrt(np.mean(d**2))),
        correspondences=int(ok.sum()),
    )
