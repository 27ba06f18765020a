"""Fixtures of the replay tests: a session folder for the session's virtual rig, a ready robot.

The helpers the tests call (make the rig ready, run a replay on a thread) are in
``replay_rig.py``; the robot connections there close again before a test runs, because a replay
opens its own control connection and one control script serves one client.
"""

from __future__ import annotations

import tomllib
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import pytest
from machine_baseline import scaled
from replay_rig import make_ready
from replay_sessions import copy_session, make_session
from virtual_rig import TEST_SIM_TOML

from replay.run import virtual_rig_limits

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path

    from rig.config import RigConfig
    from simulator.rig_process import VirtualRigProcess


STALE_CAP_S = 0.6
"""The stale bound never exceeds this: the F/T and DAQ dropouts the fault tests inject last
0.8 s, and the monitor must trip within them."""


@pytest.fixture(scope="session")
def true_surface(virtual_rig: VirtualRigProcess) -> tuple[np.ndarray, np.ndarray]:
    """The running rig's body mesh (vertices (N, 3) in base, as shifted now; triangles)."""
    from simulator.config import SimConfig
    from simulator.world.patient import build_patient

    config = SimConfig.from_toml(tomllib.loads(TEST_SIM_TOML))
    mesh = build_patient(config.body).placed.body_mesh
    shift = np.asarray(virtual_rig.side.ground_truth()["virtual_rig"]["shift_m"])
    return mesh.vertices + shift, mesh.triangles


@pytest.fixture(scope="session")
def replay_base(
    tmp_path_factory: pytest.TempPathFactory,
    virtual_rig: VirtualRigProcess,
    true_surface: tuple[np.ndarray, np.ndarray],
) -> Path:
    """A session folder whose targets are the rig's four heart sites (not approved)."""
    return make_session(
        tmp_path_factory.mktemp("replay-base") / "S-test",
        virtual_rig.side.ground_truth(),
        true_surface,
    )


@pytest.fixture
def session_folder(replay_base: Path, tmp_path: Path) -> Path:
    """A private copy of the base session (tests approve, edit and replay into it)."""
    return copy_session(replay_base, tmp_path / replay_base.name)


@pytest.fixture
def ready_rig(virtual_rig: VirtualRigProcess, virtual_rig_config: RigConfig) -> Iterator[RigConfig]:
    """The rig config with the virtual rig's stale bound and servo timeout (scaled by the machine
    baseline; the dropouts the tests inject last 800 ms), the rig ready before and after the test.

    Its ``T_tool0_camera`` is the virtual mounting's true one, as after a hand-eye calibration
    (measured to 0.02 mm / 0.02 deg): the sessions' surface is the true body mesh, and a
    preflight looking at it through the nominal mounting (2 mm / 0.5 deg off) would see 3-6 mm
    RMS at the 5 mm limit without the subject moving.
    """
    make_ready(virtual_rig, virtual_rig_config)
    truth = np.asarray(virtual_rig.side.ground_truth()["T_tool0_camera"], dtype=np.float64)
    calibrated = replace(
        virtual_rig_config,
        calibration=replace(virtual_rig_config.calibration, T_tool0_camera=truth),
    )
    limits = virtual_rig_limits(calibrated)
    # The virtual rig's bounds hold on a quiet machine; stretched by how late this machine wakes
    # threads (never so far that an injected dropout could go unnoticed).
    stale = min(scaled(limits.safety.stale_after_s), STALE_CAP_S)
    yield replace(
        limits,
        safety=replace(limits.safety, stale_after_s=stale),
        servo=replace(limits.servo, timeout_s=scaled(limits.servo.timeout_s)),
    )
    make_ready(virtual_rig, virtual_rig_config)
