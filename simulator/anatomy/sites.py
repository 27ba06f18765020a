"""Where each site is truly heard on a body's skin: the acoustic truth, independent of the map.

:func:`acoustic_sites` places every site from the body's drawn :class:`~simulator.anatomy.thorax.
Thorax` (clinical definitions, ``anatomy.md``): the aortic and pulmonary areas at the 2nd ICS on
the right and left sternal border, Erb's point at the left 3rd, the tricuspid area at the left
lower sternal border (4th or 5th ICS), the mitral area at the apex, and the anterior lung zones
of the built-in map (2nd ICS at the midclavicular line, 4th ICS between the sternal border and
the MCL, 6th ICS at the anterior axillary line). The rib cage is anchored to the skin by the
nipple: the nipples' mean height is the drawn nipple level, at the nipples' distance from the
midline (the nipple midpoint). Each point is projected onto the true surface along the body's
anterior axis; a ray that misses (a site beside a narrow or oddly shaped mesh) takes the closest
surface point instead, so every body has every acoustic site.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np
import numpy.typing as npt

from formats.geometry import invert, transform_points
from simulator.anatomy.sound import area_radius_mm
from simulator.anatomy.thorax import AXILLARY_BEYOND_MCL_MM, Covariates, Thorax, draw_thorax
from simulator.bodies.anthropometry import Sex
from simulator.bodies.meshing import MeshRaycaster

if TYPE_CHECKING:
    from simulator.bodies.body import BodyParams
    from simulator.bodies.layout import PlacedBody

FloatArray = npt.NDArray[np.float64]

ANATOMY_STREAM: Final = 13
"""The anatomy's random stream of a body seed (``default_rng([seed, 13])``), apart from the
streams of its shape and skin, so adding the anatomy changed no existing body."""

SOURCE_DEPTH_MM: Final = {
    "aortic": 30.0,
    "pulmonary": 20.0,
    "erb": 20.0,
    "tricuspid": 15.0,
    "mitral": 5.0,
}
"""*Chosen*: how far each site's source lies behind the inner chest wall (the apex touches the
wall; the aortic valve is deepest). Lung zones: :data:`LUNG_SOURCE_DEPTH_MM`."""
LUNG_SOURCE_DEPTH_MM: Final = 15.0
"""*Chosen*: depth of a lung zone's breath sounds behind the inner wall."""
PARASTERNAL_WALL_FACTOR: Final = 0.8
"""*Chosen*: the chest wall at the sternal border relative to the 2nd ICS at the MCL (the
published figure); less pectoral muscle and fat over the sternum's edge."""


@dataclass(frozen=True, kw_only=True)
class AcousticSite:
    """One site where it is truly heard, on the true surface at rest.

    Attributes
    ----------
    name : str
        Site name (the map's names: ``aortic``, ``mitral``, ``lung_upper_left``, ...).
    position, normal : ndarray, shape (3,)
        Skin point and outward unit normal, ``base``.
    position_body, normal_body : ndarray, shape (3,)
        The same in the body frame.
    ics : int
        The intercostal space it lies over.
    chest_wall_mm, source_depth_mm : float
        Chest-wall thickness there, and how far behind the inner wall its source is.
    area_radius_mm : float
        The listening area: the skin within 3 dB of the best (:mod:`simulator.anatomy.sound`).

    """

    name: str
    position: FloatArray
    normal: FloatArray
    position_body: FloatArray
    normal_body: FloatArray
    ics: int
    chest_wall_mm: float
    source_depth_mm: float
    area_radius_mm: float


def thorax_of(params: BodyParams) -> tuple[Thorax, bool]:
    """The body's rib cage, drawn from its seed; and whether its sex was drawn too (unknown)."""
    rng = np.random.default_rng([params.seed, ANATOMY_STREAM])
    sex = params.sex
    drawn_sex = sex is None
    if sex is None:
        sex = list(Sex)[int(rng.integers(len(Sex)))]
    dims = params.dimensions
    breast = params.features_mm.get("breast_projection") if sex is Sex.FEMALE else None
    covariates = Covariates(
        stature_mm=None if dims is None else dims.stature,
        waist_circumference_mm=None if dims is None else dims.waist_circumference,
        breast_projection_mm=breast or None,
    )
    return draw_thorax(sex, rng, covariates), drawn_sex


def site_layout(thorax: Thorax) -> dict[str, tuple[float, int, float]]:
    """Per site: lateral position (mm, patient's left +), ICS, chest-wall thickness (mm)."""
    border = thorax.sternum_width_mm / 2.0
    mcl = thorax.mcl_mm
    para = PARASTERNAL_WALL_FACTOR * thorax.chest_wall_mm
    wall = thorax.chest_wall_mm
    out = {
        "aortic": (-border, 2, para),
        "pulmonary": (border, 2, para),
        "erb": (border, 3, para),
        "tricuspid": (border, thorax.tricuspid_ics, para),
        "mitral": (thorax.apex_lateral_mm, thorax.apex_ics, wall),
    }
    for side, sign in (("left", 1.0), ("right", -1.0)):
        out[f"lung_upper_{side}"] = (sign * mcl, 2, wall)
        out[f"lung_middle_{side}"] = (sign * (border + mcl) / 2.0, 4, wall)
        out[f"lung_lower_{side}"] = (sign * (mcl + AXILLARY_BEYOND_MCL_MM), 6, wall)
    return out


def acoustic_sites(placed: PlacedBody, thorax: Thorax) -> tuple[AcousticSite, ...]:
    """Every site of :func:`site_layout` on the placed body's true surface (``base``, at rest)."""
    lm = placed.body.landmarks
    midline_x = float(lm.nipple_midpoint[0])
    nipple_y = float(lm.nipple_midpoint[1])
    nipple_lateral = 1000.0 * 0.5 * float(lm.nipple_left[0] - lm.nipple_right[0])
    nipple_depth = thorax.depth_mm(thorax.nipple_level, nipple_lateral)
    layout = site_layout(thorax)
    front_z = float(np.max(placed.body.mesh.vertices[:, 2])) + 0.3
    planar = np.array(
        [
            [
                midline_x + lateral / 1000.0,
                nipple_y - (thorax.depth_mm(ics, lateral) - nipple_depth) / 1000.0,
                front_z,
            ]
            for lateral, ics, _ in layout.values()
        ]
    )
    T = placed.T_base_body
    anterior = T[:3, 2]
    origins = transform_points(T, planar)
    caster = MeshRaycaster(placed.body_mesh.vertices, placed.body_mesh.triangles)
    t, normals = caster.cast(origins, np.broadcast_to(-anterior, origins.shape).copy())
    positions = origins - np.where(np.isfinite(t), t, 0.0)[:, None] * anterior
    miss = ~np.isfinite(t)
    if np.any(miss):
        # Beside the body: the nearest skin instead (the truth exists for every body).
        below = transform_points(T, planar[miss] - np.array([0.0, 0.0, 0.3]))
        positions[miss], normals[miss] = caster.closest_points(below)
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    normals[normals @ anterior < 0] *= -1.0
    T_body_base = invert(T)
    body_points = transform_points(T_body_base, positions)
    sites = []
    for i, (name, (_, ics, wall)) in enumerate(layout.items()):
        depth = SOURCE_DEPTH_MM.get(name, LUNG_SOURCE_DEPTH_MM)
        sites.append(
            AcousticSite(
                name=name,
                position=positions[i],
                normal=normals[i],
                position_body=body_points[i],
                normal_body=T_body_base[:3, :3] @ normals[i],
                ics=ics,
                chest_wall_mm=wall,
                source_depth_mm=depth,
                area_radius_mm=area_radius_mm(depth, wall),
            )
        )
    return tuple(sites)
