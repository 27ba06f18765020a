"""Loading scan sessions and the registration stage's files (written all-or-nothing)."""

from __future__ import annotations

import json

import numpy as np
import open3d as o3d
import pytest
from session_builder import write_session

from bench import virtual_scans as vs
from formats.metadata import SessionKind
from processing.errors import ProcessingError
from processing.registration.record import read_registration
from processing.registration.stage import processed_dir, register_session
from processing.session_views import file_sha256, load_scan_session
from processing.staged_files import StagedFiles


@pytest.fixture(scope="module")
def session_dir(tmp_path_factory, breathing_scan):
    d = tmp_path_factory.mktemp("scan")
    write_session(d, breathing_scan.rig, breathing_scan.captures)
    return d


def test_loaded_views_are_the_fused_frames_at_the_recorded_poses(session_dir, breathing_scan):
    s = load_scan_session(session_dir)
    assert [v.index for v in s.views] == [c.index for c in breathing_scan.captures]
    for view, cap in zip(s.views, breathing_scan.captures, strict=True):
        direct = vs.fuse(cap, breathing_scan.rig.session_camera)
        # Depth PNG is lossless and the TCP pose constant: loading changes nothing.
        np.testing.assert_array_equal(view.depth_m, direct.depth_m)
        np.testing.assert_allclose(view.T_base_tool0, cap.T_base_tool0, atol=1e-12)
        assert view.frames_total == len(cap.depth_mm)
        assert view.sim_time_s == pytest.approx(direct.sim_time_s)
        assert view.color_bgr is not None
        assert not view.rest_phase_known  # 6 frames = 0.2 s, less than a breath
    assert s.sha256 == file_sha256(session_dir / "session.mcap")
    assert not s.warnings


def test_register_session_writes_both_files_and_they_read_back(session_dir):
    result = register_session(session_dir)
    out = processed_dir(session_dir)
    record = read_registration(session_dir)
    assert record.session_sha256 == file_sha256(session_dir / "session.mcap")
    assert record.mode == "multiway"
    for rv, vp in zip(record.views, result.views, strict=True):
        np.testing.assert_allclose(rv.T_base_camera, vp.T_base_camera, atol=1e-12)
    doc = json.loads((out / "registration.json").read_text())
    assert {"views", "edges", "parameters", "calibration", "residuals", "warnings"} <= set(doc)
    assert doc["calibration"]["source"] == "cad"
    assert all({"fitness", "inlier_rmse_mm", "final_rmse_mm"} <= set(e) for e in doc["edges"])
    pcd = o3d.io.read_point_cloud(out / "surface.ply")
    assert pcd.has_normals()
    assert pcd.has_colors()
    assert len(pcd.points) == doc["surface"]["points"] > 10_000
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary files left


def test_a_failing_stage_leaves_the_previous_outputs_untouched(tmp_path, breathing_scan):
    d = tmp_path / "s"
    write_session(d, breathing_scan.rig, breathing_scan.captures[:2])
    register_session(d, "kinematic")
    before = (processed_dir(d) / "registration.json").read_bytes()
    with pytest.raises(ProcessingError, match="unknown registration mode"):
        register_session(d, "magic")
    assert (processed_dir(d) / "registration.json").read_bytes() == before
    assert sorted(p.name for p in processed_dir(d).iterdir()) == [
        "registration.json",
        "surface.ply",
    ]


def test_staged_files_commit_together_or_not_at_all(tmp_path):
    with StagedFiles(tmp_path) as staged:
        staged.write_json("a.json", {"x": 1})
        staged.path("b.ply").write_text("ply")
        assert not (tmp_path / "a.json").exists()
        staged.commit()
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1}

    def fail_half_way() -> None:
        with StagedFiles(tmp_path) as staged:
            staged.write_json("a.json", {"x": 2})
            raise RuntimeError("half-way")

    with pytest.raises(RuntimeError):
        fail_half_way()
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.ply"]


def test_sessions_without_scan_events_or_poses_are_refused(tmp_path, breathing_scan):
    rig, caps = breathing_scan.rig, breathing_scan.captures[:2]
    no_events = write_session(tmp_path / "e", rig, caps, events=False)
    with pytest.raises(ProcessingError, match="no scan events"):
        load_scan_session(no_events)
    with pytest.raises(ProcessingError, match="not a session"):
        load_scan_session(tmp_path / "nowhere")
    calib = write_session(tmp_path / "c", rig, caps, kind=SessionKind.CALIBRATION)
    with pytest.raises(ProcessingError, match="calibration session"):
        load_scan_session(calib)


def test_poses_without_usable_depth_are_dropped_with_a_reason(tmp_path, breathing_scan):
    rig, caps = breathing_scan.rig, breathing_scan.captures
    empty = vs.Capture(
        index=caps[1].index,
        label=caps[1].label,
        T_base_tool0=caps[1].T_base_tool0,
        T_base_camera_true=caps[1].T_base_camera_true,
        depth_mm=[np.zeros_like(d) for d in caps[1].depth_mm],
        color_bgr=caps[1].color_bgr,
        stamps_ns=caps[1].stamps_ns,
        world_times_s=caps[1].world_times_s,
    )
    d = tmp_path / "s"
    write_session(d, rig, [caps[0], empty, caps[2]])
    s = load_scan_session(d)
    assert [v.index for v in s.views] == [caps[0].index, caps[2].index]
    assert any("no valid depth" in w for w in s.warnings)
    only_one = tmp_path / "one"
    write_session(only_one, rig, [caps[0], empty])
    with pytest.raises(ProcessingError, match=r"needs at least\s+two"):
        register_session(only_one)
    assert not processed_dir(only_one).exists() or not any(processed_dir(only_one).iterdir())
