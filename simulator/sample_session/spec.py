"""What a generated session contains: the routine, the capture and the recorder-like timing.

The *world* (body, placement, camera unit, true and nominal mounting) comes from the virtual
rig's ``SimConfig`` so that a sample session and a live ``auscult sim up`` describe the same
rig; :class:`SessionSpec` only says what the simulated recorder does in that world: which
routine it runs, how many frames it keeps per pose, how the robot moves between poses and how
the session clock is anchored.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import StrEnum
from typing import Final

from formats.config import ConfigTable
from rig.scan_poses import PAPER_HEIGHTS_M, PAPER_OFFSETS_X_M
from simulator.errors import SimulationError

SESSION_START_NS: Final = 1_767_261_600_000_000_000
"""2026-01-01T10:00:00Z: the default anchor of the session clock. A fixed instant (instead of
now) makes a generated session a function of its inputs, so committed samples regenerate
identically."""

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")


class Routine(StrEnum):
    """What the simulated recorder does."""

    SCAN = "scan"
    """The paper's scan: five camera positions across the chest at one height."""
    HAND_EYE = "hand-eye"
    """Hand-eye calibration: a ChArUco board beside the patient seen from 10-20 poses."""


_SESSION: Final = ConfigTable("", document="session", error=SimulationError)


@dataclass(frozen=True, kw_only=True)
class SessionSpec:
    """The simulated recorder's routine and timing (all times in seconds unless named).

    Attributes
    ----------
    routine : Routine
        Scan or hand-eye calibration.
    height_m : float
        Scan height above the chest top (the paper: 0.25, 0.30, 0.35).
    offsets_x_m : tuple of float
        Scan camera positions across the body (the paper's five by default).
    hand_eye_poses : int
        Number of calibration poses (10-20).
    frames_per_pose : int
        Frame pairs kept per pose while the robot stands still.
    frames_during_motion : bool
        Also keep the 30 fps frames while the robot moves, as a recorder that never stops
        writing would. Off by default: a sample session then holds only the frames
        processing uses, about a fifth of the size; the frame counters still advance at 30 fps,
        so the gaps show what was not kept.
    render_period_s : float
        While moving (``frames_during_motion``) the live camera re-renders back to back; a
        render takes this long, so a frame shows the view of a render up to this old.
    settle_s : float
        How long the recorder waits at a pose, robot at rest, before capturing. It must cover
        the render in progress when the robot stops plus the render of the rest pose
        (``2 * render_period_s``), or the first frames would show the arm still moving.
    start_dwell_s, end_dwell_s : float
        Streams recorded at the home pose before the first and after the last move.
    joint_speed_rad_s, joint_acceleration_rad_s2 : float or None
        Leading-joint speed and acceleration of the moves (``None``: the rig config's moveJ
        defaults, what the recorder's scan routine uses).
    joint_noise_rad : float
        Standard deviation of the joint encoders' noise on ``actual_q`` (the UR5e resolves its
        joints far finer; 1e-5 rad moves the flange by ~10 um at the arm's reach).
    jpeg_quality : int
        Colour JPEG quality (format v1 says 90-95; the committed samples use less to stay small).
    compression : str
        Chunk compression of the file: ``lz4`` (the recorder's), ``zstd`` (smaller, for
        committed samples) or ``none``.
    subject_id : str
        Pseudonymous subject id written into the session record.
    session_id : str or None
        Session id (default derived from routine, body and seed).
    start_ns : int
        Session clock (wall time, ns) at which the recording starts.
    seed : int
        Seeds everything the recorder's devices add (noise, clock offsets, latencies).

    """

    routine: Routine = Routine.SCAN
    height_m: float = 0.30
    offsets_x_m: tuple[float, ...] = PAPER_OFFSETS_X_M
    hand_eye_poses: int = 15
    frames_per_pose: int = 10
    frames_during_motion: bool = False
    render_period_s: float = 0.35
    settle_s: float = 0.8
    start_dwell_s: float = 0.5
    end_dwell_s: float = 0.5
    joint_speed_rad_s: float | None = None
    joint_acceleration_rad_s2: float | None = None
    joint_noise_rad: float = 1e-5
    jpeg_quality: int = 95
    compression: str = "lz4"
    subject_id: str = "S900"
    session_id: str | None = None
    start_ns: int = SESSION_START_NS
    seed: int = 0

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "routine", Routine(self.routine))
        except ValueError:
            raise SimulationError(
                f"routine {self.routine!r} must be one of {[r.value for r in Routine]}"
            ) from None
        _SESSION.check_range("height_m", self.height_m, min(PAPER_HEIGHTS_M) - 0.05, 0.6)
        if not self.offsets_x_m or any(abs(x) > 0.3 for x in self.offsets_x_m):
            raise SimulationError(
                f"session offsets_x_m = {self.offsets_x_m!r} must be 1 or more positions "
                "within +-0.3 m of the chest"
            )
        _SESSION.check_range("hand_eye_poses", self.hand_eye_poses, 10, 20)
        _SESSION.check_range("frames_per_pose", self.frames_per_pose, 1, 300)
        _SESSION.check_range("render_period_s", self.render_period_s, 0.05, 5.0)
        _SESSION.check_range("settle_s", self.settle_s, 0.0, 10.0)
        _SESSION.check_range("start_dwell_s", self.start_dwell_s, 0.0, 60.0)
        _SESSION.check_range("end_dwell_s", self.end_dwell_s, 0.0, 60.0)
        if self.joint_speed_rad_s is not None:
            _SESSION.check_range("joint_speed_rad_s", self.joint_speed_rad_s, 0.01, 3.14)
        if self.joint_acceleration_rad_s2 is not None:
            _SESSION.check_range(
                "joint_acceleration_rad_s2", self.joint_acceleration_rad_s2, 0.01, 40.0
            )
        _SESSION.check_range("joint_noise_rad", self.joint_noise_rad, 0.0, 1e-3)
        _SESSION.check_range("jpeg_quality", self.jpeg_quality, 1, 100)
        if self.compression not in ("lz4", "zstd", "none"):
            raise SimulationError(
                f"session compression {self.compression!r} must be lz4, zstd or none"
            )
        if self.settle_s < 2.0 * self.render_period_s:
            raise SimulationError(
                f"session settle_s = {self.settle_s} s must be at least twice render_period_s "
                f"({self.render_period_s} s): the camera needs a render of the pose at rest"
            )
        _SESSION.check_range("seed", self.seed, 0, 2**32 - 1)
        # builtin_interfaces/Time holds int32 seconds: the whole session must end before 2038.
        _SESSION.check_range("start_ns", self.start_ns, 0, 2_000_000_000 * 10**9)
        for name in ("subject_id", "session_id"):
            value = getattr(self, name)
            if value is not None and not _ID.match(value):
                raise SimulationError(
                    f"session {name} {value!r} must be 1-128 letters, digits, '.', '_' or '-'"
                )
