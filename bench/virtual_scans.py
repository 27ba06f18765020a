"""Scans and calibration captures on the virtual rig, straight from the renderer (no servers).

``auscult bench registration`` and the processing tests need many scans of a phantom with known
truth: bodies placed on the bed, the paper's scan poses reached by the robot with the *nominal*
hand-eye while the camera truly sits at ``T_tool0_camera_true`` (the rig's mounting error), an
arm whose true geometry differs from its controller's (``simulator.ur.kinematic_error``: the
flange a capture records is not where the camera was rendered from), the virtual L515's noise
and breathing. Scans are planned around the chest point the operator knows
(``PlacedBody.T_base_chest_planned``), never the true one. This module produces exactly what
a recording would hold (uint16 mm depth frames, colour frames, flange poses, world times)
without the device servers, and turns it into :class:`processing.views.ScanView` through the
same fusion the session loader uses. ``auscult sim session`` (the virtual rig's sample
sessions) records the same scenes through the real drivers; this is the shortcut for
benchmarks that need hundreds of them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Final

import numpy as np
import numpy.typing as npt

from formats.calibration_target import DEFAULT_TARGET, CharucoTarget
from formats.errors import AuscultError
from formats.geometry import Matrix, Vector, invert
from processing.depth_fusion import (
    BREATH_WINDOW_S,
    breathing_offsets_mm,
    select_rest_frames,
    temporal_median_m,
)
from processing.views import ScanView
from rig.config import CAD_CALIBRATION
from rig.errors import KinematicsError
from rig.kinematics import SingularityMargins, fk, ik_nearest
from rig.scan_poses import HOME_Q_REFERENCE, scan_poses
from simulator.bodies import PlacedBody, make_body, place_body
from simulator.bodies.layout import bed_mesh
from simulator.bodies.mesh_body import load_mesh_body
from simulator.bodies.shipped_meshes import MAKEHUMAN_MALE
from simulator.calibration_routine import board_on_bed, look_at_camera
from simulator.ground_truth import GroundTruth, compute_ground_truth
from simulator.l515.sensors import l515_camera_model
from simulator.l515.simulator import L515Simulator
from simulator.ur.kinematic_error import NO_ERROR, KinematicError, quantise_joints
from simulator.world.mounting import hand_eye_error

if TYPE_CHECKING:
    from collections.abc import Sequence

    from formats.camera import CameraModel
    from simulator.bodies import RigLayout

DEPTH_UNITS_MM: Final = 0.25
"""The L515's Z16 unit; the driver rescales to the session's millimetres."""


def _camera_mounting(error_mm: float, error_deg: float, seed: int) -> tuple[Matrix, Matrix]:
    """``(nominal, true)`` ``T_tool0_camera``: the CAD one, and it off by the hand-eye error.

    The same error as the virtual rig's (``simulator.world.mounting``): exactly ``error_mm`` and
    ``error_deg`` in directions drawn from ``seed``.
    """
    nominal = CAD_CALIBRATION.T_tool0_camera
    return nominal, nominal @ hand_eye_error(error_mm / 1000.0, math.radians(error_deg), seed)


@dataclass(frozen=True, kw_only=True, eq=False)
class VirtualRig:
    """A phantom (or a board) on the bed, one virtual L515, and the camera's mounting.

    Attributes
    ----------
    placed : PlacedBody or None
        The body (``None`` for a calibration scene with only the bed and the board).
    sim : L515Simulator
        The camera (noise seeded).
    T_tool0_camera_true : ndarray, shape (4, 4)
        Where the depth optical frame truly is on the flange.
    T_tool0_camera_nominal : ndarray, shape (4, 4)
        What the rig config says (CAD): the robot plans with it, sessions record it.
    board : CharucoTarget or None
        The calibration board, with its sheet's pose ``T_base_quad``.
    robot : KinematicError
        The arm's true geometry (:data:`~simulator.ur.kinematic_error.NO_ERROR`: a perfect arm).

    """

    placed: PlacedBody | None
    sim: L515Simulator
    T_tool0_camera_true: Matrix
    T_tool0_camera_nominal: Matrix
    robot: KinematicError = NO_ERROR
    board: CharucoTarget | None = None
    T_base_quad: Matrix | None = None

    @property
    def session_camera(self) -> CameraModel:
        """The camera model as a session stores it (depth in millimetres)."""
        return replace(self.sim.camera, depth_scale_m=0.001)

    @property
    def T_base_board(self) -> Matrix:
        """The board's object frame in ``base``."""
        if self.board is None or self.T_base_quad is None:
            raise AuscultError("this virtual rig has no calibration board")
        return self.T_base_quad @ self.board.T_quad_board


def load_body(body: str, seed: int) -> object:
    """``makehuman`` (the male MakeHuman mesh), ``generated-male``/``-female`` or a mesh path."""
    if body == "makehuman":
        return load_mesh_body(MAKEHUMAN_MALE)
    if body.startswith("generated"):
        sex = body.partition("-")[2] or "male"
        return make_body(sex, seed=seed)
    return load_mesh_body(body)


def make_rig(
    *,
    body: object,
    placement_seed: int | None = 0,
    camera_seed: int = 0,
    noise_seed: int = 0,
    breathing: bool = True,
    hand_eye_error_mm: float = 2.0,
    hand_eye_error_deg: float = 0.5,
    error_seed: int = 0,
    robot_error_seed: int | None = 0,
    depth_resolution: tuple[int, int] = (1024, 768),
    color_resolution: tuple[int, int] = (1280, 720),
) -> VirtualRig:
    """A scan scene: ``body`` (from :func:`load_body`) placed with ``placement_seed``.

    ``robot_error_seed`` is the arm's serial (:func:`arm`): the same for every scene of a
    study, as a clinic has one arm; ``None`` is a perfect arm.
    """
    placed = place_body(body, seed=placement_seed, breathing=breathing)  # type: ignore[arg-type]
    camera = l515_camera_model(
        depth_resolution=depth_resolution, color_resolution=color_resolution, seed=camera_seed
    )
    nominal, true = _camera_mounting(hand_eye_error_mm, hand_eye_error_deg, error_seed)
    return VirtualRig(
        placed=placed,
        sim=L515Simulator(placed.scene, camera, seed=noise_seed),
        T_tool0_camera_true=true,
        T_tool0_camera_nominal=nominal,
        robot=arm(robot_error_seed),
    )


def arm(robot_error_seed: int | None) -> KinematicError:
    """The arm with serial ``robot_error_seed`` (``None``: a perfect one)."""
    return NO_ERROR if robot_error_seed is None else KinematicError.draw(robot_error_seed)


@dataclass(frozen=True, kw_only=True, eq=False)
class Capture:
    """What a recording holds of one pose: frames as the driver delivers them, and the truth."""

    index: int
    label: str
    T_base_tool0: Matrix
    T_base_camera_true: Matrix
    depth_mm: list[npt.NDArray[np.uint16]]
    color_bgr: list[npt.NDArray[np.uint8]]
    stamps_ns: list[int]
    world_times_s: list[float]


def capture(
    rig: VirtualRig,
    q: npt.ArrayLike,
    *,
    index: int,
    label: str,
    frames: int,
    t0_s: float,
    stamp0_ns: int,
    fps: float = 30.0,
) -> Capture:
    """Render the view of the arm at joints ``q``; ``frames`` noisy, breathing frames of it.

    The capture records what the controller reports (the nominal kinematics of the encoder
    readings); the camera is rendered from where the arm truly put it.
    """
    T_base_tool0 = fk(quantise_joints(q))
    T_true = rig.robot.true_tool0(q) @ rig.T_tool0_camera_true
    clean = rig.sim.render(T_true)
    field = rig.placed.breathing if rig.placed is not None else None
    depth, color, stamps, times = [], [], [], []
    for k in range(frames):
        t = t0_s + k / fps
        stamp = stamp0_ns + round(k * 1e9 / fps)
        f = rig.sim.derive(clean, t_s=t, breathing=field, stamp_ns=stamp)
        depth.append(np.rint(f.depth_z16.astype(np.float32) * DEPTH_UNITS_MM).astype(np.uint16))
        color.append(f.color_bgr)
        stamps.append(stamp)
        times.append(t)
    return Capture(
        index=index,
        label=label,
        T_base_tool0=T_base_tool0,
        T_base_camera_true=T_true,
        depth_mm=depth,
        color_bgr=color,
        stamps_ns=stamps,
        world_times_s=times,
    )


def scan_captures(
    rig: VirtualRig,
    *,
    height_m: float,
    frames_per_pose: int = 10,
    fps: float = 30.0,
    t0_s: float = 0.0,
    pose_period_s: float = 4.0,
    stamp0_ns: int = 1_750_000_000_000_000_000,
) -> list[Capture]:
    """The paper's five scan poses at ``height_m`` round the planned chest point.

    Planned as the recorder plans them: with the nominal hand-eye, around the chest point the
    operator knows (the body's random placement shows in the views, as in the paper).
    """
    if rig.placed is None:
        raise AuscultError("a scan needs a body on the bed")
    poses = scan_poses(
        rig.placed.T_base_chest_planned, rig.T_tool0_camera_nominal, height_m=height_m
    )
    return _captures_at(
        rig,
        [(p.name, p.q) for p in poses],
        frames_per_pose=frames_per_pose,
        fps=fps,
        t0_s=t0_s,
        pose_period_s=pose_period_s,
        stamp0_ns=stamp0_ns,
    )


def _captures_at(
    rig: VirtualRig,
    poses: Sequence[tuple[str, Vector]],
    *,
    frames_per_pose: int,
    fps: float = 30.0,
    t0_s: float,
    pose_period_s: float,
    stamp0_ns: int,
) -> list[Capture]:
    """:func:`capture` of each ``(label, q)`` in turn, ``pose_period_s`` apart."""
    return [
        capture(
            rig,
            q,
            index=i,
            label=label,
            frames=frames_per_pose,
            fps=fps,
            t0_s=t0_s + i * pose_period_s,
            stamp0_ns=stamp0_ns + round(i * pose_period_s * 1e9),
        )
        for i, (label, q) in enumerate(poses)
    ]


def fuse(cap: Capture, camera: CameraModel) -> ScanView:
    """The :class:`ScanView` of a capture, fused as the session loader fuses recorded frames."""
    keep = select_rest_frames(breathing_offsets_mm(cap.depth_mm))
    mid = int(keep[len(keep) // 2])
    return ScanView(
        index=cap.index,
        label=cap.label,
        depth_m=temporal_median_m([cap.depth_mm[k] for k in keep]),
        color_bgr=cap.color_bgr[mid],
        camera=camera,
        T_base_tool0=cap.T_base_tool0,
        stamp_ns=cap.stamps_ns[mid],
        frames_used=len(keep),
        frames_total=len(cap.depth_mm),
        rest_phase_known=(cap.stamps_ns[-1] - cap.stamps_ns[0]) / 1e9 >= BREATH_WINDOW_S,
        sim_time_s=float(np.median([cap.world_times_s[k] for k in keep])),
    )


def ground_truth(rig: VirtualRig) -> GroundTruth:
    """The scene's ground truth with the true hand-eye."""
    if rig.placed is None:
        raise AuscultError("a calibration scene has no body ground truth")
    return compute_ground_truth(rig.placed, T_tool0_camera=rig.T_tool0_camera_true)


# ---------------------------------------------------------------- hand-eye calibration scenes


def make_calibration_rig(
    *,
    target: CharucoTarget = DEFAULT_TARGET,
    layout: RigLayout | None = None,
    camera_seed: int = 0,
    noise_seed: int = 0,
    hand_eye_error_mm: float = 2.0,
    hand_eye_error_deg: float = 0.5,
    error_seed: int = 0,
    robot_error_seed: int | None = 0,
    board_xy_m: tuple[float, float] = (0.0, -0.5),
    board_yaw_deg: float = 10.0,
    depth_resolution: tuple[int, int] = (1024, 768),
    color_resolution: tuple[int, int] = (1280, 720),
) -> VirtualRig:
    """The bed with the ChArUco board lying on it (no patient), as for a hand-eye calibration.

    ``robot_error_seed`` as in :func:`make_rig`: give the scans' arm, and the calibration
    absorbs what of its error it can, as on a real rig.
    """
    from simulator.bodies import RigLayout  # noqa: PLC0415

    lay = layout or RigLayout()
    board = board_on_bed(lay.bed_top_z_m, target, centre_xy_m=board_xy_m, yaw_deg=board_yaw_deg)
    camera = l515_camera_model(
        depth_resolution=depth_resolution, color_resolution=color_resolution, seed=camera_seed
    )
    nominal, true = _camera_mounting(hand_eye_error_mm, hand_eye_error_deg, error_seed)
    return VirtualRig(
        placed=None,
        sim=L515Simulator(bed_mesh(lay), camera, seed=noise_seed, quads=[board.quad]),
        T_tool0_camera_true=true,
        T_tool0_camera_nominal=nominal,
        board=target,
        T_base_quad=board.quad.T_base_quad,
        robot=arm(robot_error_seed),
    )


def calibration_joints(
    T_base_board_centre: Matrix,
    T_tool0_camera: Matrix,
    *,
    count: int = 15,
    distance_m: tuple[float, float] = (0.30, 0.42),
    tilt_deg: float = 25.0,
    roll_deg: float = 35.0,
    seed: int = 0,
) -> list[Vector]:
    """Joints that put the camera looking at the board centre from ``count`` directions.

    Viewpoints lie on a cap around the board's normal (tilts up to ``tilt_deg`` in every
    azimuth), at distances in ``distance_m``, with rolls about the optical axis up to
    ``roll_deg``, so consecutive motions rotate about different axes (what the hand-eye problem
    needs to be well posed). Poses the UR5e cannot reach are skipped.
    """
    rng = np.random.default_rng([seed, 61])
    centre = T_base_board_centre[:3, 3]
    out: list[Matrix] = []
    q_ref = HOME_Q_REFERENCE
    attempts = 0
    while len(out) < count and attempts < 20 * count:
        attempts += 1
        k = len(out)
        azimuth = 360.0 * (k * 0.381966 + 0.1 * rng.random())  # golden-angle spread
        tilt = tilt_deg * math.sqrt((k + 0.5) / count)
        d = float(rng.uniform(*distance_m))
        # Negated: look_at_camera rolls the other way about the optical axis; the draw is
        # symmetric, and negating it keeps each seed's viewpoints (the bench's documented ones).
        roll = -roll_deg * float(rng.uniform(-1.0, 1.0))
        T_base_camera = look_at_camera(
            centre, tilt_deg=tilt, azimuth_deg=azimuth, roll_deg=roll, distance_m=d
        )
        T_base_tool0 = T_base_camera @ invert(T_tool0_camera)
        try:
            q = ik_nearest(T_base_tool0, q_ref, margins=SingularityMargins())
        except KinematicsError:
            continue
        out.append(q)
        q_ref = q
    return out


def calibration_captures(
    rig: VirtualRig,
    *,
    count: int = 15,
    frames_per_pose: int = 3,
    seed: int = 0,
    stamp0_ns: int = 1_750_000_000_000_000_000,
) -> list[Capture]:
    """Captures of the board from :func:`calibration_joints` (planned with the nominal)."""
    if rig.board is None or rig.T_base_quad is None:
        raise AuscultError("a calibration capture needs the board on the bed")
    joints = calibration_joints(rig.T_base_quad, rig.T_tool0_camera_nominal, count=count, seed=seed)
    return _captures_at(
        rig,
        [(f"calib-{i:02d}", q) for i, q in enumerate(joints)],
        frames_per_pose=frames_per_pose,
        t0_s=0.0,
        pose_period_s=3.0,
        stamp0_ns=stamp0_ns,
    )


def views_of(captures: Sequence[Capture], camera: CameraModel) -> list[ScanView]:
    """:func:`fuse` of every capture."""
    return [fuse(c, camera) for c in captures]


__all__ = [
    "Capture",
    "VirtualRig",
    "calibration_captures",
    "calibration_joints",
    "capture",
    "fuse",
    "ground_truth",
    "load_body",
    "make_calibration_rig",
    "make_rig",
    "scan_captures",
    "views_of",
]
