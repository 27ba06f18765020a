"""Which views overlap, judged from their (kinematic) poses before any registration.

A view pair is worth an ICP edge only if the two cameras saw the same surface. With a good pose
guess that is cheap to test without correspondences: project a sample of one view's points into
the other camera and count those that land on a measured pixel at about the depth measured
there. Pairs below a minimum share get no edge; a view that overlaps nothing cannot be
registered, which :mod:`processing.registration.register` reports.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from formats.geometry import Matrix, transform_points

if TYPE_CHECKING:
    from processing.clouds import ViewCloud
    from processing.views import ScanView

SAMPLE_POINTS = 2000
"""Points projected per test: the share is known to about 1 % (binomial, n = 2000)."""


def overlap_fraction(
    source: ViewCloud,
    target_view: ScanView,
    T_target_source: Matrix,
    *,
    depth_tolerance_m: float = 0.015,
) -> float:
    """Share of ``source``'s points that ``target_view`` measured too.

    Parameters
    ----------
    source : ViewCloud
        Cloud in the source camera frame.
    target_view : ScanView
        The other view (its depth image and intrinsics).
    T_target_source : ndarray, shape (4, 4)
        Source camera frame to target camera frame (from the pose guess).
    depth_tolerance_m : float
        How far a projected point may lie from the target's measured depth and still count.
        15 mm: several times the pose-guess error of a CAD hand-eye (a few mm at the surface)
        plus breathing, far below the body-to-bed step that separates different surfaces.

    """
    n = len(source)
    if n == 0:
        return 0.0
    step = max(1, n // SAMPLE_POINTS)
    p = transform_points(T_target_source, source.points[::step])
    front = p[:, 2] > 1e-3
    if not np.any(front):
        return 0.0
    p = p[front]
    intr = target_view.camera.depth
    uv = intr.project(p)
    u = np.rint(uv[:, 0]).astype(np.intp)
    v = np.rint(uv[:, 1]).astype(np.intp)
    inside = (u >= 0) & (u < intr.width) & (v >= 0) & (v < intr.height)
    seen = np.zeros(p.shape[0], dtype=bool)
    depth = target_view.depth_m[v[inside], u[inside]]
    seen[inside] = np.isfinite(depth) & (np.abs(depth - p[inside, 2]) < depth_tolerance_m)
    return float(seen.sum()) / float(len(source.points[::step]))
