"""Loading a hand-eye calibration session: the board's corners at every calibration pose.

A calibration recording holds colour frames while the robot stands at 10-20 poses. Poses come
from the scan events when the recorder wrote them (``auscult record --routine hand-eye`` and
the virtual rig's sample sessions do); otherwise from the robot's own stillness: consecutive
colour frames whose flange poses agree to 0.2 mm / 0.02 deg form one pose. As for scans, one
pass over the file reads the events and the TCP pose stream, then only each pose's window is
read for its images. Up to ``frames_per_pose`` still frames per pose are detected and their
corners averaged.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from formats.calibration_target import DEFAULT_TARGET, CharucoTarget
from formats.errors import AuscultError, MissingDataError
from formats.events import EventKind
from formats.metadata import SessionKind
from formats.progress import ProgressCallback, no_progress
from formats.scan_poses import group_scan_poses
from processing.charuco import detect
from processing.errors import ProcessingError
from processing.hand_eye import BoardView
from processing.session_views import (
    file_sha256,
    is_still,
    open_reader,
    open_session_basics,
    read_events_and_trajectory,
    session_file,
)

if TYPE_CHECKING:
    import os
    from pathlib import Path

    from formats.camera import CameraModel
    from formats.geometry import Matrix
    from formats.metadata import Calibration, SessionInfo
    from formats.samples import ColorFrame
    from formats.trajectory import PoseTrajectory

logger = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True, eq=False)
class CalibrationSession:
    """The board views of a calibration session, and what the session says of itself."""

    path: Path
    sha256: str
    info: SessionInfo
    calibration: Calibration
    camera: CameraModel
    target: CharucoTarget
    views: list[BoardView]
    poses_total: int
    warnings: list[str] = field(default_factory=list)


def _still_groups(
    frames: list[ColorFrame], trajectory: PoseTrajectory
) -> list[list[tuple[ColorFrame, Matrix]]]:
    """Runs of consecutive frames taken at one flange pose (at least two frames each)."""
    groups: list[list[tuple[ColorFrame, Matrix]]] = []
    for f in frames:
        try:
            T = trajectory.at(f.stamp_ns)
        except MissingDataError:
            continue
        if groups and is_still(T, groups[-1][0][1]):
            groups[-1].append((f, T))
        else:
            groups.append([(f, T)])
    return [g for g in groups if len(g) >= 2]


def _target_of(detail: dict[str, Any], warnings: list[str]) -> CharucoTarget:
    doc = detail.get("target")
    if isinstance(doc, dict):
        try:
            return CharucoTarget.from_dict(doc)
        except AuscultError as err:
            warnings.append(f"the session's calibration target is unreadable ({err})")
    return DEFAULT_TARGET


def load_calibration_session(
    path: str | os.PathLike[str],
    *,
    target: CharucoTarget | None = None,
    frames_per_pose: int = 3,
    progress: ProgressCallback = no_progress,
) -> CalibrationSession:
    """Find the board at every calibration pose (see the module docstring).

    Parameters
    ----------
    path : path
        The calibration session folder (or its ``session.mcap``).
    target : CharucoTarget, optional
        The board; default: the one the session names (``scan_start`` detail ``target``),
        else :data:`formats.calibration_target.DEFAULT_TARGET`.
    frames_per_pose : int
        Still frames per pose whose detections are averaged.
    progress : callable, optional
        ``progress(done, total)`` over the poses.

    """
    f = session_file(path)
    digest = file_sha256(f)
    warnings: list[str] = []
    with open_reader(f) as reader:
        info, calibration, camera = open_session_basics(
            reader, f, (SessionKind.CALIBRATION, SessionKind.SCAN)
        )
        events, trajectory, data_end = read_events_and_trajectory(reader)
        if trajectory is None:
            raise ProcessingError(f"{f} has no robot poses (/tcp_pose_broadcaster/pose)")
        detail = next((e.detail for e in events if e.kind == EventKind.SCAN_START), {})
        board = target or _target_of(dict(detail), warnings)
        poses = group_scan_poses(events, data_end)
        groups: list[tuple[int, str, list[tuple[ColorFrame, Matrix]]]] = []
        if poses:
            for pose in poses:
                frames = sorted(
                    reader.color_frames(pose.begin_ns, pose.end_ns + 1), key=lambda c: c.stamp_ns
                )
                still = _still_groups(frames, trajectory) if frames else []
                best = max(still, key=len) if still else []
                groups.append((pose.index, pose.label, best))
        else:
            warnings.append("no scan events: calibration poses were found from robot stillness")
            frames = sorted(reader.color_frames(), key=lambda c: c.stamp_ns)
            groups = [(k, f"still-{k}", g) for k, g in enumerate(_still_groups(frames, trajectory))]
    views: list[BoardView] = []
    for k, (index, label, group) in enumerate(groups):
        if not group:
            warnings.append(f"pose {index} ({label}): no still colour frames; left out")
        else:
            mid = len(group) // 2
            lo = max(0, mid - frames_per_pose // 2)
            chosen = group[lo : lo + frames_per_pose]
            found = detect([c.image for c, _ in chosen], board, camera.color)
            if found is None:
                warnings.append(f"pose {index} ({label}): the board was not found; left out")
            else:
                T = chosen[len(chosen) // 2][1]
                views.append(BoardView(index=index, label=label, T_base_tool0=T, detection=found))
        progress(k + 1, len(groups))
    for w in warnings:
        logger.info("%s", w)  # returned with the session; the caller shows them
    return CalibrationSession(
        path=f,
        sha256=digest,
        info=info,
        calibration=calibration,
        camera=camera,
        target=board,
        views=views,
        poses_total=len(groups),
        warnings=warnings,
    )
