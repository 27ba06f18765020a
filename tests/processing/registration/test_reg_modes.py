"""Registration modes on virtual-rig scans with known camera poses."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest

from formats.geometry import invert, make_transform, rotation_angle
from processing.errors import ProcessingError
from processing.registration.register import register_views


def _errors(result, scan, X_true) -> np.ndarray:
    out = []
    for vp, view in zip(result.views, scan.views, strict=True):
        D = invert(view.T_base_tool0 @ X_true) @ vp.T_base_camera
        out.append((np.linalg.norm(D[:3, 3]) * 1000.0, np.degrees(rotation_angle(D[:3, :3]))))
    return np.array(out)


def test_kinematic_mode_is_the_chain_and_measures_the_edges(still_scan) -> None:
    X = still_scan.rig.T_tool0_camera_true
    r = register_views(still_scan.views, X, mode="kinematic")
    # Exactly the chain; arccos of a trace rounded to 1e-16 resolves angles to ~1e-6 deg only.
    assert np.allclose(_errors(r, still_scan, X), 0.0, atol=1e-5)
    assert len(r.edges) >= 4  # neighbours overlap; every view is in some edge
    # With the true hand-eye and no breathing the views agree to what the sampling leaves: the
    # fused noise (~0.15 mm per block) plus nearest-neighbour matching between 3 mm samples of
    # a curved surface (a few tenths of a mm) -- far below a hand-eye error's several mm.
    assert max(e.final_rmse_mm for e in r.edges) < 0.8


def test_multiway_with_the_true_hand_eye_stays_on_the_truth(still_scan) -> None:
    r = register_views(still_scan.views, still_scan.rig.T_tool0_camera_true)
    e = _errors(r, still_scan, still_scan.rig.T_tool0_camera_true)
    # Target at 300 mm: <= 1 mm / 0.2 deg per view; consistent views move it far less.
    assert e[:, 0].max() < 0.3
    assert e[:, 1].max() < 0.05
    assert not r.hand_eye_suspect
    assert all(not edge.pruned for edge in r.edges)


def test_multiway_sees_a_wrong_hand_eye_and_says_how_to_redo_it(still_scan) -> None:
    nominal = still_scan.rig.T_tool0_camera_nominal  # 2 mm / 0.5 deg off the truth
    kin = register_views(still_scan.views, nominal, mode="kinematic")
    r = register_views(still_scan.views, nominal)
    # The shared part of the error is invisible, but the views' mutual disagreement (up to
    # several mm under the chain) is registered away down to the noise.
    assert max(e.final_rmse_mm for e in kin.edges) > 1.0
    assert max(e.final_rmse_mm for e in r.edges) < 0.6
    assert r.hand_eye_suspect
    assert any("auscult calibrate hand-eye" in w for w in r.warnings)


def test_breathing_phases_cannot_drag_the_views_off_the_robot(breathing_scan, caplog) -> None:
    X = breathing_scan.rig.T_tool0_camera_true
    assert not any(v.rest_phase_known for v in breathing_scan.views)
    kin = register_views(breathing_scan.views, X, mode="kinematic")
    with caplog.at_level(logging.INFO, logger="processing.registration.register"):
        r = register_views(breathing_scan.views, X)
    e = _errors(r, breathing_scan, X)
    # The views show the chest up to a few mm apart (breathing), yet ICP barely moves them: the
    # target is <= 1 mm / 0.2 deg per view with the true hand-eye.
    assert max(edge.final_rmse_mm for edge in kin.edges) > 0.8
    assert e[:, 0].max() < 1.0
    assert e[:, 1].max() < 0.2
    assert not r.hand_eye_suspect
    assert any("less than a breath" in w for w in r.warnings)


def test_global_mode_registers_without_pose_feedback(still_scan) -> None:
    X = still_scan.rig.T_tool0_camera_true
    r = register_views(still_scan.views, X, mode="global")
    e = _errors(r, still_scan, X)
    middle = len(still_scan.views) // 2
    assert e[middle, 0] < 1e-6  # the middle view is the gauge, at its kinematic pose
    assert len(r.views) == len(still_scan.views)
    # Without the robot the chest's few features leave the views centimetres at worst; the
    # point of the test is that it runs end to end and reports per-edge figures.
    assert np.all(np.isfinite(e))
    assert all(edge.method == "fgr+icp" for edge in r.edges)


def test_too_few_views_and_an_unknown_mode_are_refused(still_scan) -> None:
    X = still_scan.rig.T_tool0_camera_true
    with pytest.raises(ProcessingError, match="at least two views"):
        register_views(still_scan.views[:1], X)
    with pytest.raises(ProcessingError, match="unknown registration mode"):
        register_views(still_scan.views, X, mode="magic")


def test_a_view_that_overlaps_nothing_is_reported(still_scan) -> None:
    X = still_scan.rig.T_tool0_camera_true
    away = make_transform(np.eye(3), [1.0, 0.0, 0.0]) @ still_scan.views[0].T_base_tool0
    views = [replace(still_scan.views[0], T_base_tool0=away), *still_scan.views[1:]]
    r = register_views(views, X)
    assert any("overlaps no other view" in w for w in r.warnings)
    assert all(0 not in (e.source, e.target) for e in r.edges)
    both_away = [
        replace(v, T_base_tool0=make_transform(np.eye(3), [k, 0, 0]) @ v.T_base_tool0)
        for k, v in enumerate(still_scan.views[:2])
    ]
    with pytest.raises(ProcessingError, match="no two of the 2 views overlap"):
        register_views(both_away, X)
