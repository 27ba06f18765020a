"""A session's true camera poses reach the evaluation: the arm's error is not the pipeline's."""

from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import pytest
from numpy.testing import assert_allclose

from formats.geometry import make_transform
from simulator.ground_truth import load_ground_truth
from simulator.ground_truth.evaluation_truth import registration_truth, true_camera_poses
from simulator.ground_truth.model import GroundTruthError

if TYPE_CHECKING:
    from processing.views import ScanView

SAMPLE = Path(__file__).resolve().parents[2] / "sample_sessions" / "scan-generated-male-s0"


class _View:
    """What the evaluation reads of a view to find its true camera."""

    def __init__(self, index: int, T_base_tool0: np.ndarray) -> None:
        self.index = index
        self.T_base_tool0 = T_base_tool0


def test_each_view_is_judged_against_where_its_camera_truly_was() -> None:
    gt = load_ground_truth(SAMPLE)
    facts = cast("dict[str, Any]", copy.deepcopy(gt.session))
    # An arm 0.4 mm off at the flange: the generator records the true camera, not the chain.
    pose = facts["poses"][2]
    off = make_transform(np.eye(3), [0.0004, 0.0, 0.0])
    pose["T_base_camera"] = (off @ np.asarray(pose["T_base_camera"])).tolist()
    truth = registration_truth(replace(gt, session=facts), SAMPLE)
    assert set(truth.camera_poses) == {p["index"] for p in facts["poses"]}
    view = cast("ScanView", _View(pose["index"], np.asarray(pose["T_base_tool0"])))
    assert_allclose(truth.camera_pose(view), pose["T_base_camera"], atol=1e-12)
    assert gt.T_tool0_camera is not None
    chain = np.asarray(pose["T_base_tool0"]) @ gt.T_tool0_camera
    assert np.linalg.norm(truth.camera_pose(view)[:3, 3] - chain[:3, 3]) == pytest.approx(
        0.0004, abs=1e-6
    )
    # A view the truth has no pose of falls back on the chain with the true hand-eye.
    stranger = cast("ScanView", _View(99, np.eye(4)))
    assert_allclose(truth.camera_pose(stranger), gt.T_tool0_camera, atol=1e-12)


def test_malformed_session_poses_say_to_regenerate() -> None:
    gt = load_ground_truth(SAMPLE)
    facts = cast("dict[str, Any]", copy.deepcopy(gt.session))
    del facts["poses"][0]["T_base_camera"]
    with pytest.raises(GroundTruthError, match="regenerate the session"):
        true_camera_poses(replace(gt, session=facts))
