"""Registration accuracy against ground truth (simulated sessions, or a phantom with known truth).

Three measures, each answering a question a user of the registration has:

* **Per-view camera pose error** — how far each registered camera pose is from the true one
  (translation in mm at the camera, rotation in deg): the truth's own pose of that view where
  it has one (the virtual rig's arm has a kinematic error, so the flange its controller reports
  is not where the flange is), else ``T_base_tool0 @ T_tool0_camera_true``.
* **3D error at surface targets** (the paper's Fig. 7a experiment, with the paper's four valve
  sites as targets): where a point of the skin *appears* in the reconstruction versus where it
  truly is. A target seen by view ``i`` lies at ``c_i = inv(T_true_i) p_i`` in that camera; the
  registration puts it at ``T_est_i c_i``; averaged over the views that see it and moved onto
  the reconstructed surface along the local normal (the paper indicated targets *on* the
  reconstructed surface), it is compared with ``p_i``. The error is split into the component
  along the true surface normal and the tangential rest, because a pose error slides the whole
  surface sideways — invisible to a distance-to-surface measure, yet it moves every landing site.
* **Cloud-to-true-surface distance** — every view's points under the registered pose against
  the true surface (mean, 95th percentile), and the merged cloud likewise.

Breathing: ground truth is given at rest plus a displacement field ``d(p, t)``. When the views
carry their world time (the virtual rig's frames do), targets and surface are taken where the
breathing body was when each view was captured; otherwise at rest (and the report says so).

``evaluation.json`` is a document of named sections; this module fills ``registration``, the
landing stage adds its own (:func:`evaluation_document`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import numpy.typing as npt
import open3d as o3d
from scipy.spatial import cKDTree

from formats.documents import EVALUATION
from formats.geometry import Matrix, invert, rotation_angle, transform_points
from processing.clouds import view_cloud

if TYPE_CHECKING:
    from collections.abc import Sequence

    from processing.views import ScanView

FloatArray = npt.NDArray[np.float64]
Displacement = Callable[[FloatArray, float], FloatArray]
"""``d(points (N, 3), t_s) -> (N, 3)``: where rest points have moved to at time ``t_s``."""

PAPER_TARGETS: Final = ("aortic", "pulmonary", "tricuspid", "mitral")
"""The four surface targets: the paper's valve sites (Fig. 7), from the anatomical map."""
BODY_GATE_M: Final = 0.02
"""Points farther than this from the true body surface are the bed or background (the true
surface is the body alone) and are left out of the distance statistics; their share is
reported, so a gross misregistration still shows."""
VISIBILITY_TOLERANCE_M: Final = 0.01
"""A target is seen by a view when the view measured a depth within this of the target's."""
SNAP_RADIUS_M: Final = 0.004


@dataclass(frozen=True, kw_only=True, eq=False)
class Truth:
    """What is known to be true (the virtual rig's ground truth, in ``base``).

    Attributes
    ----------
    T_tool0_camera : ndarray, shape (4, 4), or None
        The true hand-eye transform (``None``: pose errors cannot be computed).
    targets : dict
        Name -> rest position (3,).
    target_normals : dict
        Name -> outward unit normal (3,) at the target.
    surface_vertices, surface_triangles : ndarray or None
        The true body surface at rest, (N, 3) and (M, 3).
    displacement : callable or None
        The breathing field; ``None`` for a still body.
    camera_poses : dict
        View index -> the camera's true pose in ``base`` (4, 4), where known.

    """

    T_tool0_camera: Matrix | None
    targets: dict[str, FloatArray]
    target_normals: dict[str, FloatArray]
    surface_vertices: FloatArray | None = None
    surface_triangles: npt.NDArray[np.int32] | None = None
    displacement: Displacement | None = None
    camera_poses: dict[int, Matrix] = field(default_factory=dict)

    def camera_pose(self, view: ScanView) -> Matrix | None:
        """Where ``view``'s camera truly was (``None``: no true hand-eye, no pose of its own)."""
        known = self.camera_poses.get(view.index)
        if known is not None:
            return known
        if self.T_tool0_camera is None:
            return None
        out: Matrix = view.T_base_tool0 @ self.T_tool0_camera
        return out


@dataclass(frozen=True, kw_only=True)
class ViewError:
    """A view's camera pose error (registered and kinematic)."""

    index: int
    label: str
    translation_mm: float
    rotation_deg: float
    kinematic_translation_mm: float
    kinematic_rotation_deg: float


@dataclass(frozen=True, kw_only=True)
class TargetError:
    """Where a surface target appears in the reconstruction versus where it is."""

    name: str
    error_mm: float
    tangential_mm: float
    normal_mm: float
    views: int
    on_surface: bool
    estimated: tuple[float, float, float]
    true: tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class SurfaceDistance:
    """Distances (mm) of points to the true surface, within the body gate."""

    points: int
    body_share: float
    mean_mm: float
    p95_mm: float
    rms_mm: float


@dataclass(frozen=True, kw_only=True)
class RegistrationEvaluation:
    """Everything :func:`evaluate_registration` measured."""

    views: tuple[ViewError, ...]
    targets: tuple[TargetError, ...]
    cloud_to_surface: SurfaceDistance | None
    merged_to_surface: SurfaceDistance | None
    breathing: str
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def mean_pose_error(self) -> tuple[float, float]:
        """Mean over views of the translation (mm) and rotation (deg) errors."""
        if not self.views:
            return math.nan, math.nan
        return (
            float(np.mean([v.translation_mm for v in self.views])),
            float(np.mean([v.rotation_deg for v in self.views])),
        )

    @property
    def mean_target_error_mm(self) -> float:
        """Mean 3-D error over the targets seen by at least one view."""
        seen = [t.error_mm for t in self.targets if t.views > 0]
        return float(np.mean(seen)) if seen else math.nan

    def as_dict(self) -> dict[str, Any]:
        """The ``registration`` section of ``evaluation.json``."""
        t_mm, r_deg = self.mean_pose_error
        seen = [t for t in self.targets if t.views > 0]
        doc: dict[str, Any] = _finite(
            {
                "breathing": self.breathing,
                "views": [asdict(v) for v in self.views],
                "pose_error_mean": {"translation_mm": t_mm, "rotation_deg": r_deg},
                "targets": [asdict(t) for t in self.targets],
                "target_error_mean_mm": self.mean_target_error_mm,
                "target_tangential_mean_mm": float(np.mean([t.tangential_mm for t in seen]))
                if seen
                else None,
                "cloud_to_surface": asdict(self.cloud_to_surface)
                if self.cloud_to_surface
                else None,
                "merged_to_surface": asdict(self.merged_to_surface)
                if self.merged_to_surface
                else None,
                "notes": list(self.notes),
            }
        )
        return doc


def _finite(value: Any) -> Any:
    """NaN and infinities as null (JSON has neither)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _pose_error(T_est: Matrix, T_true: Matrix) -> tuple[float, float]:
    D = invert(T_true) @ T_est
    return float(np.linalg.norm(D[:3, 3]) * 1000.0), math.degrees(rotation_angle(D[:3, :3]))


def _seen(view: ScanView, p_camera: FloatArray) -> bool:
    """The view measured the surface at this camera-frame point (in the image, not occluded)."""
    z = float(p_camera[2])
    if z <= 0:
        return False
    uv = view.camera.depth.project(p_camera[None])[0]
    u, v = round(float(uv[0])), round(float(uv[1]))
    h, w = view.depth_m.shape
    if not (1 <= u < w - 1 and 1 <= v < h - 1):
        return False
    patch = view.depth_m[v - 1 : v + 2, u - 1 : u + 2]
    patch = patch[np.isfinite(patch)]
    return bool(patch.size and abs(float(np.median(patch)) - z) < VISIBILITY_TOLERANCE_M)


def _moved(truth: Truth, points: FloatArray, t_s: float | None) -> FloatArray:
    if truth.displacement is None or t_s is None:
        return points
    return points + truth.displacement(points, t_s)


def _snap(
    q: FloatArray, tree: cKDTree | None, points: FloatArray | None
) -> tuple[FloatArray, bool]:
    """``q`` moved along the local plane's normal onto the reconstructed surface."""
    if tree is None or points is None:
        return q, False
    idx = tree.query_ball_point(q, SNAP_RADIUS_M)
    if len(idx) < 5:
        return q, False
    nb = points[idx]
    c = nb.mean(axis=0)
    _, _, Vt = np.linalg.svd(nb - c, full_matrices=False)
    n = Vt[2]
    return q - float((q - c) @ n) * n, True


def target_errors(
    views: Sequence[ScanView],
    poses: Sequence[Matrix],
    truth: Truth,
    *,
    surface_points: FloatArray | None = None,
    names: Sequence[str] = PAPER_TARGETS,
) -> tuple[TargetError, ...]:
    """3-D errors at the truth's targets (see the module docstring)."""
    if truth.T_tool0_camera is None:
        return ()
    tree = cKDTree(surface_points) if surface_points is not None and len(surface_points) else None
    out = []
    for name in names:
        if name not in truth.targets:
            continue
        p = np.asarray(truth.targets[name], dtype=np.float64)
        est, true = [], []
        for view, T_est in zip(views, poses, strict=True):
            p_i = _moved(truth, p[None], view.sim_time_s)[0]
            T_true = truth.camera_pose(view)
            assert T_true is not None  # a true hand-eye is there (checked above)
            c = transform_points(invert(T_true), p_i[None])[0]
            if _seen(view, c):
                est.append(transform_points(T_est, c[None])[0])
                true.append(p_i)
        if not est:
            out.append(
                TargetError(
                    name=name,
                    error_mm=math.nan,
                    tangential_mm=math.nan,
                    normal_mm=math.nan,
                    views=0,
                    on_surface=False,
                    estimated=(math.nan,) * 3,
                    true=tuple(float(x) for x in p),  # type: ignore[arg-type]
                )
            )
            continue
        q, snapped = _snap(np.mean(est, axis=0), tree, surface_points)
        pt = np.mean(true, axis=0)
        e = q - pt
        n = np.asarray(truth.target_normals.get(name, np.array([0.0, 0.0, 1.0])), dtype=np.float64)
        n = n / float(np.linalg.norm(n))
        e_n = float(e @ n)
        out.append(
            TargetError(
                name=name,
                error_mm=float(np.linalg.norm(e)) * 1000.0,
                tangential_mm=float(np.linalg.norm(e - e_n * n)) * 1000.0,
                normal_mm=e_n * 1000.0,
                views=len(est),
                on_surface=snapped,
                estimated=(float(q[0]), float(q[1]), float(q[2])),
                true=(float(pt[0]), float(pt[1]), float(pt[2])),
            )
        )
    return tuple(out)


def _distance_stats(d: FloatArray) -> SurfaceDistance | None:
    if d.size == 0:
        return None
    body = d[d <= BODY_GATE_M]
    if body.size == 0:
        return SurfaceDistance(
            points=int(d.size), body_share=0.0, mean_mm=math.nan, p95_mm=math.nan, rms_mm=math.nan
        )
    return SurfaceDistance(
        points=int(d.size),
        body_share=float(body.size / d.size),
        mean_mm=float(body.mean()) * 1000.0,
        p95_mm=float(np.percentile(body, 95)) * 1000.0,
        rms_mm=float(np.sqrt(np.mean(body**2))) * 1000.0,
    )


class _SurfaceQuery:
    """Distances to the true rest surface (one Open3D raycasting scene, built once)."""

    def __init__(self, vertices: FloatArray, triangles: npt.NDArray[np.int32]) -> None:
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(vertices, dtype=np.float32)),
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(triangles, dtype=np.uint32)),
        )

    def distance(self, points: FloatArray) -> FloatArray:
        d = self.scene.compute_distance(
            o3d.core.Tensor.from_numpy(np.ascontiguousarray(points, dtype=np.float32))
        )
        return np.asarray(d.numpy(), dtype=np.float64)


def _sample(points: FloatArray, limit: int) -> FloatArray:
    """Every k-th point, so that at most ``limit`` remain.

    Statistics of 10,000 or more points are stable to far below the 0.1 mm they are reported to.
    """
    return points[:: max(1, len(points) // limit)]


def _to_rest(truth: Truth, points: FloatArray, t_s: float | None) -> FloatArray:
    """Points of the breathing body at ``t_s`` moved back to where they are at rest.

    Solves ``q + d(q, t) = p`` for ``q`` by fixed-point iteration: the field varies by ~5 % over
    its own amplitude (a few mm per 10 cm), so each iteration shrinks the error twentyfold; two
    leave well under 0.01 mm. Distances are then measured against the one rest surface.
    """
    if truth.displacement is None or t_s is None:
        return points
    q = points
    for _ in range(3):
        q = points - truth.displacement(q, t_s)
    return q


def cloud_distances(
    views: Sequence[ScanView],
    poses: Sequence[Matrix],
    truth: Truth,
    *,
    voxel_m: float = 0.002,
    query: _SurfaceQuery | None = None,
    max_points_per_view: int = 20_000,
) -> SurfaceDistance | None:
    """Each view's points (registered) against the true surface where it was at capture."""
    if truth.surface_vertices is None or truth.surface_triangles is None:
        return None
    q = query or _SurfaceQuery(truth.surface_vertices, truth.surface_triangles)
    parts = []
    for view, T in zip(views, poses, strict=True):
        pts = transform_points(
            T, _sample(view_cloud(view, voxel_m=voxel_m).points, max_points_per_view)
        )
        parts.append(q.distance(_to_rest(truth, pts, view.sim_time_s)))
    return _distance_stats(np.concatenate(parts))


def evaluate_registration(
    views: Sequence[ScanView],
    poses: Sequence[Matrix],
    truth: Truth,
    *,
    kinematic_poses: Sequence[Matrix] | None = None,
    surface_points: FloatArray | None = None,
    with_clouds: bool = True,
) -> RegistrationEvaluation:
    """All three measures for registered ``poses`` of ``views`` (see the module docstring).

    Parameters
    ----------
    views : sequence of ScanView
        The views registered (their depth tells which targets each saw).
    poses : sequence of ndarray, shape (4, 4)
        Registered ``T_base_camera`` per view.
    truth : Truth
        Ground truth.
    kinematic_poses : sequence of ndarray, shape (4, 4), optional
        The chain's poses with the hand-eye used, to report their error beside.
    surface_points : ndarray, shape (N, 3), optional
        The merged surface (``surface.ply``): targets are snapped onto it, and it is measured.
    with_clouds : bool
        Measure the per-view clouds against the true surface (a few tenths of a second).

    """
    notes = []
    timed = all(v.sim_time_s is not None for v in views)
    if truth.displacement is None:
        breathing = "none"
    elif timed:
        breathing = "at capture"
    else:
        breathing = "at rest (views carry no world time)"
        notes.append(
            "the views carry no world time, so the breathing body is compared at rest; "
            "errors include the breathing displacement"
        )
    errors = []
    if truth.T_tool0_camera is None:
        notes.append("the ground truth has no true T_tool0_camera: no pose errors")
    else:
        kin = list(kinematic_poses) if kinematic_poses is not None else [None] * len(views)
        for view, T, K in zip(views, poses, kin, strict=True):
            T_true = truth.camera_pose(view)
            assert T_true is not None  # a true hand-eye is there (checked above)
            t, r = _pose_error(T, T_true)
            kt, kr = (math.nan, math.nan) if K is None else _pose_error(K, T_true)
            errors.append(
                ViewError(
                    index=view.index,
                    label=view.label,
                    translation_mm=t,
                    rotation_deg=r,
                    kinematic_translation_mm=kt,
                    kinematic_rotation_deg=kr,
                )
            )
    merged = None
    query = None
    if truth.surface_vertices is not None and truth.surface_triangles is not None:
        query = _SurfaceQuery(truth.surface_vertices, truth.surface_triangles)
        if surface_points is not None:
            merged = _distance_stats(query.distance(_sample(surface_points, 50_000)))
    return RegistrationEvaluation(
        views=tuple(errors),
        targets=target_errors(views, poses, truth, surface_points=surface_points),
        cloud_to_surface=cloud_distances(views, poses, truth, query=query)
        if with_clouds and query is not None
        else None,
        merged_to_surface=merged,
        breathing=breathing,
        notes=tuple(notes),
    )


def evaluation_document(
    sections: dict[str, dict[str, Any]], *, session_sha256: str, software_version: str = ""
) -> dict[str, Any]:
    """``evaluation.json``: the schema header plus one object per evaluated stage."""
    return {
        **EVALUATION.header(),
        "software_version": software_version,
        "session_sha256": session_sha256,
        **sections,
    }
