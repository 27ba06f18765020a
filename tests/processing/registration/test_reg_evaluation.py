"""Evaluation against ground truth: zero for the truth, and a known error found where it is."""

from __future__ import annotations

import numpy as np
import pytest

from bench import virtual_scans as vs
from formats.geometry import make_transform
from processing.evaluation import Truth, evaluate_registration
from processing.registration.surface import merge_surface


@pytest.fixture(scope="module")
def truth(still_scan) -> Truth:
    rig = still_scan.rig
    gt = vs.ground_truth(rig)
    return Truth(
        T_tool0_camera=rig.T_tool0_camera_true,
        camera_poses={c.index: c.T_base_camera_true for c in still_scan.captures},
        targets={s.name: s.position for s in gt.sites},
        target_normals={s.name: s.normal for s in gt.sites},
        surface_vertices=rig.placed.body_mesh.vertices,
        surface_triangles=rig.placed.body_mesh.triangles,
    )


def _true_poses(views, truth: Truth) -> list[np.ndarray]:
    return [truth.camera_pose(v) for v in views]


def test_the_true_poses_score_zero_pose_error_and_sub_mm_targets(still_scan, truth) -> None:
    poses = _true_poses(still_scan.views, truth)
    surface = merge_surface(still_scan.views, poses)
    ev = evaluate_registration(still_scan.views, poses, truth, surface_points=surface.points)
    assert ev.mean_pose_error[0] == pytest.approx(0.0, abs=1e-9)
    assert {t.name for t in ev.targets} == {"aortic", "pulmonary", "tricuspid", "mitral"}
    assert all(t.views >= 2 for t in ev.targets)
    # Targets snapped onto the reconstructed surface: only its noise remains (~0.2 mm).
    assert ev.mean_target_error_mm < 0.5
    assert ev.cloud_to_surface is not None
    assert ev.cloud_to_surface.mean_mm < 0.5
    assert ev.breathing == "none"


def test_the_kinematic_chain_carries_the_arms_error(still_scan, truth) -> None:
    # The reported flange with the true hand-eye is not the truth: the arm's kinematic error
    # (a factory-calibrated UR5e: ~0.1-0.6 mm at the flange) remains, and the evaluation sees it.
    chain = [v.T_base_tool0 @ truth.T_tool0_camera for v in still_scan.views]
    ev = evaluate_registration(still_scan.views, chain, truth)
    assert 0.05 < ev.mean_pose_error[0] < 1.5
    perfect = Truth(T_tool0_camera=truth.T_tool0_camera, targets={}, target_normals={})
    assert evaluate_registration(still_scan.views, chain, perfect).mean_pose_error[0] < 1e-9


def test_a_sideways_shift_shows_as_tangential_target_error(still_scan, truth) -> None:
    shift = make_transform(np.eye(3), [0.003, 0.0, 0.0])  # every camera 3 mm along base x
    poses = [shift @ T for T in _true_poses(still_scan.views, truth)]
    surface = merge_surface(still_scan.views, poses)
    ev = evaluate_registration(still_scan.views, poses, truth, surface_points=surface.points)
    assert ev.mean_pose_error[0] == pytest.approx(3.0, abs=1e-6)
    for t in ev.targets:
        # The reconstruction moved 3 mm along x: a distance-to-surface measure would see only
        # the normal part of it; the target error sees all of it (within the ~0.3 mm of noise).
        assert t.error_mm == pytest.approx(3.0, abs=0.4)
        n = truth.target_normals[t.name]
        expected_tangential = 3.0 * np.sqrt(1.0 - n[0] ** 2)
        assert t.tangential_mm == pytest.approx(expected_tangential, abs=0.4)
    doc = ev.as_dict()
    assert doc["target_error_mean_mm"] == pytest.approx(ev.mean_target_error_mm)
