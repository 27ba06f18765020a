"""Every stream and writer option survives write -> read unchanged (colour: as encoded)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
import pytest
from session_asserts import assert_same

from formats.compression import Compression
from formats.images import decode_color, encode_color, encode_depth
from formats.reader import SessionReader
from formats.samples import ColorFrame, SpringSample
from formats.synthetic import (
    ExampleContent,
    example_calibration,
    example_rig,
    write_example_session,
)
from formats.topics import COLOR_JPEG_FORMAT, COMPRESSED_DEPTH_FORMAT, Topics

if TYPE_CHECKING:
    from pathlib import Path

# Transforms travel as translation + unit quaternion; back to a matrix they agree to ~1 ulp.
QUAT_ATOL = 1e-15


def _check_all_streams(path: Path, content: ExampleContent) -> None:
    with SessionReader(path) as r:
        assert r.indexed
        assert not r.truncated
        assert r.info == content.info
        assert r.clock == content.clock
        assert r.rig == example_rig()
        assert r.calibration == example_calibration()
        assert r.rig_toml == '[rig]\nname = "example-rig"\n'
        assert_same(list(r.joint_states()), content.joints)
        assert_same(list(r.tcp_poses()), content.poses, matrix_atol=QUAT_ATOL)
        assert_same(list(r.robot_states()), content.robot)
        assert_same(list(r.ur_wrenches()), content.ur_wrench)
        assert_same(list(r.netft_wrenches()), content.netft_wrench)
        assert_same(list(r.netft_raw()), content.netft_raw)
        # Range holds float32: the compression comes back rounded to float32 (2 nm at 2 cm).
        expected_spring = [
            dataclasses.replace(
                s,
                compression_m=float(np.float32(s.compression_m)),
                max_m=float(np.float32(s.max_m)),
            )
            for s in content.spring
        ]
        assert_same(list(r.spring()), expected_spring)
        assert all(isinstance(s, SpringSample) for s in r.spring())
        assert_same(list(r.servo()), content.servo)
        assert_same(list(r.audio()), content.audio)
        assert_same(list(r.events()), content.events)
        assert_same(list(r.health()), content.health)
        assert_same(list(r.tf()), content.tf, matrix_atol=QUAT_ATOL)
        assert_same(r.static_transforms(), content.tf_static, matrix_atol=QUAT_ATOL)
        assert_same(r.color_info(), content.color_info[0])
        assert_same(r.depth_info(), content.depth_info[0])
        assert_same(r.depth_to_color(), content.depth_to_color)
        assert_same(list(r.depth_frames()), content.depth)
        colour = list(r.color_frames())
        encoded = list(r.encoded_color())
        assert len(colour) == len(content.color) == len(encoded)
        for got, enc, want in zip(colour, encoded, content.color, strict=True):
            assert enc.format == COLOR_JPEG_FORMAT
            assert enc.data == encode_color(want.image)  # JPEG encoding is deterministic
            np.testing.assert_array_equal(got.image, decode_color(enc.data))
            assert_same(dataclasses.replace(got, image=want.image), want)
        stats = r.stats
        assert stats is not None
        assert stats.finished_cleanly
        assert stats.streams[Topics.JOINT_STATES.topic].messages == len(content.joints)
        assert stats.dropped == {"camera": 0}


@pytest.mark.parametrize("compression", list(Compression))
@pytest.mark.parametrize("encode_in_writer", [True, False])
def test_every_stream_round_trips(
    tmp_path: Path, compression: Compression, encode_in_writer: bool
) -> None:
    path = tmp_path / "s.mcap"
    content = write_example_session(
        path, compression=compression, encode_in_writer=encode_in_writer, seed=3
    )
    _check_all_streams(path, content)


def test_chunk_size_does_not_change_content(tmp_path: Path) -> None:
    small = write_example_session(tmp_path / "small.mcap", chunk_size=2048, seed=5)
    large = write_example_session(tmp_path / "large.mcap", chunk_size=16 * 2**20, seed=5)
    with SessionReader(tmp_path / "small.mcap") as a, SessionReader(tmp_path / "large.mcap") as b:
        assert a.chunk_count > 10 * b.chunk_count
        assert_same(list(a.joint_states()), small.joints)
        assert_same(list(b.joint_states()), large.joints)
        assert [m.data for _, m in a.raw_messages()] == [m.data for _, m in b.raw_messages()]


def test_encoded_payloads_are_stored_verbatim(example_session: tuple[Path, ExampleContent]) -> None:
    path, content = example_session
    with SessionReader(path) as r:
        depth = list(r.encoded_depth())
    assert [d.format for d in depth] == [COMPRESSED_DEPTH_FORMAT] * len(content.depth)
    assert [d.data for d in depth] == [encode_depth(f.depth_mm) for f in content.depth]
    assert [d.frame_number for d in depth] == [f.frame_number for f in content.depth]


def test_time_range_selects_by_stamp(example_session: tuple[Path, ExampleContent]) -> None:
    path, content = example_session
    stamps = [j.stamp_ns for j in content.joints]
    lo, hi = stamps[5], stamps[17]
    with SessionReader(path) as r:
        got = [j.stamp_ns for j in r.joint_states(lo, hi)]
        assert got == [s for s in stamps if lo <= s < hi]
        assert [j.stamp_ns for j in r.joint_states(start_ns=hi)] == [s for s in stamps if s >= hi]
        assert list(r.joint_states(hi, hi)) == []


def test_scan_pose_grouping(example_session: tuple[Path, ExampleContent]) -> None:
    path, content = example_session
    with SessionReader(path) as r:
        poses = r.scan_poses()
        assert [p.index for p in poses] == [0, 1]
        assert all(p.complete for p in poses)
        assert poses[0].label == "x=-200mm h=300mm"
        begin = [e for e in content.events if e.kind == "scan_pose_begin"]
        np.testing.assert_allclose(
            poses[1].commanded_T_base_tool0,
            _pose_of(begin[1].detail["commanded_tcp_pose"]),
            atol=1e-12,  # pose vector -> matrix through JSON doubles: exact up to rounding
        )
        groups = list(r.iter_scan_pose_frames())
    for group in groups:
        want = [f for f in content.color if group.pose.contains(f.stamp_ns)]
        assert [f.stamp_ns for f in group.color] == [f.stamp_ns for f in want]
        assert len(group.depth) == len(want) == 2
        assert all(isinstance(f, ColorFrame) for f in group.color)
    assert sum(len(g.color) for g in groups) == len(content.color)


def test_static_transform_chain(example_session: tuple[Path, ExampleContent]) -> None:
    path, content = example_session
    calib = example_calibration()
    assert content.depth_to_color is not None
    T_color_depth = content.depth_to_color.T_color_depth
    with SessionReader(path) as r:
        T_tool0_color = r.static_transform("tool0", "camera_color_optical_frame")
        T_color_steth = r.static_transform("camera_color_optical_frame", "stethoscope")
    # tool0 <- depth <- colour: T_tool0_color = T_tool0_depth @ inv(T_color_depth)
    expected = calib.T_tool0_camera @ np.linalg.inv(T_color_depth)
    np.testing.assert_allclose(T_tool0_color, expected, atol=1e-12)  # quaternion round trip
    np.testing.assert_allclose(
        T_color_steth, np.linalg.inv(expected) @ calib.T_tool0_stethoscope, atol=1e-12
    )


def _pose_of(vector: list[float]) -> np.ndarray:
    from formats.geometry import pose_vector_to_matrix

    return pose_vector_to_matrix(vector)
