"""Moving a site on the reconstructed surface: where a drag or a nudge puts it, and whether it may.

A site is always placed by the one definition :mod:`formats.sitemap` gives (a ray from the
site's point in the body's frontal plane along the posterior axis, first hit on the surface,
normal there), on the same ray caster the landing stage used
(:class:`processing.landing.surface.HeightFieldSurface` over ``surface.ply``). So a moved site
is exactly what processing would have placed had the map said the new offsets:

* **nudge**: the site's ``(up_mm, across_mm)`` change by the step and are projected again;
* **drag** on a colour view: the pixel's camera ray is cast onto the surface, the hit point's
  offsets in the body frame are taken (:meth:`formats.sitemap.BodyFrame.offsets_mm`) and
  projected like a nudge (on the front of a chest both land on the same point).

A position counts as *on the body's reconstructed surface* (:meth:`BodySurface.problem`) only if
it lies within :data:`MAX_SURFACE_DISTANCE_M` of a measured cloud point **and** on a connected
part of the height field that carries a landmark or one of processing's own sites. The second
test matters: the scan also sees the table beside the patient, and a drag onto it would hit
surface that is not the patient.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from formats.sitemap import BodyFrame, Site, project_sites
from processing.landing.surface import HeightFieldSurface
from review.errors import EditRefusedError

if TYPE_CHECKING:
    from collections.abc import Sequence

    from formats.geometry import Vector
    from review.inputs import ColourView

FloatArray = npt.NDArray[np.float64]

MAX_SURFACE_DISTANCE_M: Final = 0.005
"""A site farther than this from every point of ``surface.ply`` is off the reconstructed surface.
The cloud is voxelised at 2 mm, so a point on measured surface has a cloud point within ~1.7 mm
(processing's own sites lie 0.5-2 mm from one); over a hole the height field is interpolated
and the distance grows. 5 mm is more than twice what a placed site shows and still well under
the 20 mm tolerance of a site."""
MEASURED_RADIUS_M: Final = 0.005
"""Radius of the measured-surface share, as the landing stage computes it."""
MAX_OFFSET_MM: Final = (400.0, 300.0)
"""Largest |up_mm|, |across_mm| a map may give (``formats.sitemap`` validation): beyond, no site."""


@dataclass(frozen=True, kw_only=True, eq=False)
class Placement:
    """Where a site lands.

    Attributes
    ----------
    position, normal : ndarray, shape (3,)
        Surface point and outward unit normal, ``base``.
    up_mm, across_mm : float
        The site's offsets in the body frame.
    tilt_deg : float
        Angle between the normal and the body's anterior axis.
    measured_fraction : float
        Share of the surface within 5 mm that was measured rather than interpolated.

    """

    position: Vector
    normal: Vector
    up_mm: float
    across_mm: float
    tilt_deg: float
    measured_fraction: float


def outward_of(T_base_colors: Sequence[FloatArray]) -> FloatArray:
    """Mean viewing direction reversed: from the body towards the cameras (as landing uses)."""
    out = -np.mean([T[:3, 2] for T in T_base_colors], axis=0)
    return np.asarray(out / float(np.linalg.norm(out)), dtype=np.float64)


class BodySurface:
    """The reconstructed surface with the body frame, for moving and checking sites.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        ``surface.ply``'s points, ``base``.
    frame : BodyFrame
        The targets' body frame (from the landmarks).
    outward : ndarray, shape (3,)
        From the body towards the cameras (:func:`outward_of`).
    anchors : ndarray, shape (M, 3)
        Points known to lie on the patient: the landmarks and processing's sites.

    """

    def __init__(
        self, points: FloatArray, frame: BodyFrame, outward: FloatArray, anchors: FloatArray
    ) -> None:
        self.frame = frame
        self.height_field = HeightFieldSurface(points, outward)
        self._cloud = cKDTree(points)
        hf = self.height_field
        n = len(hf.vertices)
        tri = hf.triangles
        edges = coo_matrix(
            (
                np.ones(2 * len(tri)),
                (np.concatenate([tri[:, 0], tri[:, 1]]), np.concatenate([tri[:, 1], tri[:, 2]])),
            ),
            shape=(n, n),
        )
        _, labels = connected_components(edges, directed=False)
        used = np.unique(tri.ravel())
        self._vertex_ids = used
        self._vertices = cKDTree(hf.vertices[used])
        self._labels = labels
        self.body_components = frozenset(
            self._component(p) for p in np.asarray(anchors, dtype=np.float64).reshape(-1, 3)
        )

    def _component(self, point: FloatArray) -> int:
        _, i = self._vertices.query(point)
        return int(self._labels[self._vertex_ids[int(i)]])

    def surface_distance(self, position: npt.ArrayLike) -> float:
        """Distance (m) from ``position`` to the nearest point of the reconstructed cloud."""
        d, _ = self._cloud.query(np.asarray(position, dtype=np.float64).reshape(3))
        return float(d)

    def problem(self, position: npt.ArrayLike) -> str | None:
        """Why ``position`` is not on the body's reconstructed surface, or ``None`` if it is."""
        p = np.asarray(position, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(p)):
            return "it has no position on the surface"
        distance = self.surface_distance(p)
        if distance > MAX_SURFACE_DISTANCE_M:
            return (
                f"it lies {distance * 1e3:.1f} mm from the reconstructed surface (at most "
                f"{MAX_SURFACE_DISTANCE_M * 1e3:g} mm)"
            )
        if self._component(p) not in self.body_components:
            return "it lies on scanned surface that is not connected to the patient's chest"
        return None

    def place(self, name: str, up_mm: float, across_mm: float) -> Placement:
        """The site ``name`` at body-frame offsets, by the map's projection.

        Raises
        ------
        EditRefusedError
            The offsets leave the map's range, the ray misses the surface, or the point is not
            on the body (:meth:`problem`).

        """
        if not (math.isfinite(up_mm) and math.isfinite(across_mm)) or (
            abs(up_mm) > MAX_OFFSET_MM[0] or abs(across_mm) > MAX_OFFSET_MM[1]
        ):
            raise EditRefusedError(
                f"{name}: offsets up {up_mm:.0f} mm, across {across_mm:.0f} mm are outside what "
                f"a site may be (|up| <= {MAX_OFFSET_MM[0]:g}, |across| <= {MAX_OFFSET_MM[1]:g})"
            )
        site = Site(
            name=name,
            groups=(),
            up_mm=up_mm,
            across_mm=across_mm,
            tolerance_mm=0.0,
            reference="",
            source="moved on the review page",
        )
        (located,) = project_sites(self.frame, [site], self.height_field.cast)
        if not located.hit:
            raise EditRefusedError(
                f"{name}: nothing of the reconstructed surface lies there (up {up_mm:.0f} mm, "
                f"across {across_mm:.0f} mm): the site would be off the scanned body; move it "
                "back onto the chest"
            )
        why = self.problem(located.position)
        if why is not None:
            raise EditRefusedError(f"{name} cannot go there: {why}; move it onto the chest")
        cos = float(np.clip(located.normal @ self.frame.anterior, -1.0, 1.0))
        return Placement(
            position=located.position,
            normal=located.normal,
            up_mm=float(up_mm),
            across_mm=float(across_mm),
            tilt_deg=math.degrees(math.acos(cos)),
            measured_fraction=self.height_field.measured_near(located.position, MEASURED_RADIUS_M),
        )

    def place_at_pixel(self, name: str, view: ColourView, u: float, v: float) -> Placement:
        """The site ``name`` where pixel ``(u, v)`` of ``view`` sees the surface.

        Raises
        ------
        EditRefusedError
            The pixel is outside the image, its ray misses the surface, or :meth:`place` refuses.

        """
        width, height = view.size
        if not (math.isfinite(u) and math.isfinite(v) and 0 <= u < width and 0 <= v < height):
            raise EditRefusedError(f"{name}: pixel ({u}, {v}) is outside view {view.index}")
        origin, direction = view.ray(u, v)
        t, _ = self.height_field.cast(origin.reshape(1, 3), direction.reshape(1, 3))
        if not np.isfinite(t[0]):
            raise EditRefusedError(
                f"{name}: view {view.index} sees no reconstructed surface at pixel "
                f"({u:.0f}, {v:.0f}); drop the site on the chest"
            )
        hit = origin + float(t[0]) * direction
        up_mm, across_mm, _ = self.frame.offsets_mm(hit.reshape(1, 3))[0]
        return self.place(name, float(up_mm), float(across_mm))
