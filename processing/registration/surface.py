"""The merged body surface: every view's cloud in ``base``, downsampled, filtered, with normals.

Each view contributes its block-averaged cloud (:func:`processing.clouds.view_cloud`) at the
surface voxel with colours from its colour image and normals facing its camera, moved to
``base`` with its registered pose. A voxel grid over the union merges overlapping views (the
centroid, mean colour and mean normal of what falls in a voxel), then a statistical filter
removes what stands apart from its neighbours (flying pixels that survived fusion, specks of
background): the paper's final "filter that removes outlier point clouds".

An optional surface mesh (screened Poisson reconstruction, low-density rim trimmed) serves
viewers and the landing stage's ray casts; the point cloud is the measurement.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import open3d as o3d

from formats.geometry import transform_points
from formats.progress import ProgressCallback, no_progress
from processing.clouds import view_cloud
from processing.errors import ProcessingError

if TYPE_CHECKING:
    from collections.abc import Sequence
    from pathlib import Path

    from formats.geometry import Matrix
    from processing.views import ScanView

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, kw_only=True, eq=False)
class Surface:
    """The merged cloud in ``base``.

    Attributes
    ----------
    points, normals : ndarray, shape (N, 3)
        Metres; unit normals pointing out of the body (towards the cameras).
    colors : ndarray, shape (N, 3), or None
        RGB in [0, 1].
    removed_outliers : int
        Points the statistical filter removed.

    """

    points: FloatArray
    normals: FloatArray
    colors: FloatArray | None
    removed_outliers: int = 0

    def __len__(self) -> int:
        return int(self.points.shape[0])

    def to_open3d(self) -> Any:
        """As an ``open3d.geometry.PointCloud``."""
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
        pcd.normals = o3d.utility.Vector3dVector(self.normals)
        if self.colors is not None:
            pcd.colors = o3d.utility.Vector3dVector(self.colors)
        return pcd


def merge_surface(
    views: Sequence[ScanView],
    poses: Sequence[Matrix],
    *,
    voxel_m: float = 0.002,
    outlier_neighbours: int = 20,
    outlier_std_ratio: float = 2.5,
    progress: ProgressCallback = no_progress,
) -> Surface:
    """Merge the views' clouds with their poses (see the module docstring).

    Parameters
    ----------
    views : sequence of ScanView
        The registered views.
    poses : sequence of ndarray, shape (4, 4)
        ``T_base_camera`` of each view (same order).
    voxel_m : float
        Voxel edge of the merged cloud.
    outlier_neighbours, outlier_std_ratio : int, float
        Open3D's statistical outlier removal: a point whose mean distance to its neighbours
        exceeds the cloud's mean by this many standard deviations is removed.
    progress : callable, optional
        ``progress(done, total)`` per view.

    """
    if len(views) != len(poses):
        raise ProcessingError(f"{len(views)} views but {len(poses)} poses")
    parts_p, parts_n, parts_c = [], [], []
    with_colors = all(v.color_bgr is not None for v in views)
    for k, (view, T) in enumerate(zip(views, poses, strict=True)):
        cloud = view_cloud(view, voxel_m=voxel_m, with_colors=with_colors)
        parts_p.append(transform_points(T, cloud.points))
        parts_n.append(cloud.normals @ np.asarray(T)[:3, :3].T)
        if cloud.colors is not None:
            parts_c.append(cloud.colors)
        progress(k + 1, len(views) + 1)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate(parts_p)))
    pcd.normals = o3d.utility.Vector3dVector(np.concatenate(parts_n))
    if with_colors and parts_c:
        pcd.colors = o3d.utility.Vector3dVector(np.concatenate(parts_c))
    merged = pcd.voxel_down_sample(voxel_m)
    before = len(merged.points)
    filtered, _ = merged.remove_statistical_outlier(
        nb_neighbors=outlier_neighbours, std_ratio=outlier_std_ratio
    )
    normals = np.asarray(filtered.normals, dtype=np.float64)
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = normals / np.maximum(norm, 1e-12)
    progress(len(views) + 1, len(views) + 1)
    return Surface(
        points=np.asarray(filtered.points, dtype=np.float64).copy(),
        normals=normals,
        colors=np.asarray(filtered.colors, dtype=np.float64).copy()
        if filtered.has_colors()
        else None,
        removed_outliers=before - len(filtered.points),
    )


def surface_mesh(surface: Surface, *, depth: int = 8, trim_quantile: float = 0.03) -> Any:
    """A triangle mesh of ``surface`` (screened Poisson), its least supported vertices trimmed.

    Poisson closes the surface behind the body and bridges holes with vertices no point
    supports; those have the lowest densities and the ``trim_quantile`` of them are removed.
    """
    mesh, densities = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(
        surface.to_open3d(), depth=depth
    )
    d = np.asarray(densities)
    mesh.remove_vertices_by_mask(d < np.quantile(d, trim_quantile))
    mesh.compute_vertex_normals()
    return mesh


def write_surface_ply(surface: Surface, path: Path) -> None:
    """Binary PLY with positions, normals and colours (``path`` must end in ``.ply``)."""
    if not o3d.io.write_point_cloud(path, surface.to_open3d(), write_ascii=False):
        raise ProcessingError(f"could not write {path}; check the folder is writable")


def write_mesh_ply(mesh: Any, path: Path) -> None:
    """Binary PLY of a triangle mesh (``path`` must end in ``.ply``)."""
    if not o3d.io.write_triangle_mesh(path, mesh, write_ascii=False):
        raise ProcessingError(f"could not write {path}; check the folder is writable")
