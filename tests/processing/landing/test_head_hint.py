"""The head hint comes from the scan's sweep, so sessions of either image roll label alike."""

from __future__ import annotations

from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.testing import assert_allclose

from formats.geometry import make_transform
from processing.landmarks.detect import view_axes
from rig.scan_poses import DEFAULT_CHEST_TOP_BASE_M, scan_poses

if TYPE_CHECKING:
    from processing.landmarks.model import LandmarkView

T_TOOL0_CAMERA = make_transform(np.eye(3), [0.0, 0.07, 0.05])
HEAD = np.array([0.0, 1.0, 0.0])  # the default layout: the body's +y along base +y
ROLL_OLD = make_transform(
    np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]), [0.0, 0.0, 0.0]
)
"""Turns today's camera (image x to the head) into the old one (image up to the head)."""


class _View:
    def __init__(self, T_base_color: np.ndarray) -> None:
        self.T_base_color = T_base_color


def _views(roll: np.ndarray) -> list[LandmarkView]:
    chest = make_transform(np.eye(3), DEFAULT_CHEST_TOP_BASE_M)
    poses = scan_poses(chest, T_TOOL0_CAMERA, height_m=0.3)
    return [cast("LandmarkView", _View(p.T_base_camera @ roll)) for p in poses]


def test_the_sweep_gives_the_head_whichever_way_the_images_are_rolled() -> None:
    for roll in (np.eye(4), ROLL_OLD):
        views = _views(roll)
        # The old roll really had image up (-y) to the head; today's has image x.
        axis = -views[2].T_base_color[:3, 1] if roll is ROLL_OLD else views[2].T_base_color[:3, 0]
        assert axis @ HEAD > 0.99
        outward, head = view_axes(views)
        assert head is not None
        assert_allclose(head, HEAD, atol=1e-9)
        assert outward @ np.array([0.0, 0.0, 1.0]) > 0.99
    # A scan swept the other way round would put the head at the feet: the hint follows it.
    _, reverse = view_axes(_views(np.eye(4))[::-1])
    assert reverse is not None
    assert_allclose(reverse, -HEAD, atol=1e-9)


def test_views_that_did_not_sweep_give_no_hint() -> None:
    middle = _views(np.eye(4))[2]
    outward, head = view_axes([middle, middle])
    assert head is None
    assert outward @ np.array([0.0, 0.0, 1.0]) > 0.99
