"""Write session files from virtual-rig captures, as the recorder would (for processing tests).

A stand-in for ``auscult sim session`` while its generator lands: the same topics a scan or
calibration recording holds (camera streams with metadata, camera_info, extrinsics, tf_static,
500 Hz-like robot streams around each pose, scan events), built from
:mod:`bench.virtual_scans` captures, plus ``ground_truth.json`` beside it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from formats.events import EventKind, scan_pose_detail
from formats.metadata import Calibration, ClockAnchor, SessionInfo, SessionKind
from formats.samples import (
    CameraInfoSample,
    ColorFrame,
    DepthFrame,
    Event,
    JointStateSample,
    PoseSample,
)
from formats.topics import Frames
from formats.writer import SessionWriter, calibration_transforms
from rig.config import CAD_CALIBRATION

if TYPE_CHECKING:
    from pathlib import Path

    from bench.virtual_scans import Capture, VirtualRig

ROBOT_PERIOD_NS = 10_000_000
"""Robot streams at 100 Hz (the real 500 Hz only makes files bigger; interpolation is the same)."""


def _event(w: SessionWriter, stamp: int, kind: EventKind, index: int = 0, **kw: Any) -> None:
    w.write_event(Event(stamp_ns=stamp, log_time_ns=stamp + 1000, kind=kind, index=index, **kw))


def write_session(
    directory: Path,
    rig: VirtualRig,
    captures: list[Capture],
    *,
    kind: SessionKind = SessionKind.SCAN,
    calibration: Calibration | None = None,
    scan_detail: dict[str, Any] | None = None,
    events: bool = True,
    robot_poses: bool = True,
    depth: bool = True,
) -> Path:
    """``directory/session.mcap`` holding ``captures``; returns the file."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "session.mcap"
    t0 = captures[0].stamps_ns[0] - 2_000_000_000
    info = SessionInfo(
        session_id="test-session",
        subject_id="S900",
        operator="test",
        kind=kind,
        created_ns=t0,
        software_version="test",
    )
    cal = calibration or CAD_CALIBRATION
    cam = rig.session_camera
    with SessionWriter(
        path,
        session=info,
        clock=ClockAnchor(wall_time_ns=t0, monotonic_ns=1, host="test"),
        calibration=cal,
    ) as w:
        w.write_static_transforms(
            calibration_transforms(cal, cam.depth_to_color, stamp_ns=t0, log_time_ns=t0)
        )
        w.write_color_info(
            CameraInfoSample(
                stamp_ns=t0, log_time_ns=t0, frame_id=Frames.COLOR_OPTICAL, intrinsics=cam.color
            )
        )
        w.write_depth_info(
            CameraInfoSample(
                stamp_ns=t0, log_time_ns=t0, frame_id=Frames.DEPTH_OPTICAL, intrinsics=cam.depth
            )
        )
        w.write_depth_to_color(cam.depth_to_color, stamp_ns=t0, log_time_ns=t0)
        if events:
            _event(w, t0, EventKind.SESSION_START)
            _event(
                w,
                t0 + 1,
                EventKind.SCAN_START,
                detail={"pose_count": len(captures), **(scan_detail or {})},
            )
        frame_number = 0
        for cap in captures:
            begin = cap.stamps_ns[0] - 50_000_000
            end = cap.stamps_ns[-1] + 50_000_000
            if events:
                _event(
                    w,
                    begin,
                    EventKind.SCAN_POSE_BEGIN,
                    cap.index,
                    label=cap.label,
                    detail=scan_pose_detail(cap.T_base_tool0),
                )
            frames = list(
                zip(cap.stamps_ns, cap.depth_mm, cap.color_bgr, cap.world_times_s, strict=True)
            )
            robot = range(begin - 200_000_000, end + 200_000_000, ROBOT_PERIOD_NS)
            k = 0
            for t in robot:
                if robot_poses:
                    pose = PoseSample(
                        stamp_ns=t, log_time_ns=t + 300_000, T_base_tool0=cap.T_base_tool0
                    )
                    w.write_tcp_pose(pose)
                w.write_joint_state(
                    JointStateSample(
                        stamp_ns=t,
                        log_time_ns=t + 300_000,
                        position=np.zeros(6),
                        velocity=np.zeros(6),
                        effort=np.zeros(6),
                    )
                )
                while k < len(frames) and frames[k][0] <= t:
                    stamp, d, c, wt = frames[k]
                    frame_number += 1
                    meta = {"frame_number": frame_number, "world_time_s": wt}
                    w.write_color_frame(
                        ColorFrame(
                            stamp_ns=stamp,
                            log_time_ns=stamp + 20_000_000,
                            frame_number=frame_number,
                            image=c,
                            frame_id=Frames.COLOR_OPTICAL,
                            metadata=meta,
                        ),
                        quality=95,
                    )
                    if depth:
                        w.write_depth_frame(
                            DepthFrame(
                                stamp_ns=stamp,
                                log_time_ns=stamp + 20_000_000,
                                frame_number=frame_number,
                                depth_mm=d,
                                frame_id=Frames.DEPTH_OPTICAL,
                                metadata=meta,
                            )
                        )
                    k += 1
            if events:
                _event(w, end, EventKind.SCAN_POSE_END, cap.index, detail={"frames": len(frames)})
        if events:
            last = captures[-1].stamps_ns[-1] + 500_000_000
            _event(w, last, EventKind.SCAN_END, detail={"completed_poses": len(captures)})
    return path


def write_truth(directory: Path, rig: VirtualRig) -> Path:
    """``ground_truth.json`` + the true surface beside the session (true hand-eye included)."""
    from bench.virtual_scans import ground_truth
    from simulator.ground_truth import write_ground_truth

    assert rig.placed is not None
    return write_ground_truth(ground_truth(rig), directory, surface=rig.placed.body_mesh)
