"""Synthetic session content: camera-like images and a small session with every stream.

Used by the format benchmark (``auscult bench format``) and by tests and examples that need a
valid session file without the simulator. Nothing here pretends to be a rendering of a body:
the depth image is a smooth torso-like surface with noise and dropouts of the magnitude an L515
shows (noise model *assumed*, see ``body_depth_mm``), the colour image a skin-toned blob with
fabric-like texture and three dark marker dots, so the codecs see realistic entropy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final

import numpy as np
import numpy.typing as npt

from formats.camera import CameraIntrinsics, DepthToColor
from formats.compression import Compression
from formats.events import EventKind, scan_pose_detail
from formats.geometry import make_transform, pose_vector_to_matrix, rotvec_to_matrix
from formats.images import encode_color, encode_depth
from formats.metadata import (
    Calibration,
    ClockAnchor,
    DeviceInfo,
    DeviceRole,
    RigDescription,
    SessionInfo,
    SessionKind,
)
from formats.samples import (
    AudioChunk,
    CameraInfoSample,
    ColorFrame,
    DepthFrame,
    EncodedImage,
    Event,
    JointStateSample,
    NetFTRecord,
    PoseSample,
    RobotStateSample,
    ServoSample,
    SpringSample,
    StreamHealth,
    TransformSample,
    WrenchSample,
)
from formats.topics import COLOR_JPEG_FORMAT, COMPRESSED_DEPTH_FORMAT, Frames
from formats.writer import SessionWriter, calibration_transforms

if TYPE_CHECKING:
    import os

L515_DEPTH_UNIT_MM: Final = 0.25
_START_NS: Final = 1_750_000_000_000_000_000


def body_depth_mm(
    width: int, height: int, rng: np.random.Generator, *, distance_mm: float = 550.0
) -> npt.NDArray[np.uint16]:
    """A supine torso seen from above, in mm (uint16, 0 = no return).

    Surface: a half-elliptic cylinder 170 mm high across the image with two chest bumps, on a
    table 250 mm further away. Noise *assumed* L515-like: Gaussian with sigma = 0.5 mm + 2 mm
    per m^2 of range (about 1.1 mm at 0.55 m), quantised to the 0.25 mm device unit, 1 % random
    dropouts, and flying pixels mixed across the silhouette edge.
    """
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    x = (u - width / 2) / (0.32 * width)
    y = (v - height / 2) / (0.45 * height)
    inside = np.abs(x) < 1.0
    dome = np.sqrt(np.clip(1.0 - x * x, 0.0, 1.0)) * 170.0
    bumps = 12.0 * (
        np.exp(-(((x - 0.35) ** 2) + (y + 0.25) ** 2) / 0.02)
        + np.exp(-(((x + 0.35) ** 2) + (y + 0.25) ** 2) / 0.02)
    )
    table = distance_mm + 250.0 + 10.0 * y
    z = np.where(inside, distance_mm + 170.0 - dome - bumps * inside, table)
    sigma = 0.5 + 2.0 * (z / 1000.0) ** 2
    z = z + rng.standard_normal(z.shape, dtype=np.float32) * sigma
    edge = np.abs(np.abs(x) - 1.0) < 2.0 / (0.32 * width)
    mix = rng.random(z.shape, dtype=np.float32)
    z = np.where(edge, mix * z + (1 - mix) * table, z)
    z = np.round(z / L515_DEPTH_UNIT_MM) * L515_DEPTH_UNIT_MM
    z[rng.random(z.shape, dtype=np.float32) < 0.01] = 0.0
    out: npt.NDArray[np.uint16] = np.round(z).astype(np.uint16)
    return out


def textured_color(width: int, height: int, rng: np.random.Generator) -> npt.NDArray[np.uint8]:
    """A BGR image: skin-toned torso with fabric-like texture on a grey-blue table, 3 markers."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    x = (u - width / 2) / (0.30 * width)
    y = (v - height / 2) / (0.45 * height)
    inside = (np.abs(x) < 1.0)[..., None]
    skin = np.array([150, 180, 225], dtype=np.float32)  # BGR
    table = np.array([120, 105, 95], dtype=np.float32)
    shade = (1.0 - 0.35 * x * x)[..., None]
    weave = 6.0 * np.sin(u * 0.9)[..., None] * np.sin(v * 0.7)[..., None]
    img = np.where(inside, skin * shade, table + weave)
    img += rng.normal(0.0, 4.0, img.shape).astype(np.float32)
    for mx, my in ((-0.35, -0.25), (0.35, -0.25), (0.0, 0.35)):
        r2 = (x - mx) ** 2 + ((y - my) * 0.45 / 0.30) ** 2
        img[r2 < 0.004] = (40, 40, 60)
    out: npt.NDArray[np.uint8] = np.clip(img, 0, 255).astype(np.uint8)
    return out


def example_calibration() -> Calibration:
    """A plausible CAD calibration: camera 60 mm off the flange, stethoscope 180 mm out."""
    return Calibration(
        T_tool0_camera=make_transform(rotvec_to_matrix([0.0, 0.0, np.pi / 2]), [0.0, 0.06, 0.04]),
        T_tool0_stethoscope=make_transform(np.eye(3), [0.0, 0.0, 0.18]),
        T_tool0_netft=make_transform(np.eye(3), [0.0, 0.0, 0.01]),
        spring_constant_n_per_m=900.0,
        source="cad",
        calibrated_on="2025-01-01",
    )


def example_rig() -> RigDescription:
    """A rig record naming every device of the paper's rig (serials made up)."""
    return RigDescription(
        name="example-rig",
        devices=(
            DeviceInfo(
                role=DeviceRole.ROBOT,
                model="UR5e",
                serial="20235500001",
                firmware="5.15.0",
                properties={"controller_version": "5.15.0.1234"},
            ),
            DeviceInfo(role=DeviceRole.CAMERA, model="L515", serial="f0000001", firmware="1.5.8.1"),
            DeviceInfo(
                role=DeviceRole.FORCE_TORQUE,
                model="Axia80-M20",
                serial="FT00001",
                firmware="1.0",
                properties={
                    "counts_per_force": "1000000",
                    "counts_per_torque": "1000000",
                    "force_units": "N",
                    "torque_units": "Nm",
                },
            ),
            DeviceInfo(role=DeviceRole.SERVO, model="L12-20PT-3", properties={"servo_id": "0"}),
            DeviceInfo(role=DeviceRole.DAQ, model="Analog Discovery 2", serial="SN:210321A00000"),
        ),
    )


@dataclass
class ExampleContent:
    """Every sample written by ``write_example_session``, by stream, for comparisons."""

    info: SessionInfo
    clock: ClockAnchor
    color: list[ColorFrame] = field(default_factory=list)
    depth: list[DepthFrame] = field(default_factory=list)
    color_info: list[CameraInfoSample] = field(default_factory=list)
    depth_info: list[CameraInfoSample] = field(default_factory=list)
    depth_to_color: DepthToColor | None = None
    tf_static: list[TransformSample] = field(default_factory=list)
    tf: list[TransformSample] = field(default_factory=list)
    joints: list[JointStateSample] = field(default_factory=list)
    poses: list[PoseSample] = field(default_factory=list)
    robot: list[RobotStateSample] = field(default_factory=list)
    ur_wrench: list[WrenchSample] = field(default_factory=list)
    netft_wrench: list[WrenchSample] = field(default_factory=list)
    netft_raw: list[NetFTRecord] = field(default_factory=list)
    spring: list[SpringSample] = field(default_factory=list)
    servo: list[ServoSample] = field(default_factory=list)
    audio: list[AudioChunk] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    health: list[StreamHealth] = field(default_factory=list)


def write_example_session(
    path: str | os.PathLike[str],
    *,
    seed: int = 0,
    poses: int = 2,
    frames_per_pose: int = 2,
    image_size: tuple[int, int] = (64, 48),
    compression: Compression | str = Compression.LZ4,
    chunk_size: int = 64 * 1024,
    encode_in_writer: bool = True,
) -> ExampleContent:
    """Write a small scan session with every topic of format v1; return what was written.

    Robot streams run at 100 Hz over ``poses`` x 0.2 s (scaled down from 500 Hz to keep the
    file small), frames at 10 Hz inside each pose window. ``encode_in_writer=False`` passes
    pre-encoded payloads instead, the path the recorder's encoder pool takes.
    """
    rng = np.random.default_rng(seed)
    w, h = image_size
    t0 = _START_NS
    clock = ClockAnchor(wall_time_ns=t0, monotonic_ns=123_456_789, host="example")
    info = SessionInfo(
        session_id=f"example-{seed}",
        subject_id="S000",
        operator="tester",
        kind=SessionKind.SCAN,
        created_ns=t0,
        software_version="0.0-example",
    )
    out = ExampleContent(info=info, clock=clock)
    calib = example_calibration()
    d2c = DepthToColor(
        T_color_depth=make_transform(rotvec_to_matrix([0.0, 0.01, 0.0]), [0.015, 0, 0])
    )
    out.depth_to_color = d2c
    depth_k = CameraIntrinsics(width=w, height=h, fx=w * 0.7, fy=w * 0.71, ppx=w / 2, ppy=h / 2)
    color_k = CameraIntrinsics(
        width=w, height=h, fx=w * 0.9, fy=w * 0.9, ppx=w / 2 - 0.5, ppy=h / 2 + 0.25,
        model="inverse_brown_conrady", coeffs=(0.1, -0.05, 0.001, 0.002, 0.01),
    )  # fmt: skip
    with SessionWriter(
        path,
        session=info,
        clock=clock,
        rig=example_rig(),
        calibration=calib,
        rig_toml='[rig]\nname = "example-rig"\n',
        compression=compression,
        chunk_size=chunk_size,
    ) as writer:
        out.tf_static = calibration_transforms(calib, d2c, stamp_ns=t0, log_time_ns=t0)
        writer.write_static_transforms(out.tf_static)
        for which, k, frame in (
            ("c", color_k, Frames.COLOR_OPTICAL),
            ("d", depth_k, Frames.DEPTH_OPTICAL),
        ):
            sample = CameraInfoSample(stamp_ns=t0, log_time_ns=t0, frame_id=frame, intrinsics=k)
            (writer.write_color_info if which == "c" else writer.write_depth_info)(sample)
            (out.color_info if which == "c" else out.depth_info).append(sample)
        writer.write_depth_to_color(d2c, stamp_ns=t0, log_time_ns=t0)
        _event(writer, out, stamp_ns=t0, kind=EventKind.SESSION_START, source="recorder")
        _event(
            writer, out, stamp_ns=t0 + 1, kind=EventKind.SCAN_START, detail={"pose_count": poses}
        )
        t = t0 + 1_000_000
        frame_number = 100
        sample_index = 0
        for pose in range(poses):
            commanded = pose_vector_to_matrix([0.4 - 0.1 * pose, -0.2, 0.3, 3.1, 0.05 * pose, 0.0])
            _event(
                writer, out, stamp_ns=t, kind=EventKind.SCAN_POSE_BEGIN, index=pose,
                label=f"x={-200 + 100 * pose}mm h=300mm", detail=scan_pose_detail(commanded),
            )  # fmt: skip
            for step in range(20):
                ts = t + step * 10_000_000
                lt = ts + 300_000
                _robot_step(writer, out, ts=ts, lt=lt, commanded=commanded, rng=rng)
                if step % 10 == 0:
                    chunk = AudioChunk(
                        stamp_ns=ts, log_time_ns=lt, sample_rate_hz=4000,
                        first_sample_index=sample_index,
                        samples=rng.integers(-2000, 2000, (400, 1), dtype=np.int16),
                    )  # fmt: skip
                    sample_index += 400
                    writer.write_audio(chunk)
                    out.audio.append(chunk)
                if step % (20 // frames_per_pose) == 5 % (20 // frames_per_pose):
                    frame_number += 1
                    _frame_pair(
                        writer, out, ts=ts, lt=lt, frame_number=frame_number, size=(w, h),
                        rng=rng, encode_in_writer=encode_in_writer,
                    )  # fmt: skip
            t_end = t + 20 * 10_000_000
            _event(writer, out, stamp_ns=t_end, kind=EventKind.SCAN_POSE_END, index=pose,
                   detail={"frames": frames_per_pose})  # fmt: skip
            health = StreamHealth(
                stamp_ns=t_end, log_time_ns=t_end + 1, stream="camera", rate_hz=10.0,
                received=frame_number, dropped=pose, queue_depth=1, queue_capacity=8,
            )  # fmt: skip
            writer.write_health(health)
            out.health.append(health)
            t = t_end + 50_000_000
        _event(writer, out, stamp_ns=t, kind=EventKind.SCAN_END, detail={"completed_poses": poses})
        _event(writer, out, stamp_ns=t + 1, kind=EventKind.SESSION_END, detail={"reason": "done"})
        writer.set_recorder_stats(dropped={"camera": 0}, recorder={"encoder_threads": "2"})
    return out


def _frame_pair(
    writer: SessionWriter,
    out: ExampleContent,
    *,
    ts: int,
    lt: int,
    frame_number: int,
    size: tuple[int, int],
    rng: np.random.Generator,
    encode_in_writer: bool,
) -> None:
    w, h = size
    color = ColorFrame(
        stamp_ns=ts + 1000, log_time_ns=lt + 2_000_000, frame_number=frame_number,
        image=textured_color(w, h, rng), frame_id=Frames.COLOR_OPTICAL,
        metadata={"exposure_us": 166, "frame_number": frame_number},
    )  # fmt: skip
    depth = DepthFrame(
        stamp_ns=ts + 2000, log_time_ns=lt + 2_100_000, frame_number=frame_number,
        depth_mm=body_depth_mm(w, h, rng), frame_id=Frames.DEPTH_OPTICAL,
        metadata={"frame_number": frame_number},
    )  # fmt: skip
    if encode_in_writer:
        writer.write_color_frame(color)
        writer.write_depth_frame(depth)
    else:
        writer.write_encoded_color(EncodedImage(
            stamp_ns=color.stamp_ns, log_time_ns=color.log_time_ns, frame_id=color.frame_id,
            format=COLOR_JPEG_FORMAT, data=encode_color(color.image),
            frame_number=frame_number, metadata=color.metadata,
        ))  # fmt: skip
        writer.write_encoded_depth(EncodedImage(
            stamp_ns=depth.stamp_ns, log_time_ns=depth.log_time_ns, frame_id=depth.frame_id,
            format=COMPRESSED_DEPTH_FORMAT, data=encode_depth(depth.depth_mm),
            frame_number=frame_number, metadata=depth.metadata,
        ))  # fmt: skip
    out.color.append(color)
    out.depth.append(depth)


def _event(
    writer: SessionWriter,
    out: ExampleContent,
    *,
    stamp_ns: int,
    kind: EventKind,
    index: int = 0,
    label: str = "",
    source: str = "recorder",
    detail: dict[str, object] | None = None,
) -> None:
    event = Event(
        stamp_ns=stamp_ns, log_time_ns=stamp_ns + 10, kind=kind, source=source, index=index,
        label=label, detail=dict(detail or {}),
    )  # fmt: skip
    writer.write_event(event)
    out.events.append(event)


def _robot_step(
    writer: SessionWriter,
    out: ExampleContent,
    *,
    ts: int,
    lt: int,
    commanded: npt.NDArray[np.float64],
    rng: np.random.Generator,
) -> None:
    q = rng.normal(0.0, 1.0, 6)
    joints = JointStateSample(
        stamp_ns=ts, log_time_ns=lt, position=q, velocity=q * 0.01, effort=q * 2.0
    )
    T = commanded.copy()
    T[:3, 3] += rng.normal(0.0, 1e-4, 3)
    pose = PoseSample(stamp_ns=ts, log_time_ns=lt, T_base_tool0=T)
    robot = RobotStateSample(
        stamp_ns=ts, log_time_ns=lt, controller_time_s=ts / 1e9 - 1.7e9, robot_mode=7,
        safety_mode=1, runtime_state=2, robot_status_bits=3, safety_status_bits=1,
        speed_scaling=1.0, target_q=q, actual_tcp_speed=q * 0.001,
    )  # fmt: skip
    f = rng.normal(0.0, 1.0, 3)
    ur = WrenchSample(stamp_ns=ts, log_time_ns=lt, frame_id=Frames.TOOL0_CONTROLLER,
                      force=f, torque=f * 0.1)  # fmt: skip
    nf = WrenchSample(stamp_ns=ts + 5, log_time_ns=lt + 5, frame_id=Frames.NETFT,
                      force=f * 1.01, torque=f * 0.11)  # fmt: skip
    raw = NetFTRecord(
        stamp_ns=ts + 5, log_time_ns=lt + 5, rdt_sequence=len(out.netft_raw) + 1,
        ft_sequence=9000 + len(out.netft_raw), status=0,
        counts=np.round(np.concatenate([f * 1.01, f * 0.11]) * 1e6).astype(np.int32),
    )  # fmt: skip
    spring = SpringSample(stamp_ns=ts, log_time_ns=lt, compression_m=float(abs(f[0]) * 1e-3))
    servo = ServoSample(
        stamp_ns=ts, log_time_ns=lt, servo_id=0, goal_position_raw=2047,
        present_position_raw=2040, goal_position_m=0.0135, present_position_m=0.01345,
        moving=False, force_on=True, error_bits=0, overload=False, voltage_v=12.1,
    )  # fmt: skip
    tf = TransformSample(stamp_ns=ts, log_time_ns=lt, parent=Frames.BASE, child=Frames.TOOL0,
                         T_parent_child=T)  # fmt: skip
    writer.write_joint_state(joints)
    writer.write_tcp_pose(pose)
    writer.write_robot_state(robot)
    writer.write_ur_wrench(ur)
    writer.write_netft_wrench(nf)
    writer.write_netft_raw(raw)
    writer.write_spring(spring)
    writer.write_servo(servo)
    writer.write_tf([tf])
    out.joints.append(joints)
    out.poses.append(pose)
    out.robot.append(robot)
    out.ur_wrench.append(ur)
    out.netft_wrench.append(nf)
    out.netft_raw.append(raw)
    out.spring.append(spring)
    out.servo.append(servo)
    out.tf.append(tf)
