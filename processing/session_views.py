"""Loading a recorded scan session as :class:`~processing.views.ScanView` objects.

Reading order matters for speed: images and the numeric streams share chunks, so a topic read
on its own still decompresses every chunk. The loader therefore reads the whole file **once**
for the sparse streams it needs everywhere (scan events and the 500 Hz TCP pose), builds the
scan poses and the pose trajectory from that pass, and then reads only the chunks inside each
pose's capture window for its depth and colour frames.

Per pose: frames taken while the flange was still moving (more than 0.2 mm or 0.02 deg from the
pose at the middle frame: the robot settling) are dropped; the rest are fused
(:mod:`processing.depth_fusion`); the flange pose is interpolated at the middle fused frame's
exposure stamp (the paper's ``T_base_tool0(t_exposure)``); one colour frame, the nearest in
time, gives the colours. A pose without usable frames is dropped with a warning; fewer than two
usable poses is an error.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from formats import stream_msgs
from formats.calibration_target import CharucoTarget
from formats.errors import FormatError, MissingDataError
from formats.events import EventKind
from formats.geometry import invert, rotation_angle
from formats.images import decode_color
from formats.metadata import SessionKind
from formats.progress import ProgressCallback, no_progress
from formats.reader import SessionReader
from formats.scan_poses import ScanPose, group_scan_poses
from formats.session_folder import SESSION_FILE
from formats.topics import Topics
from formats.trajectory import PoseTrajectory
from processing.depth_fusion import (
    BREATH_WINDOW_S,
    breathing_offsets_mm,
    select_rest_frames,
    temporal_median_m,
)
from processing.errors import ProcessingError
from processing.views import ScanView

if TYPE_CHECKING:
    import os

    from formats.camera import CameraModel
    from formats.geometry import Matrix
    from formats.metadata import Calibration, SessionInfo
    from formats.samples import DepthFrame, Event

logger = logging.getLogger(__name__)

STILL_TRANSLATION_M = 0.0002
"""A frame's flange pose may differ this much from the pose's middle frame (the UR5e settles to
well under 0.1 mm; anything more is the robot still arriving)."""
STILL_ROTATION_RAD = float(np.radians(0.02))
MIN_VALID_FRACTION = 0.01
"""A fused view with valid depth on fewer pixels saw nothing usable (pointed away, or the
frames were empty)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class ScanSession:
    """What processing needs of a recorded scan session.

    Attributes
    ----------
    path : Path
        The ``session.mcap`` file.
    sha256 : str
        Its SHA-256 (outputs record what they were derived from).
    info : SessionInfo
        The session record.
    calibration : Calibration
        The calibration recorded in the session.
    camera : CameraModel
        Recorded intrinsics and depth-to-colour extrinsic.
    views : list of ScanView
        One per usable scan pose, in pose order.
    warnings : list of str
        Poses or frames that were dropped, and why.
    scan_detail : dict
        The ``scan_start`` event's detail (routine, frames per pose, calibration target, ...).

    """

    path: Path
    sha256: str
    info: SessionInfo
    calibration: Calibration
    camera: CameraModel
    views: list[ScanView]
    warnings: list[str] = field(default_factory=list)
    scan_detail: dict[str, Any] = field(default_factory=dict)

    @property
    def calibration_target(self) -> CharucoTarget | None:
        """The board a calibration session says it used (``scan_start`` detail ``target``)."""
        doc = self.scan_detail.get("target")
        return CharucoTarget.from_dict(doc) if isinstance(doc, dict) else None


def session_file(path: str | os.PathLike[str]) -> Path:
    """``SESSION/session.mcap`` for a session folder, or the file itself."""
    p = Path(path)
    f = p / SESSION_FILE if p.is_dir() else p
    if not f.is_file():
        raise ProcessingError(
            f"{p} is not a session: expected a folder holding {SESSION_FILE} (or the file "
            "itself); check the path"
        )
    return f


def file_sha256(path: Path) -> str:
    """SHA-256 of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def open_reader(f: Path) -> SessionReader:
    """The session reader, non-strict when a required topic is missing.

    The strict reader refuses a scan without e.g. its events topic; processing then reports
    what exactly it lacks and what to do (no scan events, no robot poses, ...).
    """
    try:
        return SessionReader(f)
    except MissingDataError:
        return SessionReader(f, strict=False)


def read_events_and_trajectory(
    reader: SessionReader,
) -> tuple[list[Event], PoseTrajectory | None, int]:
    """One pass over the file for the events and the TCP pose stream."""
    events: list[Event] = []
    poses = []
    data_end = 0
    for m in reader.messages([Topics.EVENTS.topic, Topics.TCP_POSE.topic]):
        data_end = max(data_end, m.publish_time_ns)
        try:
            if m.topic == Topics.EVENTS.topic:
                events.append(stream_msgs.event_sample(m.message, m.log_time_ns))
            else:
                poses.append(stream_msgs.pose_sample(m.message, m.log_time_ns))
        except (AttributeError, TypeError, ValueError) as err:
            raise FormatError(f"{m.topic}: malformed message at {m.log_time_ns} ({err})") from err
    trajectory = PoseTrajectory.from_samples(poses) if poses else None
    return events, trajectory, data_end


def is_still(T: Matrix, ref: Matrix) -> bool:
    """Whether flange pose ``T`` is within the stillness tolerances of ``ref``."""
    D = invert(ref) @ T
    return bool(
        np.linalg.norm(D[:3, 3]) <= STILL_TRANSLATION_M
        and rotation_angle(D[:3, :3]) <= STILL_ROTATION_RAD
    )


def _placed_still_frames(
    depth: list[DepthFrame], trajectory: PoseTrajectory, what: str, warnings: list[str]
) -> list[tuple[DepthFrame, Matrix]]:
    """Frames with their flange pose, keeping those taken with the robot at rest."""
    placed = []
    for f in depth:
        try:
            placed.append((f, trajectory.at(f.stamp_ns)))
        except MissingDataError as err:
            warnings.append(f"{what}: depth frame at {f.stamp_ns} dropped ({err})")
    if not placed:
        return []
    ref = placed[len(placed) // 2][1]
    still = [(f, T) for f, T in placed if is_still(T, ref)]
    if len(still) < len(placed):
        warnings.append(
            f"{what}: {len(placed) - len(still)} of {len(placed)} frames were taken while the "
            "robot still moved; they are left out"
        )
    return still


def _nearest_color(
    reader: SessionReader,
    window: tuple[int, int],
    *,
    stamp_ns: int,
    camera: CameraModel,
    what: str,
    warnings: list[str],
) -> npt.NDArray[np.uint8] | None:
    """The colour frame of the window nearest ``stamp_ns`` (decoded alone), if usable."""
    encoded = list(reader.encoded_color(*window))
    if not encoded:
        warnings.append(f"{what}: no colour frame; the cloud has no colours")
        return None
    nearest = min(encoded, key=lambda e: abs(e.stamp_ns - stamp_ns))
    try:
        color = decode_color(nearest.data, nearest.format)
    except FormatError as err:
        warnings.append(f"{what}: colour frame unreadable ({err}); the cloud has no colours")
        return None
    if color.shape != (camera.color.height, camera.color.width, 3):
        warnings.append(f"{what}: colour frame size differs from camera_info; no colours")
        return None
    return color


def _load_view(
    reader: SessionReader,
    pose: ScanPose,
    trajectory: PoseTrajectory,
    camera: CameraModel,
    warnings: list[str],
) -> ScanView | None:
    window = (pose.begin_ns, pose.end_ns + 1)
    what = f"scan pose {pose.index} ({pose.label or 'no label'})"
    depth = sorted(reader.depth_frames(*window), key=lambda f: f.stamp_ns)
    if not depth:
        warnings.append(f"{what} has no depth frames; it is left out")
        return None
    still = _placed_still_frames(depth, trajectory, what, warnings)
    if not still:
        warnings.append(f"{what}: no depth frame has a robot pose; it is left out")
        return None
    frames_mm = [f.depth_mm for f, _ in still]
    shapes = {a.shape for a in frames_mm}
    if shapes != {(camera.depth.height, camera.depth.width)}:
        warnings.append(
            f"{what}: depth frames of size {sorted(shapes)} do not match the depth camera_info "
            f"({camera.depth.width}x{camera.depth.height}); it is left out"
        )
        return None
    keep = select_rest_frames(breathing_offsets_mm(frames_mm))
    fused = temporal_median_m([frames_mm[k] for k in keep])
    valid = float(np.isfinite(fused).mean())
    if valid < MIN_VALID_FRACTION:
        warnings.append(
            f"{what}: the fused depth is valid on {valid:.1%} of the pixels (frames with no "
            "valid depth: camera covered, or nothing within range); it is left out"
        )
        return None
    mid_frame, T_mid = still[int(keep[len(keep) // 2])]
    times = [still[k][0].metadata.get("world_time_s") for k in keep]
    sim_times = [float(t) for t in times if isinstance(t, int | float)]
    return ScanView(
        index=pose.index,
        label=pose.label,
        depth_m=fused,
        color_bgr=_nearest_color(
            reader,
            window,
            stamp_ns=mid_frame.stamp_ns,
            camera=camera,
            what=what,
            warnings=warnings,
        ),
        camera=camera,
        T_base_tool0=T_mid,
        stamp_ns=mid_frame.stamp_ns,
        frames_used=len(keep),
        frames_total=len(depth),
        rest_phase_known=(depth[-1].stamp_ns - depth[0].stamp_ns) / 1e9 >= BREATH_WINDOW_S,
        sim_time_s=float(np.median(sim_times)) if sim_times else None,
    )


def open_session_basics(
    reader: SessionReader, f: Path, kinds: tuple[SessionKind, ...]
) -> tuple[SessionInfo, Calibration, CameraModel]:
    """The session record, calibration and camera model, or a ProcessingError saying what lacks."""
    info = reader.session
    if info.kind not in kinds:
        raise ProcessingError(
            f"{f} is a {info.kind} session; this step needs a "
            f"{' or '.join(str(k) for k in kinds)} session"
        )
    calibration = reader.calibration
    if calibration is None:
        raise ProcessingError(
            f"{f} has no calibration record (T_tool0_camera); pass one with --rig rig.toml"
        )
    try:
        camera = reader.camera_model()
    except MissingDataError as err:
        raise ProcessingError(f"{err}; the recording lacks the camera's calibration") from err
    return info, calibration, camera


def load_scan_session(
    path: str | os.PathLike[str],
    *,
    kinds: tuple[SessionKind, ...] = (SessionKind.SCAN,),
    progress: ProgressCallback = no_progress,
) -> ScanSession:
    """Open a session and fuse one :class:`ScanView` per scan pose (see the module docstring).

    Parameters
    ----------
    path : path
        A session folder (holding ``session.mcap``) or the file.
    kinds : tuple of SessionKind
        Session kinds accepted.
    progress : callable, optional
        ``progress(done, total)`` over the scan poses.

    Raises
    ------
    ProcessingError
        No scan events, no robot poses, a session of another kind, fewer than two usable poses.
    FormatError
        The file itself is damaged or not a session (from the reader).

    """
    f = session_file(path)
    digest = file_sha256(f)
    with open_reader(f) as reader:
        info, calibration, camera = open_session_basics(reader, f, kinds)
        events, trajectory, data_end = read_events_and_trajectory(reader)
        poses = group_scan_poses(events, data_end)
        detail = next((e.detail for e in events if e.kind == EventKind.SCAN_START), {})
        if not poses:
            raise ProcessingError(
                f"{f} has no scan events (scan_pose_begin/scan_pose_end), so its frames cannot "
                "be grouped by scan pose; record it with auscult record (which marks every "
                "pose), or add the events"
            )
        if trajectory is None:
            raise ProcessingError(
                f"{f} has no /tcp_pose_broadcaster/pose samples: without the robot's pose the "
                "views cannot be placed"
            )
        warnings: list[str] = []
        views: list[ScanView] = []
        for k, pose in enumerate(poses):
            try:
                view = _load_view(reader, pose, trajectory, camera, warnings)
            except ProcessingError as err:
                warnings.append(f"scan pose {pose.index}: {err}; it is left out")
                view = None
            if view is not None:
                views.append(view)
            progress(k + 1, len(poses))
    for w in warnings:
        logger.info("%s", w)  # returned with the session; the caller shows them
    return ScanSession(
        path=f,
        sha256=digest,
        info=info,
        calibration=calibration,
        camera=camera,
        views=views,
        warnings=warnings,
        scan_detail=dict(detail),
    )
