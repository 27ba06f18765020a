"""The paper's scan poses: where the camera goes to photograph the chest, as flange poses + joints.

Seed paper §III: point clouds are taken at five camera positions, x = -200, -100, 0, 100 and
200 mm across the body (the body's left-right axis, through the chest centre), at one of three
heights, 250, 300 or 350 mm above the top of the chest.

What the paper leaves open, decided here:

* **Aim.** By default (:attr:`Aim.HALFWAY`) the camera's optical axis points at the point
  halfway between the chest top and the point below the camera, so the outer views tilt inwards
  (about 18 deg at 200 mm / 300 mm): neighbouring views overlap on most of their image, which
  multi-way registration needs, and together they see the chest from flank to flank, where the
  landmarks lie (nipples about 110 mm either side of the midline). :attr:`Aim.CENTRE` (every
  view at the chest top, 34 deg at 200 mm, as up to 2026-12) saw no further than about 120 mm
  from the midline with the image's short side across the body; :attr:`Aim.DOWN` (optical axis
  along the body's posterior direction) is available.
* **Roll.** The image's long side runs along the body: its x axis (+x of the optical frame)
  points towards the patient's head, so its +y (down in the image) points to the patient's
  left. The views step *across* the body, so their motion covers the body's breadth; only the
  field of view can cover its length, and the L515's colour camera sees 70 deg on its long side
  but 43 deg on its short one. With the short side along the body (as up to 2026-12) a man's
  nipples and navel, 200-290 mm apart, did not fit a 300 mm view once the body lay 30 mm off
  its marks, and the landmarks of 3 in 12 generated bodies were in no view at all.
* **Order and branch.** The poses run from -x to +x; each joint solution is the IK branch nearest
  the previous pose's (the first nearest ``q_ref``), so consecutive moves are short and stay on
  one arm configuration, and every solution keeps clear of singularities.

The body's placement is an input (``T_base_chest``), not decided here: the phantom generator or
the operator places the body; this module only turns a placement into reachable poses. The
project's default layout is the patient supine with the head towards the robot base (body +y =
base +y, so the patient's left is base +x) and the chest top about 0.45 m in front of the base
(base -y); :data:`HOME_Q_REFERENCE` is the matching elbow-up, camera-down arm configuration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from formats.geometry import Matrix, Vector, check_transform, invert, make_transform
from rig.errors import KinematicsError
from rig.kinematics import (
    UR5E_DH,
    UR5E_LIMITS,
    DhParameters,
    JointLimits,
    SingularityMargins,
    fk,
    ik_nearest,
)

PAPER_OFFSETS_X_M = (-0.2, -0.1, 0.0, 0.1, 0.2)
"""Camera positions across the body (body x, patient's left positive), metres."""
PAPER_HEIGHTS_M = (0.25, 0.30, 0.35)
"""Camera heights above the chest top along the body's anterior axis, metres."""
DEFAULT_HEIGHT_M = 0.30
"""The paper's landing evaluation used the 300 mm scans."""
HOME_HEIGHT_M = 0.45
"""The home pose holds the camera this high above the chest top, looking down: clear of the
body, and a short, collision-free move from every scan pose."""

DEFAULT_CHEST_TOP_BASE_M = (0.0, -0.45, 0.10)
"""Suggested chest-top position for the default layout (body axes = base axes). Every scan pose
at every paper height stays reachable, clear of singularities, for chest tops anywhere in
y = -0.30 .. -0.65 m and z = -0.10 .. +0.20 m (checked with a 7 cm camera offset), so this
point leaves about 15 cm of slack along the bed and 10 cm in height for placement noise."""

HOME_Q_REFERENCE = np.array(
    [math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0]
)
"""UR's usual home configuration turned to face base -y: shoulder lift up, forearm level, flange
pointing down. Used as the branch reference for the home and scan poses (elbow up, wrist out)."""


class Aim(StrEnum):
    """Where the optical axis points from each scan position."""

    HALFWAY = "halfway"
    """At the point halfway from the chest top to below the camera (outer views tilt inwards
    by half as much as at the centre)."""
    CENTRE = "centre"
    """At the chest-top point (outer views tilt inwards)."""
    DOWN = "down"
    """Along the body's posterior axis (all views parallel)."""


@dataclass(frozen=True, kw_only=True)
class ScanPose:
    """One camera pose of a scan and how the robot reaches it.

    Attributes
    ----------
    name : str
        Stable label, e.g. ``"x-200_h300"`` or ``"home"``.
    offset_x_m, height_m : float
        Camera position relative to the chest top, along the body's x (left) and z (anterior).
    T_base_camera : ndarray, shape (4, 4)
        Pose of ``camera_depth_optical_frame`` in ``base``.
    T_base_tool0 : ndarray, shape (4, 4)
        Flange pose that puts the camera there (``T_base_camera @ inv(T_tool0_camera)``).
    q : ndarray, shape (6,)
        Joint solution, radians (checked: ``fk(q) == T_base_tool0``).

    """

    name: str
    offset_x_m: float
    height_m: float
    T_base_camera: Matrix
    T_base_tool0: Matrix
    q: Vector


def pose_name(offset_x_m: float, height_m: float) -> str:
    """Label of a scan pose, e.g. ``x-200_h300`` (millimetres)."""
    return f"x{round(offset_x_m * 1000):+d}_h{round(height_m * 1000)}".replace("+0_", "0_")


def camera_pose(
    T_base_chest: npt.ArrayLike, *, offset_x_m: float, height_m: float, aim: Aim = Aim.HALFWAY
) -> Matrix:
    """``T_base_camera`` of the depth optical frame for one scan position.

    Parameters
    ----------
    T_base_chest : array_like, shape (4, 4)
        Chest-top point (on the midline, the highest point of the chest) with the body's axes:
        x patient's left, y towards the head, z anterior (up for a supine patient).
    offset_x_m, height_m : float
        Camera position: ``offset_x_m`` along body x, ``height_m`` above the chest top.
    aim : Aim
        Where the optical axis (+z) points.

    """
    T = check_transform(T_base_chest, name="T_base_chest")
    if height_m <= 0:
        raise KinematicsError(f"scan height must be above the chest, got {height_m} m")
    R = T[:3, :3]
    body_x, body_y, body_z = R[:, 0], R[:, 1], R[:, 2]
    target = T[:3, 3]
    position = target + offset_x_m * body_x + height_m * body_z
    if aim is Aim.DOWN:
        z = -body_z
    else:
        aimed = target + (0.5 * offset_x_m * body_x if aim is Aim.HALFWAY else 0.0)
        z = aimed - position
        z /= float(np.linalg.norm(z))
    head = body_y - float(body_y @ z) * z  # head direction, made perpendicular to the view
    x = head / float(np.linalg.norm(head))  # the image's long side along the body (see Roll)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), position)


def _solve(
    name: str,
    T_base_camera: Matrix,
    T_tool0_camera: Matrix,
    q_ref: Vector,
    *,
    offset_x_m: float,
    height_m: float,
    dh: DhParameters,
    limits: JointLimits,
    margins: SingularityMargins,
) -> ScanPose:
    T_base_tool0 = T_base_camera @ invert(T_tool0_camera)
    try:
        q = ik_nearest(T_base_tool0, q_ref, dh, limits=limits, margins=margins)
    except KinematicsError as err:
        raise KinematicsError(
            f"scan pose {name} (camera at {np.round(T_base_camera[:3, 3], 3).tolist()} m in base) "
            f"cannot be reached: {err}. Move the body or the robot base closer together, or "
            "choose a lower scan height"
        ) from err
    return ScanPose(
        name=name,
        offset_x_m=offset_x_m,
        height_m=height_m,
        T_base_camera=T_base_camera,
        T_base_tool0=fk(q, dh),
        q=q,
    )


def scan_poses(
    T_base_chest: npt.ArrayLike,
    T_tool0_camera: npt.ArrayLike,
    *,
    height_m: float = DEFAULT_HEIGHT_M,
    offsets_x_m: tuple[float, ...] = PAPER_OFFSETS_X_M,
    aim: Aim = Aim.HALFWAY,
    q_ref: npt.ArrayLike = HOME_Q_REFERENCE,
    dh: DhParameters = UR5E_DH,
    limits: JointLimits = UR5E_LIMITS,
    margins: SingularityMargins | None = None,
) -> list[ScanPose]:
    """The scan's camera poses, in order, each with its flange pose and joint solution.

    Parameters
    ----------
    T_base_chest : array_like, shape (4, 4)
        Chest-top point and body axes in ``base`` (see :func:`camera_pose`).
    T_tool0_camera : array_like, shape (4, 4)
        Hand-eye transform: the depth optical frame in ``tool0``.
    height_m : float
        Camera height above the chest top (the paper: 0.25, 0.30 or 0.35).
    offsets_x_m : tuple of float
        Camera positions across the body, scanned in this order.
    aim : Aim
        Optical-axis policy.
    q_ref : array_like, shape (6,)
        Joint reference for the first pose's branch (e.g. the robot's current joints).
    dh, limits : DhParameters, JointLimits
        Kinematic model and joint limits.
    margins : SingularityMargins, optional
        Singularity clearance every solution must keep (default :class:`SingularityMargins()`).

    Raises
    ------
    KinematicsError
        Naming the first pose that cannot be reached and why.

    """
    T_chest = check_transform(T_base_chest, name="T_base_chest")
    T_cam = check_transform(T_tool0_camera, name="T_tool0_camera")
    ref = np.asarray(q_ref, dtype=np.float64)
    out = []
    for offset in offsets_x_m:
        name = pose_name(offset, height_m)
        pose = _solve(
            name,
            camera_pose(T_chest, offset_x_m=offset, height_m=height_m, aim=aim),
            T_cam,
            ref,
            offset_x_m=offset,
            height_m=height_m,
            dh=dh,
            limits=limits,
            margins=margins or SingularityMargins(),
        )
        out.append(pose)
        ref = pose.q
    return out


def home_pose(
    T_base_chest: npt.ArrayLike,
    T_tool0_camera: npt.ArrayLike,
    *,
    height_m: float = HOME_HEIGHT_M,
    q_ref: npt.ArrayLike = HOME_Q_REFERENCE,
    dh: DhParameters = UR5E_DH,
    limits: JointLimits = UR5E_LIMITS,
    margins: SingularityMargins | None = None,
) -> ScanPose:
    """The home pose: camera ``height_m`` above the chest top, looking straight down.

    Scans and replays start and end here; it is on the same arm branch as the scan poses.
    """
    T_chest = check_transform(T_base_chest, name="T_base_chest")
    return _solve(
        "home",
        camera_pose(T_chest, offset_x_m=0.0, height_m=height_m, aim=Aim.DOWN),
        check_transform(T_tool0_camera, name="T_tool0_camera"),
        np.asarray(q_ref, dtype=np.float64),
        offset_x_m=0.0,
        height_m=height_m,
        dh=dh,
        limits=limits,
        margins=margins or SingularityMargins(),
    )
