"""Sample sessions of the scan routine: valid files with every stream, exact ground truth.

One session is generated per module (a coarse generated torso, 320x240 depth, 960x540 colour,
the paper's five poses, three frames each, breathing on) and checked the ways processing and the
recorder's acceptance tests will use such files.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import pytest
from world_patients import COARSE, coarse_patient

from formats.events import EventKind
from formats.geometry import invert, rotation_angle, transform_points
from formats.inspection import summarize
from formats.reader import SessionReader
from formats.topics import Topics
from formats.validation import validate_session
from rig.kinematics import fk
from rig.scan_poses import PAPER_OFFSETS_X_M
from simulator.config import CameraSimConfig, SimConfig
from simulator.errors import SimulationError
from simulator.ground_truth import distance_to_surface_m, load_ground_truth, load_true_surface
from simulator.sample_session import SessionSpec, build_scenario, generate_session
from simulator.sample_session.camera import FrameMaker

if TYPE_CHECKING:
    from pathlib import Path

    from simulator.ground_truth import GroundTruth
    from simulator.sample_session import GeneratedSession, Scenario

CONFIG = SimConfig(
    body=COARSE,  # the world tests' coarse patient, built once per test run
    camera=CameraSimConfig(depth_resolution=(320, 240), color_resolution=(960, 540)),
)
SPEC = SessionSpec(
    frames_per_pose=3,
    seed=4,
    start_dwell_s=0.2,
    end_dwell_s=0.2,
    joint_speed_rad_s=1.0,  # twice the rig's default: a shorter file, faster tests
    joint_acceleration_rad_s2=2.0,
    render_period_s=0.1,
    settle_s=0.2,
)


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return build_scenario(CONFIG, patient=coarse_patient())


@pytest.fixture(scope="module")
def session(scenario: Scenario, tmp_path_factory: pytest.TempPathFactory) -> GeneratedSession:
    out = tmp_path_factory.mktemp("scan") / "S"
    return generate_session(out, CONFIG, SPEC, scenario=scenario, render_in_child=False)


@pytest.fixture(scope="module")
def truth(session: GeneratedSession) -> GroundTruth:
    return load_ground_truth(session.directory)


def test_the_file_validates_without_warnings(session: GeneratedSession) -> None:
    assert validate_session(session.session_path) == []


def test_every_recorder_stream_is_present(session: GeneratedSession) -> None:
    with SessionReader(session.session_path) as reader:
        counts = {t: reader.message_count(t) for t in reader.topics()}
        assert reader.session.kind == "scan"
        assert reader.rig is not None
        assert {d.role for d in reader.rig.devices} >= {"robot", "camera", "ft_sensor", "servo"}
        assert reader.rig_toml is not None
        assert "[calibration]" in reader.rig_toml
    expected = [s for s in Topics.all() if s is not Topics.AUDIO]  # nothing touches the skin
    missing = [s.topic for s in expected if counts.get(s.topic, 0) == 0]
    assert missing == []


def test_periodic_topics_run_at_their_nominal_rate(session: GeneratedSession) -> None:
    summary = summarize(session.session_path)
    checked = 0
    for topic in summary.topics:
        if topic.nominal_hz is None or topic.nominal_hz == 30.0:
            continue
        # Device crystals are within 50 ppm of nominal and the recorder drops nothing: the mean
        # rate over ~14 s must be within 0.1 % (2 % is the recorder's acceptance bound).
        assert topic.rate_hz == pytest.approx(topic.nominal_hz, rel=1e-3), topic.topic
        assert topic.gaps == 0, topic.topic
        checked += 1
    assert checked == 9


def test_frames_are_30_fps_inside_each_capture(session: GeneratedSession) -> None:
    with SessionReader(session.session_path) as reader:
        for group in reader.iter_scan_pose_frames():
            stamps = np.array([f.stamp_ns for f in group.depth])
            # The camera's crystal is within 50 ppm of 30 fps.
            np.testing.assert_allclose(np.diff(stamps), 1e9 / 30.0, rtol=1e-4)
            numbers = [f.frame_number for f in group.depth]
            assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))
            assert [f.frame_number for f in group.color] == numbers


def test_frame_counters_advance_at_30_fps_between_captures(session: GeneratedSession) -> None:
    with SessionReader(session.session_path) as reader:
        frames = list(reader.depth_frames())
    numbers = np.array([f.frame_number for f in frames], dtype=np.float64)
    stamps = np.array([f.stamp_ns for f in frames], dtype=np.float64)
    # Unkept frames leave counter gaps equal to the elapsed frame periods (drops show as more).
    np.testing.assert_allclose(np.diff(numbers), np.diff(stamps) * 30.0 / 1e9, atol=1e-3)


def test_every_scan_pose_is_bracketed_and_holds_its_frames(session: GeneratedSession) -> None:
    with SessionReader(session.session_path) as reader:
        poses = reader.scan_poses()
        events = list(reader.events())
        groups = [reader.scan_pose_frames(p) for p in poses]
    assert [p.index for p in poses] == list(range(len(PAPER_OFFSETS_X_M)))
    assert [p.label for p in poses] == [f"x={round(x * 1000)}mm h=300mm" for x in PAPER_OFFSETS_X_M]
    assert all(p.complete and p.commanded_T_base_tool0 is not None for p in poses)
    for g in groups:
        assert len(g.depth) == len(g.color) == SPEC.frames_per_pose
    kinds = [e.kind for e in events]
    assert kinds[:2] == [EventKind.SESSION_START, EventKind.SCAN_START]
    assert kinds[-2:] == [EventKind.SCAN_END, EventKind.SESSION_END]
    ends = [e for e in events if e.kind == EventKind.SCAN_POSE_END]
    assert [e.detail["frames"] for e in ends] == [SPEC.frames_per_pose] * len(poses)
    assert events[1].detail["pose_count"] == len(poses)


def test_robot_is_at_rest_while_frames_are_captured(session: GeneratedSession) -> None:
    with SessionReader(session.session_path) as reader:
        for pose in reader.scan_poses():
            joints = list(reader.joint_states(pose.begin_ns, pose.end_ns + 1))
            q = np.stack([j.position for j in joints])
            qd = np.stack([j.velocity for j in joints])
            commanded = pose.detail["commanded_q"]
            # Encoder noise only (1e-5 rad): 6 sigma.
            np.testing.assert_allclose(q, np.broadcast_to(commanded, q.shape), atol=6e-5)
            assert np.abs(qd).max() < 6e-4


def test_moves_follow_trapezoids_within_the_rig_limits(session: GeneratedSession) -> None:
    with SessionReader(session.session_path) as reader:
        states = list(reader.robot_states())
    rig_speed = SPEC.joint_speed_rad_s
    assert rig_speed is not None
    t = np.array([s.controller_time_s for s in states])
    q = np.stack([s.target_q for s in states])
    qd = np.diff(q, axis=0) / np.diff(t)[:, None]
    lead = np.abs(qd).max(axis=1)
    assert lead.max() <= rig_speed * (1 + 1e-6)
    # Each move peaks where a trapezoid must: at cruise speed, or for a move too short to reach
    # it, at sqrt(acceleration x distance) (a triangle) - never short of that.
    a_max = SPEC.joint_acceleration_rad_s2
    assert a_max is not None
    moving = np.flatnonzero(lead > 1e-6)
    starts = np.r_[moving[0], moving[1:][np.diff(moving) > 1]]
    ends = np.r_[moving[:-1][np.diff(moving) > 1], moving[-1]]
    assert len(starts) >= 6  # home, five poses, home
    for i, j in zip(starts, ends, strict=True):
        distance = float(np.abs(q[j + 1] - q[i]).max())
        if distance < 1e-3:
            continue
        peak = min(rig_speed, math.sqrt(a_max * distance))
        assert lead[i : j + 1].max() > 0.95 * peak
    accel = np.abs(np.diff(qd, axis=0)).max(axis=1) / np.diff(t)[1:]
    # The leading joint's acceleration; a switch between phases can fall inside one 2 ms step.
    assert np.percentile(accel, 99) <= SPEC.joint_acceleration_rad_s2 * (1 + 1e-6)


def test_stamps_and_receive_times_are_ordered(session: GeneratedSession) -> None:
    times: dict[str, list[tuple[int, int]]] = {}
    with SessionReader(session.session_path) as reader:
        for ch, raw in reader.raw_messages():
            times.setdefault(ch.topic, []).append((raw.publish_time, raw.log_time))
    specs = Topics.by_topic()
    for topic, pairs in times.items():
        if specs[topic].latched:
            continue
        stamps, logs = np.array(pairs).T
        assert np.all(np.diff(stamps) >= 0), topic
        assert np.all(np.diff(logs) >= 0), topic
        assert np.all(logs >= stamps), topic


def test_camera_pose_from_the_file_is_off_by_exactly_the_hand_eye_error(
    session: GeneratedSession, truth: GroundTruth
) -> None:
    assert truth.session is not None
    rendered = {p["index"]: np.array(p["T_base_camera"]) for p in truth.session["poses"]}
    flange = {p["index"]: np.array(p["T_base_tool0"]) for p in truth.session["poses"]}
    with SessionReader(session.session_path) as reader:
        T_nominal = reader.calibration.T_tool0_camera
        assert not np.allclose(T_nominal, truth.T_tool0_camera)
        for group in reader.iter_scan_pose_frames():
            for frame in group.depth:
                reported = reader.robot_pose_at(frame.stamp_ns)
                # The arm's kinematic error: the reported flange is a fraction of a millimetre
                # from the true one (tests/simulator/ur/test_kinematic_error.py has its size).
                slip = np.linalg.norm(reported[:3, 3] - flange[group.pose.index][:3, 3])
                assert 1e-5 < slip < 1.2e-3
                T_file = flange[group.pose.index] @ T_nominal
                error = invert(T_file) @ rendered[group.pose.index]
                # On the true flange the configured hand-eye error is exact.
                assert np.linalg.norm(error[:3, 3]) == pytest.approx(2.0e-3, abs=1e-9)
                angle = np.degrees(rotation_angle(error[:3, :3]))
                assert angle == pytest.approx(0.5, abs=1e-6)
                expected = invert(T_nominal) @ truth.T_tool0_camera
                np.testing.assert_allclose(error[:3, 3], expected[:3, 3], atol=1e-9)


def test_depth_lands_on_the_true_surface_through_the_true_chain(
    session: GeneratedSession, truth: GroundTruth
) -> None:
    vertices, triangles = load_true_surface(truth, session.directory)
    field = truth.breathing_field()
    assert truth.T_tool0_camera is not None
    true_p: list[np.ndarray] = []
    nominal_p: list[np.ndarray] = []
    with SessionReader(session.session_path) as reader:
        k = reader.camera_model().depth
        T_nominal = reader.calibration.T_tool0_camera
        for group in reader.iter_scan_pose_frames():
            frame = group.depth[0]
            h, w = frame.depth_mm.shape
            v, u = np.mgrid[h // 2 - 40 : h // 2 + 40 : 4, w // 2 - 40 : w // 2 + 40 : 4]
            z = frame.depth_m[v, u].ravel()
            ok = z > 0
            p_cam = k.deproject(u.ravel()[ok], v.ravel()[ok], z[ok])
            T_tool0 = reader.robot_pose_at(frame.stamp_ns)
            world_t = frame.metadata["world_time_s"]
            for T_cam, out in ((truth.T_tool0_camera, true_p), (T_nominal, nominal_p)):
                p = transform_points(T_tool0 @ T_cam, p_cam)
                # Undo breathing with the field at the observed point (smooth over cm: the
                # error is the field's gradient times the displacement, < 0.25 mm).
                out.append(p - field.displacement(p, world_t))
    d_true = distance_to_surface_m(vertices, triangles, np.concatenate(true_p))
    d_nominal = distance_to_surface_m(vertices, triangles, np.concatenate(nominal_p))
    # Depth noise is ~1 mm (1 sigma) at 0.3 m on skin plus 0.5 mm rounding to whole mm; the
    # median |distance| of such noise is ~0.7 sigma.
    assert np.median(d_true) < 1.0e-3
    assert np.percentile(d_true, 95) < 3.0e-3
    # The nominal chain is off by 2 mm / 0.5 deg (~3 mm at 0.3 m): clearly farther.
    assert np.median(d_nominal) > np.median(d_true) + 0.5e-3


def test_net_ft_reads_the_payload_weight_with_raw_counts(session: GeneratedSession) -> None:
    with SessionReader(session.session_path) as reader:
        raw = list(reader.netft_raw())
        wrench = list(reader.netft_wrenches())
        cpf, _ = reader.rig.netft_scale()  # type: ignore[union-attr, misc]
    assert [r.rdt_sequence for r in raw] == list(range(1, len(raw) + 1))
    assert set(np.diff([r.ft_sequence for r in raw]).tolist()) == {7}  # 7 kHz internal, 1 kHz out
    counts = np.stack([r.counts for r in raw])
    force = np.stack([w.force for w in wrench])
    np.testing.assert_allclose(force, counts[:, :3] / cpf, atol=1e-12)
    # 0.35 kg on the sensor, plus a bias drawn with 0.1 N per axis (3 sigma on the norm).
    assert np.linalg.norm(force, axis=1).mean() == pytest.approx(0.35 * 9.80665, abs=0.5)


def test_ground_truth_records_the_true_mounting_and_the_file(
    session: GeneratedSession, truth: GroundTruth
) -> None:
    assert truth.session is not None
    facts = truth.session
    digest = __import__("hashlib").sha256(session.session_path.read_bytes()).hexdigest()
    assert facts["session_sha256"] == digest
    assert facts["hand_eye_error"]["translation_mm"] == pytest.approx(2.0, abs=1e-9)
    assert facts["hand_eye_error"]["rotation_deg"] == pytest.approx(0.5, abs=1e-9)
    assert len(facts["poses"]) == len(PAPER_OFFSETS_X_M)
    arm = CONFIG.ur.kinematic_error
    for pose in facts["poses"]:
        # The true flange: the joints through the arm's true geometry, not the nominal FK.
        np.testing.assert_allclose(pose["T_base_tool0"], arm.true_tool0(pose["q"]), atol=1e-12)
        assert not np.allclose(pose["T_base_tool0"], fk(pose["q"]), atol=1e-5)


def test_an_existing_session_is_never_replaced(
    session: GeneratedSession, scenario: Scenario
) -> None:
    before = session.session_path.stat().st_mtime_ns
    with pytest.raises(SimulationError, match="never replaces"):
        generate_session(session.directory, CONFIG, SPEC, scenario=scenario)
    assert session.session_path.stat().st_mtime_ns == before


def test_a_failed_generation_leaves_nothing_behind(
    scenario: Scenario, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def fail(*args: object) -> None:
        raise SimulationError("the camera broke mid-session")

    monkeypatch.setattr(FrameMaker, "make", fail)  # fails once the file is half written
    small = replace(SPEC, offsets_x_m=(0.0,), frames_per_pose=1)
    with pytest.raises(SimulationError, match="mid-session"):
        generate_session(tmp_path / "S", CONFIG, small, scenario=scenario, render_in_child=False)
    assert list(tmp_path.iterdir()) == []  # not even the folder it created


def test_the_same_inputs_give_the_same_recording(scenario: Scenario, tmp_path: Path) -> None:
    small = replace(
        SPEC,
        offsets_x_m=(0.0,),
        frames_per_pose=1,
        start_dwell_s=0.1,
        end_dwell_s=0.1,
        joint_speed_rad_s=3.0,
        joint_acceleration_rad_s2=20.0,
    )
    runs = [
        generate_session(tmp_path / n, CONFIG, small, scenario=scenario, render_in_child=False)
        for n in ("a", "b")
    ]
    messages = []
    for run in runs:
        with SessionReader(run.session_path) as reader:
            messages.append(
                [
                    (ch.topic, r.log_time, r.publish_time, bytes(r.data))
                    for ch, r in reader.raw_messages()
                ]
            )
    assert len(messages[0]) > 3_000
    assert messages[0] == messages[1]


def test_frames_during_motion_are_kept_at_30_fps_from_back_to_back_renders(
    scenario: Scenario, tmp_path: Path
) -> None:
    spec = replace(
        SPEC,
        offsets_x_m=(0.0,),
        frames_per_pose=2,
        frames_during_motion=True,
        start_dwell_s=0.1,
        end_dwell_s=0.1,
        joint_speed_rad_s=3.0,
        joint_acceleration_rad_s2=10.0,
        render_period_s=0.2,
        settle_s=0.4,
    )
    run = generate_session(tmp_path / "m", CONFIG, spec, scenario=scenario, render_in_child=False)
    assert validate_session(run.session_path) == []
    with SessionReader(run.session_path) as reader:
        frames = list(reader.depth_frames())
        (pose,) = reader.scan_poses()
        group = reader.scan_pose_frames(pose)
    numbers = [f.frame_number for f in frames]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))  # nothing left out
    assert len(frames) == pytest.approx(run.duration_s * 30.0, abs=3)
    renders = [f.metadata["render_id"] for f in frames]
    # Home, back-to-back renders (every 0.2 s) on the way out and back, the rest pose.
    assert len(set(renders)) == run.renders >= 4
    fresh = [f for f in frames if f.metadata["source"] == "fresh"]
    # One fresh frame per render; the home render's first frames went out before the recording.
    assert len(fresh) == run.renders - 1
    # A fresh frame is the first delivered after its render finished: a render period plus
    # less than one frame period after the pose it shows.
    ages = np.array([f.metadata["render_age_s"] for f in fresh])
    assert np.all((ages >= spec.render_period_s) & (ages < spec.render_period_s + 1 / 30))
    # The capture's frames all come from the one render of the rest pose.
    assert len({f.metadata["render_id"] for f in group.depth}) == 1
    assert len(group.depth) == spec.frames_per_pose
