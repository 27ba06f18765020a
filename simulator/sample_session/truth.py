"""The ``session`` facts of a generated session's ground truth: what the file cannot know.

The true hand-eye transform goes into ``ground_truth.json``'s ``T_tool0_camera``; these facts sit
under its free-form ``session`` key (``docs/sample-sessions.md`` lists them): which file they
belong to (name and SHA-256), how stamps map to the world's breathing clock, the nominal
mounting and the exact error, the chest point the scan was planned on, and per pose the true
flange and camera poses the frames were rendered from; for the hand-eye routine the board's
true pose.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from formats.geometry import invert, rotation_angle
from formats.targets import sha256_file

if TYPE_CHECKING:
    from pathlib import Path

    from simulator.sample_session.plan import Capture, PlannedPose, RobotTrack, Timeline
    from simulator.sample_session.scenario import Scenario
    from simulator.sample_session.spec import SessionSpec


def _mat(T: Any) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T, dtype=np.float64)]


def _pose_truth(world: Scenario, capture: Capture, track: RobotTrack) -> dict[str, Any]:
    pose: PlannedPose = capture.pose
    k = track.tick_at(capture.begin_ns)
    T_tool0 = track.T_base_tool0_true[k]
    return {
        "index": pose.index,
        "name": pose.name,
        "label": pose.label,
        "q": [float(v) for v in track.q_target[k]],
        "T_base_tool0": _mat(T_tool0),
        "T_base_camera": _mat(T_tool0 @ world.mounting.T_tool0_camera_true),
        "arrive_ns": capture.arrive_ns,
        "begin_ns": capture.begin_ns,
        "end_ns": capture.end_ns,
        "frames": len(capture.frames),
    }


def ground_truth_facts(
    world: Scenario,
    *,
    spec: SessionSpec,
    session_id: str,
    session_path: Path,
    timeline: Timeline,
    track: RobotTrack,
    world_time_at_start_s: float,
    software_version: str,
) -> dict[str, object]:
    """The ground truth's ``session`` facts: what the file cannot know."""
    m = world.mounting
    error = invert(m.nominal.T_tool0_camera) @ m.T_tool0_camera_true
    out: dict[str, object] = {
        "generator": "auscult sim session",
        "software_version": software_version,
        "session_id": session_id,
        "session_file": session_path.name,
        "session_sha256": sha256_file(session_path),
        "routine": spec.routine.value,
        "start_ns": timeline.start_ns,
        "world_time_at_start_s": world_time_at_start_s,
        "world_time_note": (
            "world time (breathing clock) of a stamp t_ns is world_time_at_start_s + "
            "(t_ns - start_ns) / 1e9; frames also carry it as metadata world_time_s"
        ),
        "T_tool0_camera_nominal": _mat(m.nominal.T_tool0_camera),
        "hand_eye_error": {
            "translation_mm": float(np.linalg.norm(error[:3, 3]) * 1000.0),
            "rotation_deg": float(np.degrees(rotation_angle(error[:3, :3]))),
            "configured_mm": world.config.calibration.camera_error_mm,
            "configured_deg": world.config.calibration.camera_error_deg,
            "seed": world.config.calibration.error_seed,
        },
        "T_base_chest_planned": _mat(world.patient.placed.T_base_chest_planned),
        "camera": {
            "serial": world.config.camera.serial,
            "seed": world.config.camera.seed,
            "noise_scale": world.config.camera.noise_scale,
        },
        "poses": [_pose_truth(world, c, track) for c in timeline.captures],
    }
    if world.board is not None:
        out["calibration_target"] = {
            **world.board.spec.as_dict(),
            "T_base_board": _mat(world.board.T_base_board),
            "frame_note": "OpenCV's board frame: origin at the chessboard corner of row 0, "
            "column 0; x along columns, y along rows, z into the board",
        }
    return out
