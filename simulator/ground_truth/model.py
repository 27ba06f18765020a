"""The ground truth of a simulated body and how it is computed.

Two truths, on purpose. The *map* sites (``sites``) follow the shared definition in
:mod:`formats.sitemap`, applied to the true landmarks and ray-cast on the true mesh: what
``processing`` (detected landmarks, reconstructed surface, same code) can at best reach, so its
own error is measured against exactly what it estimates. The *acoustic* sites
(``acoustic_sites``) are where each sound is truly heard, from the body's drawn rib cage
(:mod:`simulator.anatomy`), independent of the map: the clinical error is measured against them.
A map site whose ray misses the body is listed in ``sites_missed`` (the pipeline's problem to
flag), never a reason to refuse the body. All values are at rest (breathing at the end of
expiration); :meth:`GroundTruth.sites_at` and :meth:`GroundTruth.landmarks_at` move them with the
breathing field as material points of the skin.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from formats.geometry import Matrix, check_transform, invert, transform_points
from formats.sitemap import BodyFrame, SiteMap, builtin_site_map, locate_sites
from simulator.anatomy import AcousticSite, acoustic_sites, thorax_of
from simulator.bodies.body import Landmarks
from simulator.bodies.breathing import BreathingAnchors, BreathingField, BreathingParams
from simulator.bodies.meshing import MeshRaycaster
from simulator.errors import SimulationError

if TYPE_CHECKING:
    from simulator.bodies.layout import PlacedBody
from simulator.scene import DisplacementField, StillScene

FloatArray = npt.NDArray[np.float64]


class GroundTruthError(SimulationError):
    """A ground-truth file is missing, malformed or from a newer schema."""


@dataclass(frozen=True, kw_only=True)
class TrueSite:
    """One auscultation site on the true surface, at rest.

    Attributes
    ----------
    name : str
        Map site name.
    groups : tuple of str
        Map groups.
    up_mm, across_mm, tolerance_mm : float
        The map entry it was placed from.
    position, normal : ndarray, shape (3,)
        Surface point and outward unit normal in ``base``.
    position_body, normal_body : ndarray, shape (3,)
        The same in the body frame.
    planar : ndarray, shape (3,)
        Its planar position in the landmark frontal plane, in ``base``.

    """

    name: str
    groups: tuple[str, ...]
    up_mm: float
    across_mm: float
    tolerance_mm: float
    position: FloatArray
    normal: FloatArray
    position_body: FloatArray
    normal_body: FloatArray
    planar: FloatArray


@dataclass(frozen=True, kw_only=True)
class SurfaceRef:
    """The true surface file beside the ground truth."""

    file: str
    sha256: str
    frame: str
    vertices: int
    triangles: int


@dataclass(frozen=True, kw_only=True)
class GroundTruth:
    """Everything the simulator knows that a real session would not.

    Attributes
    ----------
    body : dict
        How the body was made (``BodyParams.as_dict()``: sex, seed, dimensions, appearance).
    placement : dict
        The drawn perturbation and the rig layout.
    T_base_body, T_base_chest : ndarray, shape (4, 4)
        Body frame and chest point in ``base``.
    landmarks, landmarks_body : Landmarks
        True nipples and navel in ``base`` and in the body frame.
    landmark_normals : Landmarks
        Outward unit normals at the landmarks, ``base``.
    body_frame : BodyFrame
        The landmark body frame (``formats.sitemap``) of the true landmarks, in ``base``.
    sites : tuple of TrueSite
        The map's sites on the true landmarks and surface, in map order (those that hit).
    site_map : dict
        The map they were placed from (``SiteMap.as_dict()``).
    breathing : BreathingParams or None
        ``None`` when breathing was off.
    breathing_anchors : BreathingAnchors
        Zones of the breathing field (body frame).
    surface : SurfaceRef or None
        The true surface file, when written.
    T_tool0_camera : ndarray, shape (4, 4), or None
        The *true* hand-eye transform of the simulated rig (set by the session generator).
    session : dict
        Free-form facts the session generator adds (e.g. its id and the SHA-256 of
        ``session.mcap``).
    acoustic_sites : tuple of AcousticSite
        Where each site is truly heard (the anatomical truth; empty in schema 1.0 files).
    sites_missed : tuple of str
        Map sites whose ray missed the true surface (not in ``sites``).
    anatomy : dict or None
        The drawn rib cage (``Thorax.as_dict()``, plus ``sex_drawn``); None in 1.0 files.

    """

    body: dict[str, object]
    placement: dict[str, object]
    T_base_body: Matrix
    T_base_chest: Matrix
    landmarks: Landmarks
    landmarks_body: Landmarks
    landmark_normals: Landmarks
    body_frame: BodyFrame
    sites: tuple[TrueSite, ...]
    site_map: dict[str, object]
    breathing: BreathingParams | None
    breathing_anchors: BreathingAnchors
    surface: SurfaceRef | None = None
    T_tool0_camera: Matrix | None = None
    session: dict[str, object] | None = None
    acoustic_sites: tuple[AcousticSite, ...] = ()
    sites_missed: tuple[str, ...] = ()
    anatomy: dict[str, object] | None = None

    def site(self, name: str) -> TrueSite:
        """The true site called ``name``."""
        for s in self.sites:
            if s.name == name:
                return s
        raise GroundTruthError(
            f"the ground truth has no site {name!r}; it has {[s.name for s in self.sites]}"
        )

    def acoustic_site(self, name: str) -> AcousticSite:
        """The acoustic (anatomical) site called ``name``."""
        for s in self.acoustic_sites:
            if s.name == name:
                return s
        raise GroundTruthError(
            f"the ground truth has no acoustic site {name!r}; it has "
            f"{[s.name for s in self.acoustic_sites]} (files of schema 1.0 have none)"
        )

    def breathing_field(self) -> DisplacementField:
        """The breathing displacement field in ``base`` (still when breathing was off)."""
        if self.breathing is None:
            return StillScene()
        return BreathingField(self.breathing, self.breathing_anchors, self.T_base_body)

    def sites_at(self, t_s: float) -> dict[str, FloatArray]:
        """True site positions (3,) in ``base`` at time ``t_s``, moved by breathing."""
        if not self.sites:
            return {}
        p = np.stack([s.position for s in self.sites])
        moved = p + self.breathing_field().displacement(p, t_s)
        return {s.name: moved[i] for i, s in enumerate(self.sites)}

    def landmarks_at(self, t_s: float) -> Landmarks:
        """True landmarks in ``base`` at time ``t_s``."""
        p = self.landmarks.as_array()
        return Landmarks.from_array(p + self.breathing_field().displacement(p, t_s))


def compute_ground_truth(
    placed: PlacedBody,
    site_map: SiteMap | None = None,
    *,
    T_tool0_camera: npt.ArrayLike | None = None,
) -> GroundTruth:
    """True sites of a placed body, from its true landmarks on its true mesh (at rest).

    Parameters
    ----------
    placed : simulator.bodies.PlacedBody
        The body on the bed.
    site_map : SiteMap, optional
        Default: the built-in map (valves, Erb's point, anterior lung sites).
    T_tool0_camera : array_like, shape (4, 4), optional
        The true hand-eye transform, if known already.

    A map site whose ray misses the body (the map does not fit it) is left out of ``sites``
    and named in ``sites_missed``; the acoustic truth exists for every body.

    """
    smap = site_map or builtin_site_map()
    mesh = placed.body_mesh
    caster = MeshRaycaster(mesh.vertices, mesh.triangles)
    lm = placed.landmarks
    frame, located = locate_sites(
        lm.nipple_left, lm.nipple_right, lm.navel, smap.sites, caster.cast,
        outward=placed.T_base_body[:3, 2],
    )  # fmt: skip
    missed = tuple(s.site.name for s in located if not s.hit)
    thorax, sex_drawn = thorax_of(placed.body.params)
    T_body_base = invert(placed.T_base_body)
    R = T_body_base[:3, :3]
    sites = tuple(
        TrueSite(
            name=s.site.name,
            groups=s.site.groups,
            up_mm=s.site.up_mm,
            across_mm=s.site.across_mm,
            tolerance_mm=s.site.tolerance_mm,
            position=s.position,
            normal=s.normal,
            position_body=transform_points(T_body_base, s.position)[0],
            normal_body=R @ s.normal,
            planar=s.planar,
        )
        for s in located
        if s.hit
    )
    R_base_body = placed.T_base_body[:3, :3]
    normals_base = placed.body.landmark_normals.as_array() @ R_base_body.T
    return GroundTruth(
        body=placed.body.params.as_dict(),
        placement={
            **placed.placement.as_dict(),
            "layout": {
                "chest_xy_m": list(placed.layout.chest_xy_m),
                "bed_top_z_m": placed.layout.bed_top_z_m,
                "bed_size_m": list(placed.layout.bed_size_m),
                "bed_head_end_y_m": placed.layout.bed_head_end_y_m,
                "ranges": {
                    "shift_x_m": placed.layout.ranges.shift_x_m,
                    "shift_y_m": placed.layout.ranges.shift_y_m,
                    "yaw_deg": placed.layout.ranges.yaw_deg,
                },
            },
        },
        T_base_body=placed.T_base_body,
        T_base_chest=placed.T_base_chest,
        landmarks=lm,
        landmarks_body=placed.body.landmarks,
        landmark_normals=Landmarks.from_array(normals_base),
        body_frame=frame,
        sites=sites,
        site_map=smap.as_dict(),
        breathing=placed.breathing_params,
        breathing_anchors=placed.breathing_anchors,
        T_tool0_camera=None
        if T_tool0_camera is None
        else check_transform(T_tool0_camera, name="T_tool0_camera"),
        acoustic_sites=acoustic_sites(placed, thorax),
        sites_missed=missed,
        anatomy={**thorax.as_dict(), "sex_drawn": sex_drawn},
    )
