"""Virtual-rig scans shared by the registration, hand-eye and evaluation tests.

Rendered once per test session at reduced resolution (640x480 depth, 960x540 colour: the
geometry and noise model are the same, a render costs a third) on a generated male torso, so
the tests need no external data. The camera sits 2 mm / 0.5 deg off its CAD pose (the virtual
rig's default mounting error), so "nominal" and "true" hand-eye differ as on a real rig.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, NamedTuple

import pytest

from bench import virtual_scans as vs

if TYPE_CHECKING:
    from processing.views import ScanView

DEPTH = (640, 480)
COLOR = (960, 540)


class Scan(NamedTuple):
    rig: vs.VirtualRig
    captures: list[vs.Capture]
    views: list[ScanView]


@pytest.fixture(scope="session")
def body() -> object:
    return vs.load_body("generated-male", 0)


@pytest.fixture(scope="session")
def still_scan(body: object) -> Scan:
    """No breathing: every view shows the same surface; marked as at rest."""
    rig = vs.make_rig(
        body=body,
        placement_seed=1,
        camera_seed=1,
        noise_seed=1,
        error_seed=1,
        breathing=False,
        depth_resolution=DEPTH,
        color_resolution=COLOR,
    )
    caps = vs.scan_captures(rig, height_m=0.30, frames_per_pose=4)
    views = [replace(v, rest_phase_known=True) for v in vs.views_of(caps, rig.session_camera)]
    return Scan(rig, caps, views)


@pytest.fixture(scope="session")
def breathing_scan(body: object) -> Scan:
    """Breathing on, 6 frames (0.2 s) per pose: views at different breathing phases."""
    rig = vs.make_rig(
        body=body,
        placement_seed=2,
        camera_seed=2,
        noise_seed=2,
        error_seed=2,
        breathing=True,
        depth_resolution=DEPTH,
        color_resolution=COLOR,
    )
    caps = vs.scan_captures(rig, height_m=0.30, frames_per_pose=6, t0_s=1.7)
    return Scan(rig, caps, vs.views_of(caps, rig.session_camera))


class Calibration(NamedTuple):
    rig: vs.VirtualRig
    captures: list[vs.Capture]


def _calibration(robot_error_seed: int | None) -> Calibration:
    rig = vs.make_calibration_rig(
        camera_seed=2,
        noise_seed=2,
        error_seed=2,
        robot_error_seed=robot_error_seed,
        depth_resolution=(320, 240),
        color_resolution=COLOR,
    )
    return Calibration(rig, vs.calibration_captures(rig, count=10, frames_per_pose=2, seed=2))


@pytest.fixture(scope="session")
def calibration_capture() -> Calibration:
    """The board on the bed seen from 10 poses, 2 frames each (colour 960x540), perfect arm.

    The routine's own accuracy: with a perfect arm only the camera's noise limits it.
    """
    return _calibration(None)


@pytest.fixture(scope="session")
def calibration_capture_real_arm() -> Calibration:
    """The same routine with the arm's kinematic error, as on a real rig."""
    return _calibration(2)
