"""The rig's layout: where the bed is and where a body lies on it, in the robot's ``base`` frame.

Default layout (decided here, matched to ``rig.scan_poses``):

* The patient lies **supine** with the head towards the robot: body +y (head) = base +y,
  body +z (anterior) = base +z (up), so the patient's left (body +x) = base +x and the paper's
  camera positions x = -200..200 mm across the body run along base x. With no perturbation the
  body frame is the base frame shifted: ``T_base_body`` is a pure translation.
* The body's **chest point** (:attr:`PlacedBody.T_base_chest`: on the midline, halfway between
  the nipple line and the navel, at the height of the highest point of the chest) lands at
  base (0, -0.55 m). ``rig.scan_poses`` found every scan pose at 250-350 mm reachable for
  chest tops at y = -0.30..-0.65 m and z = -0.10..+0.20 m; -0.55 m rather than the middle of
  that band keeps the neck stump (about 0.37 m headwards of the chest point) at least 9 cm
  from the base axis, clear of the robot's base (radius 0.075 m), for every placement.
  Halfway to the navel rather than on the nipple line, so that one view centred on it can hold
  the navel and both nipples: the depth sensor's 55 deg across the body's long axis does from
  250 mm, and so does the colour sensor with its long (70 deg) side along the body, which is
  how ``rig.scan_poses`` rolls it (its short 43 deg side would need about 300 mm: the
  landmarks sit +-0.12 m from the chest point on an average man).
* The **bed top** is 0.15 m below the robot's base plate (the robot stands on a pedestal at the
  head end): a chest 0.20-0.30 m deep puts the chest top at base z = 0.05-0.15 m, well inside
  the checked band.
* The bed is 0.70 m wide, 2.0 m long and 0.10 m thick (only its top matters to the camera) and
  starts 0.10 m in front of the base axis, just clear of the robot's base.

Placements vary as the paper's twelve random mannequin placements did: a uniform shift of up to
+-30 mm along each bed axis and a yaw of up to +-5 deg about the vertical through the chest
point (:class:`PlacementRanges`), drawn from a seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

import numpy as np
import numpy.typing as npt

from formats.geometry import Matrix, make_transform, transform_points
from simulator.bodies.body import Body, Landmarks
from simulator.bodies.breathing import BreathingAnchors, BreathingField, BreathingParams
from simulator.bodies.errors import BodyError
from simulator.scene import DisplacementField, SceneMesh, StillScene

FloatArray = npt.NDArray[np.float64]

BED_RGB: Final = (0.86, 0.89, 0.92)
"""A pale blue-grey sheet."""
BED_REFLECTIVITY: Final = 0.75


@dataclass(frozen=True, kw_only=True)
class PlacementRanges:
    """Bounds of the random placement perturbation (uniform in each).

    Attributes
    ----------
    shift_x_m, shift_y_m : float
        Maximum shift across the bed (base x) and along it (base y).
    yaw_deg : float
        Maximum rotation about the vertical through the chest point.

    """

    shift_x_m: float = 0.03
    shift_y_m: float = 0.03
    yaw_deg: float = 5.0

    def __post_init__(self) -> None:
        for name, hi in (("shift_x_m", 0.2), ("shift_y_m", 0.2), ("yaw_deg", 45.0)):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= hi):
                raise BodyError(f"placement range {name} = {value!r} is outside 0..{hi:g}")


@dataclass(frozen=True, kw_only=True)
class RigLayout:
    """Where the bed and the body are in ``base`` (metres); defaults in the module docstring.

    Attributes
    ----------
    chest_xy_m : tuple of float
        Base (x, y) of the body's chest point with no perturbation.
    bed_top_z_m : float
        Height of the mattress top in base.
    bed_size_m : tuple of float
        Bed width (base x), length (base y) and thickness.
    bed_head_end_y_m : float
        Base y of the bed's head end (the end towards the robot).
    ranges : PlacementRanges
        Random placement perturbation.

    """

    chest_xy_m: tuple[float, float] = (0.0, -0.55)
    bed_top_z_m: float = -0.15
    bed_size_m: tuple[float, float, float] = (0.70, 2.0, 0.10)
    bed_head_end_y_m: float = -0.10
    ranges: PlacementRanges = field(default_factory=PlacementRanges)

    def __post_init__(self) -> None:
        values = (*self.chest_xy_m, self.bed_top_z_m, *self.bed_size_m, self.bed_head_end_y_m)
        if not all(math.isfinite(v) for v in values):
            raise BodyError(f"rig layout values must be finite, got {self}")
        if min(self.bed_size_m) <= 0.0:
            raise BodyError(f"bed size {self.bed_size_m} m must be positive")
        if math.hypot(*self.chest_xy_m) > 0.85:
            raise BodyError(
                f"chest point {self.chest_xy_m} m is {math.hypot(*self.chest_xy_m):.2f} m from "
                "the base axis, beyond the UR5e's 0.85 m reach; move it towards the robot"
            )


@dataclass(frozen=True, kw_only=True)
class Placement:
    """One placement perturbation (what was drawn)."""

    shift_x_m: float
    shift_y_m: float
    yaw_deg: float
    seed: int | None

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-ready values."""
        return {
            "shift_x_mm": round(self.shift_x_m * 1000.0, 4),
            "shift_y_mm": round(self.shift_y_m * 1000.0, 4),
            "yaw_deg": round(self.yaw_deg, 6),
            "seed": self.seed,
        }


def draw_placement(ranges: PlacementRanges, seed: int | None) -> Placement:
    """A random placement from ``seed`` (``None``: the nominal placement, no perturbation)."""
    if seed is None:
        return Placement(shift_x_m=0.0, shift_y_m=0.0, yaw_deg=0.0, seed=None)
    rng = np.random.default_rng([seed, 3])
    u = rng.uniform(-1.0, 1.0, size=3)
    return Placement(
        shift_x_m=float(u[0] * ranges.shift_x_m),
        shift_y_m=float(u[1] * ranges.shift_y_m),
        yaw_deg=float(u[2] * ranges.yaw_deg),
        seed=seed,
    )


def chest_point_body(body: Body) -> FloatArray:
    """The body's chest point in its own frame, shape (3,).

    On the midline halfway between the nipple midpoint and the navel (in the frontal plane), at
    the height of the highest point of the chest and abdomen front (between the navel and a
    little above the nipples): the point the scan poses look at and measure their heights from.
    """
    lm = body.landmarks
    mid = 0.5 * (lm.nipple_midpoint + lm.navel)
    v = body.mesh.vertices
    span = float(np.linalg.norm(lm.nipple_midpoint - lm.navel))
    y_lo = float(lm.navel[1]) - 0.02
    y_hi = float(lm.nipple_midpoint[1]) + 0.5 * span
    half = 0.6 * float(np.linalg.norm(lm.nipple_left - lm.nipple_right))
    region = (v[:, 1] >= y_lo) & (v[:, 1] <= y_hi) & (np.abs(v[:, 0] - mid[0]) <= half)
    if not np.any(region):
        raise BodyError("the body mesh has no surface around its landmarks; check the landmarks")
    return np.array([mid[0], mid[1], float(v[region, 2].max())])


def bed_mesh(layout: RigLayout) -> SceneMesh:
    """The bed as a closed box in ``base`` (12 triangles, outward normals)."""
    w, length, thick = layout.bed_size_m
    x0, x1 = -w / 2.0, w / 2.0
    y1 = layout.bed_head_end_y_m
    y0 = y1 - length
    z1 = layout.bed_top_z_m
    z0 = z1 - thick
    corners = np.array(
        [[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)], dtype=np.float64
    )  # index = 4 * (z is top) + 2 * (y is head) + (x is left)
    quads = [
        (4, 5, 7, 6),  # top (+z)
        (0, 2, 3, 1),  # bottom (-z)
        (0, 1, 5, 4),  # foot end (-y)
        (2, 6, 7, 3),  # head end (+y)
        (0, 4, 6, 2),  # right side (-x)
        (1, 3, 7, 5),  # left side (+x)
    ]
    tris = []
    for a, b, c, d in quads:
        tris += [(a, b, c), (a, c, d)]
    n = len(corners)
    return SceneMesh(
        vertices=corners,
        triangles=np.asarray(tris, dtype=np.int32),
        vertex_colors=np.tile(np.asarray(BED_RGB), (n, 1)),
        reflectivity=np.full(n, BED_REFLECTIVITY),
    )


@dataclass(frozen=True, kw_only=True)
class PlacedBody:
    """A body lying on the bed in ``base``: what the virtual rig renders and touches.

    Attributes
    ----------
    body : Body
        The body in its own frame.
    layout : RigLayout
        The rig layout used.
    placement : Placement
        The perturbation drawn.
    T_base_body : ndarray, shape (4, 4)
        Pose of the body frame in ``base``.
    T_base_chest : ndarray, shape (4, 4)
        The chest point (:func:`chest_point_body`) with the body's axes, in ``base``: the
        ``T_base_chest`` that ``rig.scan_poses.scan_poses`` takes.
    body_mesh : SceneMesh
        The body alone in ``base`` (the contact model's surface).
    bed : SceneMesh
        The bed in ``base``.
    scene : SceneMesh
        Body and bed merged: what the camera renders.
    landmarks : Landmarks
        True landmarks in ``base`` at rest.
    breathing : DisplacementField
        Motion of the scene in ``base`` (:class:`StillScene` when breathing is off).
    breathing_params : BreathingParams or None
        ``None`` when breathing is off.
    breathing_anchors : BreathingAnchors
        Where the field's chest and abdomen zones are (body frame).

    """

    body: Body
    layout: RigLayout
    placement: Placement
    T_base_body: Matrix
    T_base_chest: Matrix
    body_mesh: SceneMesh
    bed: SceneMesh
    scene: SceneMesh
    landmarks: Landmarks
    breathing: DisplacementField
    breathing_params: BreathingParams | None
    breathing_anchors: BreathingAnchors

    @property
    def T_base_chest_planned(self) -> Matrix:
        """The chest point a scan is planned around: what the operator knows, not the truth.

        The recorder does not know the random placement: it uses the layout's nominal chest
        point (base x, y) with the body axes along base, at the chest's height above the bed
        (what an operator sets), so the placement shows in the views as in the paper.
        """
        x, y = self.layout.chest_xy_m
        return make_transform(np.eye(3), [x, y, float(self.T_base_chest[2, 3])])

    def landmarks_at(self, t_s: float) -> Landmarks:
        """True landmarks in ``base`` at time ``t_s`` (moved by breathing)."""
        p = self.landmarks.as_array()
        return Landmarks.from_array(p + self.breathing.displacement(p, t_s))


def breathing_anchors(body: Body) -> BreathingAnchors:
    """The breathing field's zones for ``body`` (from its landmarks and support plane)."""
    lm = body.landmarks
    nipple_z = float(lm.nipple_midpoint[2])
    half = 0.5 * float(np.linalg.norm(lm.nipple_left - lm.nipple_right)) / 0.72
    return BreathingAnchors(
        nipple_y=float(lm.nipple_midpoint[1]),
        navel_y=float(lm.navel[1]),
        support_z=body.support_z_m,
        # Full motion from three quarters of the nipples' height up: the nipples move by exactly
        # the configured amplitude, the flanks less, the back not at all.
        front_z=body.support_z_m + 0.75 * (nipple_z - body.support_z_m),
        # The nipples sit at about 72 % of the chest's half-breadth (210 / 289 mm in ANSUR men).
        half_width=half,
    )


def place_body(
    body: Body,
    layout: RigLayout | None = None,
    seed: int | None = 0,
    *,
    breathing: BreathingParams | bool = True,
) -> PlacedBody:
    """Lay ``body`` supine on the bed of ``layout`` with a random placement from ``seed``.

    Parameters
    ----------
    body : Body
        From :func:`~simulator.bodies.body.make_body` or ``load_mesh_body``.
    layout : RigLayout, optional
        Default :class:`RigLayout()`.
    seed : int or None
        Seed of the placement perturbation and (unless given) of the breathing parameters;
        ``None`` places the body exactly at the nominal position.
    breathing : BreathingParams or bool
        ``True`` draws breathing parameters from the seed, ``False`` switches breathing off
        (the scene's field is :class:`simulator.scene.StillScene`).

    """
    lay = layout or RigLayout()
    placement = draw_placement(lay.ranges, seed)
    chest_body = chest_point_body(body)
    yaw = math.radians(placement.yaw_deg)
    R = np.array(
        [[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0, 0, 1.0]]
    )
    chest_base = np.array(
        [
            lay.chest_xy_m[0] + placement.shift_x_m,
            lay.chest_xy_m[1] + placement.shift_y_m,
            lay.bed_top_z_m + (chest_body[2] - body.support_z_m),
        ]
    )
    # Rotate about the chest point, then put the support plane on the bed top.
    T_base_body = make_transform(R, chest_base - R @ chest_body)
    T_base_chest = make_transform(R, chest_base)
    body_mesh = SceneMesh(
        vertices=transform_points(T_base_body, body.mesh.vertices),
        triangles=body.mesh.triangles,
        vertex_colors=body.mesh.vertex_colors,
        reflectivity=body.mesh.reflectivity,
    )
    bed = bed_mesh(lay)
    anchors = breathing_anchors(body)
    params: BreathingParams | None
    if breathing is False:
        params = None
        field_: DisplacementField = StillScene()
    else:
        params = (
            breathing
            if isinstance(breathing, BreathingParams)
            else BreathingParams.sample(0 if seed is None else seed)
        )
        field_ = BreathingField(params, anchors, T_base_body)
    return PlacedBody(
        body=body,
        layout=lay,
        placement=placement,
        T_base_body=T_base_body,
        T_base_chest=T_base_chest,
        body_mesh=body_mesh,
        bed=bed,
        scene=SceneMesh.merge([body_mesh, bed]),
        landmarks=body.landmarks.transformed(T_base_body),
        breathing=field_,
        breathing_params=params,
        breathing_anchors=anchors,
    )
