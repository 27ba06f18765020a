"""Hand-eye calibration from the virtual board, the shared board definition, rig.toml editing."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from formats.calibration_target import DEFAULT_TARGET, CharucoTarget
from formats.camera import CameraIntrinsics
from formats.errors import AuscultError
from formats.geometry import invert, make_transform, rotation_angle, rotvec_to_matrix
from processing.charuco import detect, undistort_pixels
from processing.errors import ProcessingError
from processing.hand_eye import BoardView, calibrate_hand_eye
from processing.rig_calibration import calibration_toml
from rig.config import CAD_CALIBRATION, calibration_from_toml
from simulator.l515.raycast import pixel_rays


def _views(cal) -> list[BoardView]:
    rig = cal.rig
    out = []
    for c in cal.captures:
        d = detect(c.color_bgr, rig.board, rig.session_camera.color)
        if d is not None:
            out.append(
                BoardView(index=c.index, label=c.label, T_base_tool0=c.T_base_tool0, detection=d)
            )
    return out


@pytest.fixture(scope="module")
def board_views(calibration_capture) -> list[BoardView]:
    return _views(calibration_capture)


def test_board_corners_match_opencv_and_the_sheet_geometry() -> None:
    t = DEFAULT_TARGET
    np.testing.assert_allclose(t.cv_board().getChessboardCorners(), t.corner_points())
    img = t.sheet_image()
    w, h = t.sheet_size_m
    assert img.shape == (round(h * t.pixels_per_m), round(w * t.pixels_per_m), 3)
    # The board origin (outer corner of square (0, 0)) sits at the sheet's top-left margin.
    origin_q = t.T_quad_board @ np.array([0.0, 0.0, 0.0, 1.0])
    assert origin_q[:3] == pytest.approx([-w / 2 + t.margin_m, h / 2 - t.margin_m, 0.0])
    assert CharucoTarget.from_dict(t.as_dict()) == t
    with pytest.raises(AuscultError, match=r"unknown key\(s\) \['colour'\]; allowed"):
        CharucoTarget.from_dict({**t.as_dict(), "colour": "red"})


def test_the_rendered_board_is_found_where_it_lies(calibration_capture, board_views) -> None:
    assert len(board_views) == len(calibration_capture.captures)  # found in every view
    assert all(len(v.detection.ids) == DEFAULT_TARGET.corner_count for v in board_views)


def test_calibration_recovers_the_true_mounting(calibration_capture, board_views) -> None:
    rig = calibration_capture.rig
    r = calibrate_hand_eye(board_views, rig.board, rig.session_camera, bootstrap=10)
    D = invert(rig.T_tool0_camera_true) @ r.T_tool0_camera
    # The target: within 0.5 mm / 0.1 deg of the true T_tool0_camera.
    assert np.linalg.norm(D[:3, 3]) < 0.0005
    assert np.degrees(rotation_angle(D[:3, :3])) < 0.1
    N = invert(rig.T_tool0_camera_true) @ rig.T_tool0_camera_nominal
    assert np.linalg.norm(N[:3, 3]) == pytest.approx(0.002)  # what it corrected
    Db = invert(rig.T_base_board) @ r.T_base_board
    assert np.linalg.norm(Db[:3, 3]) < 0.001  # the board's pose comes out too
    assert {m.name for m in r.methods} == {"tsai", "park", "horaud", "andreff", "daniilidis"}
    assert r.rms_px < 0.5  # corners to ~0.1-0.2 px on a clean render
    assert np.all(np.isfinite(r.sigma_translation_mm))
    assert r.bootstrap_samples == 10
    # The reported uncertainty is of the size of the actual error, not orders away.
    assert r.bootstrap_translation_mm < 0.5


def test_with_the_arms_error_the_calibrated_chain_stays_within_it(
    calibration_capture_real_arm,
) -> None:
    # A factory-calibrated UR5e is 0.1-0.6 mm off at the flange (simulator.ur.kinematic_error).
    # The calibration cannot separate that from the mounting: it fits the mounting that best
    # explains the views (measured 0.11 mm / 0.24 deg off the true one), and what matters to a
    # scan is where the chain then puts the camera: within the arm's own error of the truth.
    cal = calibration_capture_real_arm
    rig = cal.rig
    assert not rig.robot.exact
    r = calibrate_hand_eye(_views(cal), rig.board, rig.session_camera, bootstrap=0)
    D = invert(rig.T_tool0_camera_true) @ r.T_tool0_camera
    assert np.linalg.norm(D[:3, 3]) < 0.0005
    assert np.degrees(rotation_angle(D[:3, :3])) < 0.4
    for c in cal.captures:
        E = invert(c.T_base_camera_true) @ c.T_base_tool0 @ r.T_tool0_camera
        assert np.linalg.norm(E[:3, 3]) < 0.001
        assert np.degrees(rotation_angle(E[:3, :3])) < 0.4
    # And the CAD mounting is far worse (2 mm / 0.5 deg), so the calibration still pays.
    N = invert(cal.captures[0].T_base_camera_true) @ (
        cal.captures[0].T_base_tool0 @ rig.T_tool0_camera_nominal
    )
    assert np.linalg.norm(N[:3, 3]) > 0.0015


def test_too_few_views_are_refused_with_advice(calibration_capture, board_views) -> None:
    rig = calibration_capture.rig
    with pytest.raises(ProcessingError, match="usable in only 4 views"):
        calibrate_hand_eye(board_views[:4], rig.board, rig.session_camera, bootstrap=0)


def test_a_blank_image_has_no_board() -> None:
    intr = CameraIntrinsics(width=320, height=240, fx=300.0, fy=300.0, ppx=159.5, ppy=119.5)
    assert detect([np.full((240, 320, 3), 200, np.uint8)], DEFAULT_TARGET, intr) is None


def test_undistortion_matches_the_ray_the_camera_renders() -> None:
    intr = CameraIntrinsics(
        width=64,
        height=48,
        fx=60.0,
        fy=61.0,
        ppx=31.2,
        ppy=23.9,
        model="inverse_brown_conrady",
        coeffs=(0.12, -0.25, 0.0004, -0.0003, 0.1),
    )
    rays = pixel_rays(intr).astype(np.float64)
    v, u = np.divmod(np.arange(64 * 48), 64)
    ideal = undistort_pixels(intr, np.stack([u, v], axis=1))
    expected = np.stack([rays[:, 0] * intr.fx + intr.ppx, rays[:, 1] * intr.fy + intr.ppy], 1)
    np.testing.assert_allclose(ideal, expected, atol=1e-3)  # float32 rays: 1e-3 px
    assert np.abs(ideal - np.stack([u, v], axis=1)).max() > 0.5  # the distortion is real


def test_rig_toml_gets_the_new_camera_pose_and_keeps_everything_else() -> None:
    original = (
        '# my rig\nname = "r"\n\n[calibration]\n# comment kept\n'
        "T_tool0_camera = [\n  0.0, 0.06, 0.04,\n  0.0, 0.0, 1.57,\n]\n"
        'T_tool0_stethoscope = [0.0, 0.0, 0.18, 0.0, 0.0, 0.0]\nsource = "cad"  # was CAD\n\n'
        "[safety]\nforce_ceiling_n = 20.0\n"
    )
    T = make_transform(rotvec_to_matrix([0.001, -0.002, 1.58]), [0.0018, 0.0596, 0.0406])
    text = calibration_toml(
        original, T_tool0_camera=T, calibrated_on="2026-01-02", notes="n", fallback=CAD_CALIBRATION
    )
    doc = tomllib.loads(text)
    cal = calibration_from_toml(doc["calibration"])
    np.testing.assert_allclose(cal.T_tool0_camera, T, atol=1e-12)
    assert (cal.source, cal.calibrated_on, cal.notes) == ("hand-eye", "2026-01-02", "n")
    assert doc["name"] == "r"
    assert doc["safety"] == {"force_ceiling_n": 20.0}
    assert "# comment kept" in text
    assert "# my rig" in text
    # A file without the table gets one, with the stethoscope from the session's calibration.
    fresh = tomllib.loads(
        calibration_toml(
            'name = "r"\n', T_tool0_camera=T, calibrated_on="", notes="", fallback=CAD_CALIBRATION
        )
    )
    np.testing.assert_allclose(
        calibration_from_toml(fresh["calibration"]).T_tool0_stethoscope,
        CAD_CALIBRATION.T_tool0_stethoscope,
        atol=1e-12,
    )
