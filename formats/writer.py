"""``SessionWriter``: writes one session file (MCAP, ROS 2 profile, CDR, ``ros2msg`` schemas).

Usage::

    with SessionWriter(path, session=info, clock=ClockAnchor.now(), rig=rig,
                       calibration=calib, rig_toml=toml_text) as writer:
        tf = calibration_transforms(calib, d2c, stamp_ns=t, log_time_ns=t)
        writer.write_static_transforms(tf)
        writer.write_joint_state(JointStateSample(...))
        writer.write_encoded_color(EncodedImage(...))       # bytes from an encoder thread
        ...

Every write takes two explicit times on the session clock: ``log_time_ns`` (host receive time,
MCAP ``log_time``) and ``stamp_ns`` (device acquisition time; MCAP ``publish_time`` and
``header.stamp``). Nothing here reads a clock.

The file is opened with exclusive creation, so an existing file is never overwritten. Closing
(``close()`` or leaving the ``with`` block, also by an exception) always writes the statistics
metadata, the summary section with its Statistics record (``ros2 bag play`` needs it) and the
footer; when an exception unwound the block the stats record says so. A process that dies
without closing leaves a file the reader still reads up to its last complete chunk.

Threading: a writer belongs to one thread at a time. Encoding images is the expensive part and
happens outside: encoder threads call ``formats.images.encode_color`` / ``encode_depth`` (OpenCV
releases the GIL) and hand the bytes to the single writer thread, which calls
``write_encoded_color`` / ``write_encoded_depth``. Concurrent calls from two threads raise
``FormatError`` instead of corrupting the file.
"""

from __future__ import annotations

import logging
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Final, Self

from mcap.writer import CompressionType, Writer

from formats import camera_msgs, stream_msgs
from formats.compression import Compression
from formats.errors import FormatError, SessionExistsError
from formats.geometry import invert
from formats.images import DEFAULT_JPEG_QUALITY, encode_color, encode_depth
from formats.metadata import (
    Calibration,
    ClockAnchor,
    RigDescription,
    SessionInfo,
    SessionStats,
    StreamStats,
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
from formats.topics import (
    COLOR_JPEG_FORMAT,
    COMPRESSED_DEPTH_FORMAT,
    MESSAGE_ENCODING,
    PROFILE,
    RIG_CONFIG_ATTACHMENT,
    SCHEMA_ENCODING,
    Frames,
    Metadata,
    Topics,
    TopicSpec,
)
from formats.typestore import schema_text, typestore

if TYPE_CHECKING:
    from collections.abc import Sequence
    from types import TracebackType

    from formats.camera import DepthToColor

logger = logging.getLogger(__name__)

DEFAULT_CHUNK_SIZE: Final = 4 * 1024 * 1024
"""Bytes per chunk before it is compressed and written: about 6 frame pairs, or 0.2 s of a
30 fps recording, which bounds what a crash can lose."""


_MCAP_COMPRESSION: Final = {
    Compression.LZ4: CompressionType.LZ4,
    Compression.ZSTD: CompressionType.ZSTD,
    Compression.NONE: CompressionType.NONE,
}

_INFINITE: Final = "    sec: 9223372036\n    nsec: 854775807"


def qos_profile_yaml(*, latched: bool) -> str:
    """``offered_qos_profiles`` channel metadata as rosbag2 writes it (YAML list, numeric enums).

    Latched topics (``/tf_static``, camera_info, extrinsics) are offered transient-local with
    depth 1 so that ``ros2 bag play`` republishes them to late subscribers, as the real
    publishers do; all others reliable, volatile, keep-last 10.
    """
    durability = 1 if latched else 2  # rmw: 1 transient_local, 2 volatile
    depth = 1 if latched else 10
    return (
        f"- history: 1\n  depth: {depth}\n  reliability: 1\n  durability: {durability}\n"
        f"  deadline:\n{_INFINITE}\n  lifespan:\n{_INFINITE}\n  liveliness: 1\n"
        f"  liveliness_lease_duration:\n{_INFINITE}\n  avoid_ros_namespace_conventions: false"
    )


@dataclass
class _Channel:
    id: int
    spec: TopicSpec
    messages: int = 0
    first_log: int = 0
    last_log: int = 0
    min_latency: int = 0
    max_latency: int = 0
    out_of_order: int = 0

    def account(self, log_time: int, publish_time: int) -> None:
        latency = log_time - publish_time
        if self.messages == 0:
            self.first_log = log_time
            self.min_latency = self.max_latency = latency
        else:
            if log_time < self.last_log:
                self.out_of_order += 1
                if self.out_of_order == 1:
                    logger.warning(
                        "%s: log time went backwards (%d < %d); readers keep file order",
                        self.spec.topic,
                        log_time,
                        self.last_log,
                    )
            self.min_latency = min(self.min_latency, latency)
            self.max_latency = max(self.max_latency, latency)
        self.last_log = max(self.last_log, log_time)
        self.messages += 1

    def stats(self) -> StreamStats:
        return StreamStats(
            messages=self.messages,
            first_log_ns=self.first_log,
            last_log_ns=self.last_log,
            min_latency_ns=self.min_latency,
            max_latency_ns=self.max_latency,
            out_of_order=self.out_of_order,
        )


@dataclass
class _RecorderFigures:
    dropped: dict[str, int] = field(default_factory=dict)
    recorder: dict[str, str] = field(default_factory=dict)


def calibration_transforms(
    calibration: Calibration,
    depth_to_color: DepthToColor | None,
    *,
    stamp_ns: int,
    log_time_ns: int,
) -> list[TransformSample]:
    """The ``/tf_static`` tree of the mounting.

    ``tool0`` -> ``camera_depth_optical_frame`` (-> ``camera_color_optical_frame``),
    ``tool0`` -> ``stethoscope`` and ``tool0`` -> ``netft_link``.
    """

    def sample(parent: str, child: str, T: Any) -> TransformSample:
        return TransformSample(
            stamp_ns=stamp_ns, log_time_ns=log_time_ns, parent=parent, child=child, T_parent_child=T
        )

    out = [
        sample(Frames.TOOL0, Frames.DEPTH_OPTICAL, calibration.T_tool0_camera),
        sample(Frames.TOOL0, Frames.STETHOSCOPE, calibration.T_tool0_stethoscope),
    ]
    if depth_to_color is not None:
        out.append(
            sample(Frames.DEPTH_OPTICAL, Frames.COLOR_OPTICAL, invert(depth_to_color.T_color_depth))
        )
    if calibration.T_tool0_netft is not None:
        out.append(sample(Frames.TOOL0, Frames.NETFT, calibration.T_tool0_netft))
    return out


class SessionWriter:
    """Writes a session file; see the module docstring for times, closing and threading."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        session: SessionInfo,
        clock: ClockAnchor,
        rig: RigDescription | None = None,
        calibration: Calibration | None = None,
        rig_toml: str | bytes | None = None,
        compression: Compression | str = Compression.LZ4,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        software: str = "",
    ) -> None:
        self.path = Path(path)
        try:
            self._compression = Compression(compression)
        except ValueError:
            raise FormatError(
                f"compression {compression!r} is not one of {[c.value for c in Compression]}"
            ) from None
        if chunk_size < 1024:
            raise FormatError(f"chunk_size must be >= 1024 bytes, got {chunk_size}")
        self._lock = threading.Lock()
        self._channels: dict[str, _Channel] = {}
        self._schemas: dict[str, int] = {}
        self._figures = _RecorderFigures()
        self._closed = False
        self._ts = typestore()
        self._file = self._open_exclusive(self.path)
        try:
            self._mcap = Writer(
                self._file,
                chunk_size=chunk_size,
                compression=_MCAP_COMPRESSION[self._compression],
                enable_data_crcs=True,
            )
            library = f"auscult {software or session.software_version}".strip()
            self._mcap.start(profile=PROFILE, library=library)
            self._mcap.add_metadata(Metadata.SESSION, session.to_record())
            self._mcap.add_metadata(Metadata.CLOCK, clock.to_record())
            if rig is not None:
                self._mcap.add_metadata(Metadata.RIG, rig.to_record())
            if calibration is not None:
                self._mcap.add_metadata(Metadata.CALIBRATION, calibration.to_record())
            if rig_toml is not None:
                data = rig_toml.encode("utf-8") if isinstance(rig_toml, str) else rig_toml
                self._mcap.add_attachment(
                    create_time=session.created_ns,
                    log_time=session.created_ns,
                    name=RIG_CONFIG_ATTACHMENT,
                    media_type="application/toml",
                    data=data,
                )
        except OSError as err:
            self._file.close()
            raise FormatError(f"could not write {self.path}: {err}") from err
        logger.info("writing session %s to %s", session.session_id, self.path)

    @staticmethod
    def _open_exclusive(path: Path) -> IO[bytes]:
        if path.is_dir():
            raise SessionExistsError(f"{path} is a directory; give a file path ending in .mcap")
        try:
            return path.open("xb")
        except FileExistsError:
            raise SessionExistsError(
                f"{path} already exists; session files are never overwritten: "
                "choose another path or move the old file away"
            ) from None
        except OSError as err:
            raise FormatError(f"could not create {path}: {err}") from err

    # ----------------------------------------------------------------- lifecycle

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        reason = "" if exc is None else f"{type(exc).__name__}: {exc}"
        self.close(abort_reason=reason)

    @property
    def closed(self) -> bool:
        """Whether ``close()`` has run."""
        return self._closed

    def set_recorder_stats(
        self, *, dropped: dict[str, int] | None = None, recorder: dict[str, str] | None = None
    ) -> None:
        """Recorder tallies to store in the stats record at close (replaces earlier values)."""
        if dropped is not None:
            self._figures.dropped = {str(k): int(v) for k, v in dropped.items()}
        if recorder is not None:
            self._figures.recorder = {str(k): str(v) for k, v in recorder.items()}

    def flush(self, *, fsync: bool = False) -> None:
        """Write the chunk in progress to disk now (smaller chunks compress less; crash-safe)."""
        with self._owned():
            try:
                self._mcap.flush()  # type: ignore[no-untyped-call]
                if fsync:
                    os.fsync(self._file.fileno())
            except OSError as err:
                raise FormatError(f"could not write {self.path}: {err}") from err

    def close(self, *, abort_reason: str = "") -> None:
        """Write stats, summary and footer, then close the file. Safe to call twice."""
        if self._closed:
            return
        self._closed = True
        stats = SessionStats(
            finished_cleanly=not abort_reason,
            abort_reason=abort_reason,
            message_count=sum(c.messages for c in self._channels.values()),
            streams={topic: c.stats() for topic, c in self._channels.items()},
            dropped=self._figures.dropped,
            recorder=self._figures.recorder,
        )
        try:
            self._mcap.add_metadata(Metadata.STATS, stats.to_record())
            self._mcap.finish()  # type: ignore[no-untyped-call]
            self._file.flush()
        except OSError as err:
            raise FormatError(f"could not finish {self.path}: {err}") from err
        finally:
            self._file.close()
        if abort_reason:
            logger.warning("session file %s closed after an error: %s", self.path, abort_reason)

    # ----------------------------------------------------------------- generic

    def write_message(self, spec: TopicSpec, msg: Any, *, stamp_ns: int, log_time_ns: int) -> None:
        """Serialise a rosbags message object of ``spec.msgtype`` to ``spec.topic``."""
        stream_msgs.check_stamp(stamp_ns)
        stream_msgs.check_stamp(log_time_ns, name="log_time_ns")
        try:
            data = self._ts.serialize_cdr(msg, spec.msgtype)
        except Exception as err:  # rosbags raises many types for bad field values
            raise FormatError(
                f"could not serialise a {spec.msgtype} for {spec.topic}: {err!r}"
            ) from err
        self.write_serialized(spec, data, stamp_ns=stamp_ns, log_time_ns=log_time_ns)

    def write_serialized(
        self, spec: TopicSpec, data: bytes | memoryview, *, stamp_ns: int, log_time_ns: int
    ) -> None:
        """Append CDR bytes of ``spec.msgtype`` (publish_time = ``stamp_ns``)."""
        publish = stream_msgs.check_stamp(stamp_ns)
        log = stream_msgs.check_stamp(log_time_ns, name="log_time_ns")
        with self._owned():
            channel = self._channels.get(spec.topic) or self._register(spec)
            try:
                self._mcap.add_message(
                    channel_id=channel.id,
                    log_time=log,
                    data=data,  # type: ignore[arg-type]  # memoryview works: it is only written
                    publish_time=publish,
                    sequence=channel.messages & 0xFFFFFFFF,
                )
            except OSError as err:
                raise FormatError(f"could not write {self.path}: {err}") from err
            channel.account(log, publish)

    # ----------------------------------------------------------------- camera

    def write_color_frame(self, frame: ColorFrame, *, quality: int = DEFAULT_JPEG_QUALITY) -> None:
        """JPEG-encode ``frame.image`` in this thread and write it (prefer encoder threads)."""
        self.write_encoded_color(
            EncodedImage(
                stamp_ns=frame.stamp_ns,
                log_time_ns=frame.log_time_ns,
                frame_id=frame.frame_id or Frames.COLOR_OPTICAL,
                format=COLOR_JPEG_FORMAT,
                data=encode_color(frame.image, quality),
                frame_number=frame.frame_number,
                metadata=frame.metadata,
            )
        )

    def write_depth_frame(self, frame: DepthFrame) -> None:
        """PNG-encode ``frame.depth_mm`` in this thread and write it (prefer encoder threads)."""
        self.write_encoded_depth(
            EncodedImage(
                stamp_ns=frame.stamp_ns,
                log_time_ns=frame.log_time_ns,
                frame_id=frame.frame_id or Frames.DEPTH_OPTICAL,
                format=COMPRESSED_DEPTH_FORMAT,
                data=encode_depth(frame.depth_mm),
                frame_number=frame.frame_number,
                metadata=frame.metadata,
            )
        )

    def write_encoded_color(self, image: EncodedImage) -> None:
        """Write an already-encoded colour payload plus its per-frame metadata message."""
        self._write_image(Topics.COLOR_IMAGE, Topics.COLOR_METADATA, image)

    def write_encoded_depth(self, image: EncodedImage) -> None:
        """Write an already-encoded ``compressedDepth`` payload plus its metadata message."""
        self._write_image(Topics.DEPTH_IMAGE, Topics.DEPTH_METADATA, image)

    def _write_image(self, spec: TopicSpec, meta_spec: TopicSpec, image: EncodedImage) -> None:
        frame_id = image.frame_id or spec.frame_id
        msg = camera_msgs.compressed_image_msg(image.stamp_ns, frame_id, image.format, image.data)
        self.write_message(spec, msg, stamp_ns=image.stamp_ns, log_time_ns=image.log_time_ns)
        values = dict(image.metadata)
        if image.frame_number is not None:
            values["frame_number"] = int(image.frame_number)
        meta = stream_msgs.frame_metadata_msg(image.stamp_ns, frame_id, values)
        self.write_message(meta_spec, meta, stamp_ns=image.stamp_ns, log_time_ns=image.log_time_ns)

    def write_color_info(self, info: CameraInfoSample) -> None:
        """Colour ``camera_info`` (latched; write once, before the frames)."""
        self._write_info(Topics.COLOR_INFO, info)

    def write_depth_info(self, info: CameraInfoSample) -> None:
        """Depth ``camera_info`` (latched)."""
        self._write_info(Topics.DEPTH_INFO, info)

    def _write_info(self, spec: TopicSpec, info: CameraInfoSample) -> None:
        msg = camera_msgs.camera_info_msg(
            info.stamp_ns, info.frame_id or spec.frame_id, info.intrinsics
        )
        self.write_message(spec, msg, stamp_ns=info.stamp_ns, log_time_ns=info.log_time_ns)

    def write_depth_to_color(
        self, depth_to_color: DepthToColor, *, stamp_ns: int, log_time_ns: int
    ) -> None:
        """The depth-to-colour extrinsics (latched; the message has no header)."""
        msg = camera_msgs.extrinsics_msg(depth_to_color)
        self.write_message(Topics.DEPTH_TO_COLOR, msg, stamp_ns=stamp_ns, log_time_ns=log_time_ns)

    # ----------------------------------------------------------------- transforms

    def write_static_transforms(self, transforms: Sequence[TransformSample]) -> None:
        """One ``/tf_static`` message with all transforms (see ``calibration_transforms``)."""
        self._write_tf(Topics.TF_STATIC, transforms)

    def write_tf(self, transforms: Sequence[TransformSample]) -> None:
        """One ``/tf`` message (e.g. ``base`` -> ``tool0`` at the pose rate)."""
        self._write_tf(Topics.TF, transforms)

    def _write_tf(self, spec: TopicSpec, transforms: Sequence[TransformSample]) -> None:
        if not transforms:
            raise FormatError(f"{spec.topic}: no transforms given")
        msg = stream_msgs.tf_msg(transforms)
        self.write_message(
            spec,
            msg,
            stamp_ns=max(t.stamp_ns for t in transforms),
            log_time_ns=max(t.log_time_ns for t in transforms),
        )

    # ----------------------------------------------------------------- robot

    def write_joint_state(self, sample: JointStateSample) -> None:
        """``/joint_states``."""
        msg = stream_msgs.joint_state_msg(
            sample.stamp_ns, sample.names, sample.position, sample.velocity, sample.effort
        )
        self.write_message(
            Topics.JOINT_STATES, msg, stamp_ns=sample.stamp_ns, log_time_ns=sample.log_time_ns
        )

    def write_tcp_pose(self, sample: PoseSample) -> None:
        """``/tcp_pose_broadcaster/pose`` (flange pose in ``base``)."""
        msg = stream_msgs.pose_msg(sample.stamp_ns, sample.T_base_tool0, sample.frame_id)
        self.write_message(
            Topics.TCP_POSE, msg, stamp_ns=sample.stamp_ns, log_time_ns=sample.log_time_ns
        )

    def write_robot_state(self, sample: RobotStateSample) -> None:
        """``/ur/robot_state``."""
        msg = stream_msgs.robot_state_msg(sample)
        self.write_message(
            Topics.ROBOT_STATE, msg, stamp_ns=sample.stamp_ns, log_time_ns=sample.log_time_ns
        )

    def write_ur_wrench(self, sample: WrenchSample) -> None:
        """``/force_torque_sensor_broadcaster/wrench`` (the UR's own estimate)."""
        self._write_wrench(Topics.UR_WRENCH, sample)

    def write_netft_wrench(self, sample: WrenchSample) -> None:
        """``/netft/wrench`` (ATI sensor, converted with the sensor's counts per unit)."""
        self._write_wrench(Topics.NETFT_WRENCH, sample)

    def _write_wrench(self, spec: TopicSpec, sample: WrenchSample) -> None:
        msg = stream_msgs.wrench_msg(
            sample.stamp_ns, sample.frame_id or spec.frame_id, sample.force, sample.torque
        )
        self.write_message(spec, msg, stamp_ns=sample.stamp_ns, log_time_ns=sample.log_time_ns)

    def write_netft_raw(self, record: NetFTRecord) -> None:
        """``/netft/raw`` (the RDT record as received)."""
        msg = stream_msgs.netft_msg(record)
        self.write_message(
            Topics.NETFT_RAW, msg, stamp_ns=record.stamp_ns, log_time_ns=record.log_time_ns
        )

    # ----------------------------------------------------------------- end-effector

    def write_spring(self, sample: SpringSample) -> None:
        """``/spring/compression``."""
        msg = stream_msgs.spring_msg(sample)
        self.write_message(
            Topics.SPRING_COMPRESSION, msg, stamp_ns=sample.stamp_ns, log_time_ns=sample.log_time_ns
        )

    def write_servo(self, sample: ServoSample) -> None:
        """``/servo/state``."""
        msg = stream_msgs.servo_msg(sample)
        self.write_message(
            Topics.SERVO_STATE, msg, stamp_ns=sample.stamp_ns, log_time_ns=sample.log_time_ns
        )

    def write_audio(self, chunk: AudioChunk) -> None:
        """``/stethoscope/audio``."""
        msg = stream_msgs.audio_msg(chunk)
        self.write_message(
            Topics.AUDIO, msg, stamp_ns=chunk.stamp_ns, log_time_ns=chunk.log_time_ns
        )

    # ----------------------------------------------------------------- bookkeeping

    def write_event(self, event: Event) -> None:
        """``/auscult/events`` (kinds in ``formats.events.EventKind``)."""
        msg = stream_msgs.event_msg(event)
        self.write_message(
            Topics.EVENTS, msg, stamp_ns=event.stamp_ns, log_time_ns=event.log_time_ns
        )

    def write_health(self, health: StreamHealth) -> None:
        """``/auscult/health``."""
        msg = stream_msgs.health_msg(health)
        self.write_message(
            Topics.HEALTH, msg, stamp_ns=health.stamp_ns, log_time_ns=health.log_time_ns
        )

    # ----------------------------------------------------------------- internals

    def _register(self, spec: TopicSpec) -> _Channel:
        schema_id = self._schemas.get(spec.msgtype)
        if schema_id is None:
            schema_id = self._mcap.register_schema(
                name=spec.msgtype, encoding=SCHEMA_ENCODING, data=schema_text(spec.msgtype)
            )
            self._schemas[spec.msgtype] = schema_id
        channel_id = self._mcap.register_channel(
            topic=spec.topic,
            message_encoding=MESSAGE_ENCODING,
            schema_id=schema_id,
            metadata={
                "offered_qos_profiles": qos_profile_yaml(latched=spec.latched),
                "topic_type_hash": self._ts.hash_rihs01(spec.msgtype),
            },
        )
        channel = _Channel(id=channel_id, spec=spec)
        self._channels[spec.topic] = channel
        return channel

    def _owned(self) -> _Ownership:
        if self._closed:
            raise FormatError(f"{self.path} is closed; open a new SessionWriter to write more")
        return _Ownership(self._lock)


class _Ownership:
    """Holds the writer's lock for one call; a second thread arriving meanwhile is an error."""

    def __init__(self, lock: threading.Lock) -> None:
        self._lock = lock

    def __enter__(self) -> None:
        if not self._lock.acquire(blocking=False):
            raise FormatError(
                "SessionWriter called from two threads at once; hand encoded frames to a single "
                "writer thread (see formats.writer)"
            )

    def __exit__(self, *exc: object) -> None:
        self._lock.release()
