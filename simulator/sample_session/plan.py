"""What the simulated recorder does when: the poses, the moves between them, the captures.

The recorder plans with what it knows: the **nominal** hand-eye transform and the layout's
nominal chest point (``PlacedBody.T_base_chest_planned``), never the true camera or the random
placement. It starts at the home pose, and for each pose commands a ``movej`` to the pose's IK
solution (a synchronised trapezoid at the rig config's joint speed and acceleration, as the UR
controller executes it: ``simulator.ur.motion.JointMove``), waits ``settle_s`` with the robot at
rest, marks ``scan_pose_begin``, keeps the next ``frames_per_pose`` camera frames, marks
``scan_pose_end`` (stamped with the last kept frame's exposure) and moves on; finally it returns
home.

:func:`robot_track` then samples the arm at the controller's 500 Hz: target joints from the
profiles, measured joints with encoder noise, the reported flange pose ``FK(actual_q)`` (as the
controller computes ``actual_TCP_pose``) and the TCP speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from formats.events import scan_pose_detail
from rig.kinematics import UR5E_LIMITS, JointLimits, fk
from rig.scan_poses import home_pose, scan_poses
from simulator.calibration_routine import hand_eye_poses
from simulator.errors import SimulationError
from simulator.sample_session.spec import Routine
from simulator.ur.kinematic_error import NO_ERROR, KinematicError, quantise_joints
from simulator.ur.motion import JointMove, twist_of

if TYPE_CHECKING:
    from formats.geometry import Matrix, Vector
    from simulator.sample_session.clocks import SessionClocks
    from simulator.sample_session.scenario import Scenario
    from simulator.sample_session.spec import SessionSpec

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
COMMAND_DELAY_NS = 5_000_000
"""From the recorder's decision to the move command reaching the controller."""


@dataclass(frozen=True, kw_only=True, eq=False)
class PlannedPose:
    """One pose the recorder visits: joints and commanded flange pose (nominal hand-eye)."""

    index: int
    name: str
    label: str
    q: Vector
    T_base_tool0: Matrix
    extra: dict[str, Any] = field(default_factory=dict)
    """Added to the ``scan_pose_begin`` detail (the hand-eye pose's tilt, azimuth, roll)."""

    def begin_detail(self) -> dict[str, Any]:
        """The ``scan_pose_begin`` detail: commanded TCP pose, name, joints."""
        return scan_pose_detail(
            self.T_base_tool0,
            name=self.name,
            commanded_q=[float(v) for v in self.q],
            **self.extra,
        )


def plan_poses(scenario: Scenario, spec: SessionSpec) -> tuple[PlannedPose, list[PlannedPose]]:
    """The home pose and the routine's poses, in visiting order."""
    T_chest = scenario.patient.placed.T_base_chest_planned
    T_cam = scenario.mounting.nominal.T_tool0_camera
    home = home_pose(T_chest, T_cam)
    home_planned = PlannedPose(
        index=-1, name="home", label="home", q=home.q, T_base_tool0=home.T_base_tool0
    )
    if spec.routine is Routine.SCAN:
        poses = scan_poses(
            T_chest, T_cam, height_m=spec.height_m, offsets_x_m=spec.offsets_x_m, q_ref=home.q
        )
        return home_planned, [
            PlannedPose(
                index=i,
                name=p.name,
                label=f"x={round(p.offset_x_m * 1000)}mm h={round(p.height_m * 1000)}mm",
                q=p.q,
                T_base_tool0=p.T_base_tool0,
                extra={
                    "offset_x_mm": round(p.offset_x_m * 1000),
                    "height_mm": round(p.height_m * 1000),
                },
            )
            for i, p in enumerate(poses)
        ]
    board = scenario.board
    if board is None:
        raise SimulationError("the hand-eye routine needs a scenario with the calibration board")
    calib = hand_eye_poses(
        board,
        T_cam,
        count=spec.hand_eye_poses,
        color=scenario.camera.color,
        T_color_depth=scenario.camera.depth_to_color.T_color_depth,
        body_vertices=scenario.patient.placed.body_mesh.vertices,
        q_ref=home.q,
    )
    return home_planned, [
        PlannedPose(
            index=i,
            name=p.name,
            label=p.label,
            q=p.q,
            T_base_tool0=p.T_base_tool0,
            extra={
                "tilt_deg": p.tilt_deg,
                "azimuth_deg": p.azimuth_deg,
                "roll_deg": p.roll_deg,
                "distance_m": p.distance_m,
            },
        )
        for i, p in enumerate(calib)
    ]


@dataclass(frozen=True, kw_only=True, eq=False)
class Move:
    """One ``movej``: starts at controller tick ``start_tick``, at rest from ``end_tick``."""

    start_tick: int
    end_tick: int
    motion: JointMove


@dataclass(frozen=True, kw_only=True, eq=False)
class Capture:
    """The recorder's stay at one pose."""

    pose: PlannedPose
    arrive_ns: int
    """First controller tick with the robot at rest at the pose."""
    begin_ns: int
    """``scan_pose_begin`` (robot steady, capture starts)."""
    frames: tuple[int, ...]
    """Camera frame indices kept (``SessionClocks.camera``), ``frames_per_pose`` of them."""
    end_ns: int
    """``scan_pose_end``: the last kept frame's exposure."""


@dataclass(frozen=True, kw_only=True, eq=False)
class Timeline:
    """The routine on the session clock."""

    start_ns: int
    """The file is opened; streams begin."""
    scan_start_ns: int
    scan_end_ns: int
    end_ns: int
    """Streams stop; the file is closed."""
    home: PlannedPose
    moves: tuple[Move, ...]
    captures: tuple[Capture, ...]
    ticks: int
    """Controller ticks recorded (``SessionClocks.rtde`` indices ``0 .. ticks-1``)."""


def _move(
    clocks: SessionClocks,
    command_ns: int,
    q_from: Vector,
    q_to: Vector,
    *,
    speed: float,
    acceleration: float,
    tick_s: float,
    limits: JointLimits,
) -> Move:
    motion = JointMove(q_from, q_to, speed=speed, acceleration=acceleration, limits=limits)
    start = clocks.rtde.index_at_or_after(command_ns + COMMAND_DELAY_NS)
    return Move(
        start_tick=start,
        end_tick=start + math.ceil(motion.profile.duration / tick_s - 1e-9),
        motion=motion,
    )


def plan_timeline(
    home: PlannedPose,
    poses: list[PlannedPose],
    clocks: SessionClocks,
    spec: SessionSpec,
    *,
    speed: float,
    acceleration: float,
    tick_hz: float,
    limits: JointLimits = UR5E_LIMITS,
) -> Timeline:
    """Moves and captures of the routine from the session's start (``spec.start_ns``)."""
    tick_s = 1.0 / tick_hz
    start = spec.start_ns
    scan_start = start + round(spec.start_dwell_s * 1e9)
    t = scan_start
    q = home.q
    moves: list[Move] = []
    captures: list[Capture] = []
    for pose in poses:
        move = _move(
            clocks, t, q, pose.q, speed=speed, acceleration=acceleration, tick_s=tick_s,
            limits=limits,
        )  # fmt: skip
        moves.append(move)
        arrive = clocks.rtde.stamp_ns(move.end_tick)
        begin = arrive + round(spec.settle_s * 1e9)
        first = clocks.camera.index_at_or_after(begin)
        frames = tuple(range(first, first + spec.frames_per_pose))
        end = clocks.camera.stamp_ns(frames[-1])
        captures.append(
            Capture(pose=pose, arrive_ns=arrive, begin_ns=begin, frames=frames, end_ns=end)
        )
        # The recorder moves on once it has received the last frame.
        t = end + clocks.camera_latency.base_ns + 2 * clocks.camera_latency.jitter_ns
        q = pose.q
    back = _move(
        clocks, t, q, home.q, speed=speed, acceleration=acceleration, tick_s=tick_s,
        limits=limits,
    )  # fmt: skip
    moves.append(back)
    scan_end = clocks.rtde.stamp_ns(back.end_tick) + 1_000_000
    end = scan_end + round(spec.end_dwell_s * 1e9)
    return Timeline(
        start_ns=start,
        scan_start_ns=scan_start,
        scan_end_ns=scan_end,
        end_ns=end,
        home=home,
        moves=tuple(moves),
        captures=tuple(captures),
        ticks=clocks.rtde.count_until(end),
    )


@dataclass(frozen=True, kw_only=True, eq=False)
class RobotTrack:
    """The arm at every controller tick of the recording; arrays over ticks ``N``.

    Attributes
    ----------
    stamps_ns : ndarray, shape (N,)
        Tick times on the session clock (the driver's mapping of the controller's clock).
    controller_time_s : ndarray, shape (N,)
        RTDE ``timestamp``: the controller's own clock.
    q_target, qd_target : ndarray, shape (N, 6)
        Commanded joints and speeds (the profiles; the simulated arm tracks them exactly).
    q, qd : ndarray, shape (N, 6)
        ``actual_q`` / ``actual_qd`` as reported: the target plus encoder noise.
    T_base_tool0 : ndarray, shape (N, 4, 4)
        Reported flange pose ``FK(actual_q)``.
    T_base_tool0_true : ndarray, shape (N, 4, 4)
        Where the flange truly is: ``q_target`` through the arm's true geometry (its kinematic
        error applied), what the camera is rendered from.
    tcp_speed : ndarray, shape (N, 6)
        ``actual_TCP_speed`` ``[v, w]`` in ``base`` (finite differences of the true pose).

    """

    stamps_ns: IntArray
    controller_time_s: FloatArray
    q_target: FloatArray
    qd_target: FloatArray
    q: FloatArray
    qd: FloatArray
    T_base_tool0: FloatArray
    T_base_tool0_true: FloatArray
    tcp_speed: FloatArray

    def tick_at(self, t_ns: int) -> int:
        """Index of the latest tick at or before ``t_ns`` (the world's state then)."""
        i = int(np.searchsorted(self.stamps_ns, t_ns, side="right")) - 1
        return min(max(i, 0), self.stamps_ns.size - 1)


def robot_track(
    timeline: Timeline,
    clocks: SessionClocks,
    *,
    tick_hz: float,
    joint_noise_rad: float,
    rng: np.random.Generator,
    error: KinematicError = NO_ERROR,
) -> RobotTrack:
    """Sample the planned moves at every controller tick of the recording.

    The reported joints are the true ones plus encoder noise, in whole counts when the arm has
    an error; the reported flange is their nominal FK, the true flange ``error``'s FK.
    """
    n = timeline.ticks
    tick_s = 1.0 / tick_hz
    q = np.empty((n, 6))
    qd = np.zeros((n, 6))
    current = np.asarray(timeline.home.q, dtype=np.float64)
    done = 0
    for move in timeline.moves:
        m = move.motion
        start = min(move.start_tick, n)
        q[done:start] = current
        stop = min(move.end_tick, n)
        lead = max(m.lead, 1e-12)
        for k in range(start, stop):
            s, v = m.profile.at((k - move.start_tick) * tick_s)
            q[k] = m.q_start + m.delta * (s / lead)
            qd[k] = m.delta * (v / lead)
        current = m.q_start + m.delta
        done = stop
    q[done:] = current
    q_meas = q + rng.normal(0.0, joint_noise_rad, q.shape)
    if not error.exact:
        q_meas = quantise_joints(q_meas)
    # Velocity noise of an encoder differentiated at 500 Hz, filtered (assumed 10 x position).
    qd_meas = qd + rng.normal(0.0, 10.0 * joint_noise_rad, qd.shape)
    # At rest the true pose repeats: FK once per distinct joint vector.
    distinct, inverse = np.unique(q, axis=0, return_inverse=True)
    T_true = np.stack([error.true_tool0(row) for row in distinct])[inverse.reshape(-1)]
    T_meas = np.stack([fk(row) for row in q_meas])
    speed = np.zeros((n, 6))
    moving = np.flatnonzero(np.any(qd != 0.0, axis=1))
    for k in moving.tolist():
        if k > 0:
            speed[k] = twist_of(T_true[k - 1], T_true[k], tick_s)
    return RobotTrack(
        stamps_ns=clocks.rtde.stamps_ns(n),
        controller_time_s=clocks.controller_start_s + np.arange(n, dtype=np.float64) * tick_s,
        q_target=q,
        qd_target=qd,
        q=q_meas,
        qd=qd_meas,
        T_base_tool0=T_meas,
        T_base_tool0_true=T_true,
        tcp_speed=speed,
    )
