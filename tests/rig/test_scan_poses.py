import itertools
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from formats import geometry as g
from formats.geometry import make_transform
from rig import kinematics as k
from rig import scan_poses as sp
from rig.errors import KinematicsError

pytestmark = pytest.mark.offline  # no device server, no real-time loop: runs beside others


def default_T_base_chest() -> np.ndarray:
    """``T_base_chest`` of the default layout (supine, head towards the base).

    The chest top is at :data:`DEFAULT_CHEST_TOP_BASE_M` and the body axes equal the base axes.
    """
    return make_transform(np.eye(3), sp.DEFAULT_CHEST_TOP_BASE_M)


# A plausible hand-eye transform: the L515 7 cm beside the flange axis, 4 cm out, looking along
# tool0's z (the stethoscope's approach direction).
T_TOOL0_CAMERA = g.make_transform(g.rotvec_to_matrix([0.0, 0.0, 0.3]), [0.0, -0.07, 0.04])

# Positions are built from exact transforms; 1e-9 m is float rounding over a metre.
TOL = 1e-9


def test_five_positions_across_the_body_at_the_height_above_the_chest_top() -> None:
    T_chest = default_T_base_chest()
    for height in sp.PAPER_HEIGHTS_M:
        poses = sp.scan_poses(T_chest, T_TOOL0_CAMERA, height_m=height)
        assert [p.name for p in poses] == [
            f"x-200_h{round(height * 1000)}",
            f"x-100_h{round(height * 1000)}",
            f"x0_h{round(height * 1000)}",
            f"x+100_h{round(height * 1000)}",
            f"x+200_h{round(height * 1000)}",
        ]
        for pose, offset in zip(poses, (-0.2, -0.1, 0.0, 0.1, 0.2), strict=True):
            # Default layout: body axes = base axes, so the camera sits at chest + (x, 0, h).
            expected = np.array(sp.DEFAULT_CHEST_TOP_BASE_M) + np.array([offset, 0.0, height])
            assert_allclose(pose.T_base_camera[:3, 3], expected, atol=TOL)


def test_camera_looks_halfway_in_with_its_long_side_along_the_body() -> None:
    T_chest = default_T_base_chest()
    chest_top = T_chest[:3, 3]
    for pose in sp.scan_poses(T_chest, T_TOOL0_CAMERA, height_m=0.3):
        z = pose.T_base_camera[:3, 2]
        # Aimed halfway between the chest top and the point below the camera.
        offset = pose.T_base_camera[0, 3] - chest_top[0]
        to_target = chest_top + np.array([0.5 * offset, 0.0, 0.0]) - pose.T_base_camera[:3, 3]
        assert_allclose(z, to_target / np.linalg.norm(to_target), atol=TOL)
        # Image x (the long side) points to the head, and image down (+y) to the patient's left.
        assert pose.T_base_camera[:3, 0] @ np.array([0.0, 1.0, 0.0]) > 0.99
        assert pose.T_base_camera[:3, 1] @ np.array([1.0, 0.0, 0.0]) > 0.8
    outer = sp.scan_poses(T_chest, T_TOOL0_CAMERA, height_m=0.3)[0]
    tilt = math.degrees(math.acos(-outer.T_base_camera[2, 2]))
    assert tilt == pytest.approx(math.degrees(math.atan2(0.1, 0.3)), abs=1e-6)
    centre = sp.scan_poses(T_chest, T_TOOL0_CAMERA, height_m=0.3, aim=sp.Aim.CENTRE)[0]
    tilt = math.degrees(math.acos(-centre.T_base_camera[2, 2]))
    assert tilt == pytest.approx(math.degrees(math.atan2(0.2, 0.3)), abs=1e-6)


def test_down_aim_keeps_every_view_parallel() -> None:
    T_chest = default_T_base_chest()
    for pose in sp.scan_poses(T_chest, T_TOOL0_CAMERA, aim=sp.Aim.DOWN):
        assert_allclose(pose.T_base_camera[:3, 2], [0.0, 0.0, -1.0], atol=TOL)


def test_joint_solutions_reproduce_the_camera_pose_through_the_chain() -> None:
    for pose in sp.scan_poses(default_T_base_chest(), T_TOOL0_CAMERA, height_m=0.25):
        assert_allclose(k.fk(pose.q), pose.T_base_tool0, atol=TOL)
        # The paper's chain: T_base_camera = T_base_tool0 @ T_tool0_camera.
        assert_allclose(pose.T_base_tool0 @ T_TOOL0_CAMERA, pose.T_base_camera, atol=1e-9)


def test_consecutive_poses_stay_on_one_branch_with_short_moves() -> None:
    poses = sp.scan_poses(default_T_base_chest(), T_TOOL0_CAMERA)
    branches = {k.branch_of(p.q) for p in poses}
    assert len(branches) == 1
    for a, b in itertools.pairwise(poses):
        # 100 mm steps with up to ~34 deg of tilt change: well under a radian per joint.
        assert np.abs(b.q - a.q).max() < 1.0


def test_body_placement_is_followed_when_the_body_is_rotated() -> None:
    yaw = math.radians(10.0)
    R = g.rotvec_to_matrix([0.0, 0.0, yaw])
    T_chest = g.make_transform(R, [0.03, -0.5, 0.08])
    poses = sp.scan_poses(T_chest, T_TOOL0_CAMERA)
    step = poses[1].T_base_camera[:3, 3] - poses[0].T_base_camera[:3, 3]
    assert_allclose(step, 0.1 * R[:, 0], atol=TOL)  # steps run along the body's x axis


def test_default_layout_survives_random_placements_at_every_height() -> None:
    # The paper moved the mannequin in 12 random placements; ours perturb the chest top by up to
    # 5 cm and 10 deg of yaw. Every pose must stay reachable and clear of singularities.
    rng = np.random.default_rng(12)
    for _ in range(12):
        offset = rng.uniform(-0.05, 0.05, 3)
        R = g.rotvec_to_matrix([0.0, 0.0, math.radians(rng.uniform(-10, 10))])
        T_chest = g.make_transform(R, np.array(sp.DEFAULT_CHEST_TOP_BASE_M) + offset)
        for height in sp.PAPER_HEIGHTS_M:
            poses = sp.scan_poses(T_chest, T_TOOL0_CAMERA, height_m=height)
            for p in poses:
                assert not k.singularity_distances(p.q).violations(k.SingularityMargins())
        home = sp.home_pose(T_chest, T_TOOL0_CAMERA)
        assert home.T_base_camera[2, 3] == pytest.approx(T_chest[2, 3] + sp.HOME_HEIGHT_M)


def test_home_pose_looks_down_and_shares_the_scan_branch() -> None:
    T_chest = default_T_base_chest()
    home = sp.home_pose(T_chest, T_TOOL0_CAMERA)
    assert home.name == "home"
    assert_allclose(home.T_base_camera[:3, 2], [0.0, 0.0, -1.0], atol=TOL)
    scans = sp.scan_poses(T_chest, T_TOOL0_CAMERA, q_ref=home.q)
    assert k.branch_of(home.q) == k.branch_of(scans[0].q)


def test_unreachable_layout_names_the_pose() -> None:
    far = g.make_transform(np.eye(3), [0.0, -1.2, 0.1])
    with pytest.raises(KinematicsError, match="x-200_h300"):
        sp.scan_poses(far, T_TOOL0_CAMERA)
    with pytest.raises(KinematicsError, match="above the chest"):
        sp.camera_pose(default_T_base_chest(), offset_x_m=0.0, height_m=0.0)
