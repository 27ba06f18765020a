"""The rig config: the example file, round trips, refusals by name, and the virtual rig's endpoints.

The ready file here is written by hand (no simulator runs): the codec and the endpoint mapping
are what is tested; tests/simulator/test_sim_up.py checks them against a running ``sim up``.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from formats.geometry import pose_vector_to_matrix
from rig.config import CAD_CALIBRATION, RigConfig, SafetyLimits
from rig.config_toml import rig_config_to_toml
from rig.errors import ConfigError
from rig.ready_file import ReadyFile, ReadyFileError

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "rig.toml"


def _ready_doc() -> dict[str, Any]:
    host = "127.0.0.42"
    return {
        "schema": "auscult-virtual-rig",
        "schema_version": [1, 0],
        "host": host,
        "pids": {"main": 100, "camera": 101},
        "started_wall_ns": 1,
        "config": None,
        "tick_hz": 500.0,
        "ur": {"host": host, "rtde_port": 30004, "dashboard_port": 29999, "script_port": 30003,
               "controller_version": "5.15.0.108426"},
        "netft": {"host": host, "rdt_port": 49152, "http_port": 49180},
        "servo": {"port": "/dev/pts/7", "baud_rate": 57600, "servo_id": 0},
        "daq": {"host": host, "port": 49160, "channel": 0},
        "stethoscope": {"host": host, "port": 49170, "sample_rate_hz": 44100, "chunk_frames": 1024},
        "camera": {"endpoint": f"tcp://{host}:50515", "serial": "f0515000",
                   "depth_resolution": [1024, 768], "color_resolution": [1280, 720], "fps": 30},
        "side_channel": {"host": host, "port": 49190},
        "calibration": {
            "T_tool0_camera": CAD_CALIBRATION.T_tool0_camera.tolist(),
            "T_tool0_stethoscope": CAD_CALIBRATION.T_tool0_stethoscope.tolist(),
            "T_tool0_netft": None,
            "spring_constant_n_per_m": 900.0,
            "source": "cad",
            "calibrated_on": "",
            "notes": "",
        },
    }  # fmt: skip


def test_the_example_loads_with_the_cad_calibration() -> None:
    config = RigConfig.load(EXAMPLE)
    assert config.name == "aist-rig-1"
    assert config.ur.host == "192.168.1.10"
    assert config.calibration == replace(CAD_CALIBRATION, notes="CAD values")
    assert config.safety == SafetyLimits()
    assert config.daq.spring_rate_n_per_mm == pytest.approx(0.9)


def test_written_toml_reads_back_equal(tmp_path: Path) -> None:
    config = RigConfig.load(EXAMPLE)
    hand_eye = replace(
        config.calibration,
        T_tool0_camera=pose_vector_to_matrix([0.001, 0.061, 0.039, 0.01, -0.02, 1.56]),
        source="hand-eye",
        calibrated_on="2026-12-01",
    )
    config = replace(
        config, calibration=hand_eye, safety=replace(config.safety, force_ceiling_n=18.0)
    )
    text = rig_config_to_toml(config, header="written by a test")
    assert text.startswith("# written by a test")
    again = RigConfig.from_toml(tomllib.loads(text))
    assert again == config
    path = tmp_path / "rig.toml"
    path.write_text(text)
    assert RigConfig.load(path) == config


def test_transforms_may_be_pose_vectors_or_matrices() -> None:
    pose = [0.0, 0.05, 0.03, 0.0, 0.0, math.pi / 2]
    a = RigConfig.from_toml({"ur": {"host": "h"}, "calibration": {
        "T_tool0_camera": pose, "T_tool0_stethoscope": [0, 0, 0.2, 0, 0, 0]}})  # fmt: skip
    b = RigConfig.from_toml({"ur": {"host": "h"}, "calibration": {
        "T_tool0_camera": pose_vector_to_matrix(pose).tolist(),
        "T_tool0_stethoscope": [0, 0, 0.2, 0, 0, 0]}})  # fmt: skip
    np.testing.assert_allclose(a.calibration.T_tool0_camera, b.calibration.T_tool0_camera)
    assert a.calibration.T_tool0_netft is None


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({}, r"needs a \[ur\] table"),
        ({"ur": {"host": "h"}, "robot": {}}, (r"the rig config has unknown key\(s\) \['robot'\]; "
                                              r"allowed: \[.*'ur'")),
        ({"ur": {"host": "h", "speed": 1}}, (r"\[ur\] has unknown key\(s\) \['speed'\]; "
                                             r"allowed: \[.*'linear_speed_m_s'")),
        ({"ur": {"host": "h"}, "camera": {"fps": 7}}, "camera.fps"),
        ({"ur": {"host": "h"}, "calibration": {"T_tool0_camera": [0, 0, 0, 0, 0, 0]}},
         "T_tool0_stethoscope"),
        ({"ur": {"host": "h"}, "calibration": {"T_tool0_camera": [1, 2],
                                                "T_tool0_stethoscope": [0] * 6}}, "pose"),
        ({"ur": {"host": "h"}, "calibration": {
            "T_tool0_camera": [[1, 1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
            "T_tool0_stethoscope": [0] * 6}}, "orthonormal"),
        ({"ur": {"host": "h"}, "calibration": {"T_tool0_camera": [0] * 6,
                                                "T_tool0_stethoscope": [0] * 6,
                                                "source": "guess"}}, "calibration.source"),
        ({"ur": {"host": "h"}, "daq": {"spring_rate_n_per_mm": 1.2}},
         "set the spring constant once"),
        ({"ur": {"host": "h"}, "safety": {"force_ceiling_n": 10.0}}, "max_site_force_n"),
        ({"ur": {"host": "h"},
          "safety": {"workspace_min_m": [0, 0, 0], "workspace_max_m": [1, 0, 1]}},
         "below workspace_max_m"),
        ({"ur": {"host": "h"}, "safety": {"near_body_speed_m_s": 0.5}}, "near_body_speed_m_s"),
        ({"ur": {"host": "h"}, "safety": {"max_linear_speed_m_s": 0.3}}, "driver's cap"),
        ({"ur": {"host": "h"}, "safety": {"ceiling": 1}}, (r"\[safety\] has unknown key\(s\) "
                                                      r"\['ceiling'\]; allowed: \[.*'force_ceil")),
        ({"ur": "h"}, r"\[ur\] must be a table"),
    ],
)  # fmt: skip
def test_bad_configs_are_refused_by_name(doc: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        RigConfig.from_toml(doc)


def test_load_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"examples/rig\.toml"):
        RigConfig.load(tmp_path / "missing.toml")
    bad = tmp_path / "rig.toml"
    bad.write_text('[ur]\nhost = "h"\n[camera]\nfps = 7\n')
    with pytest.raises(ConfigError, match=re.escape(f"{bad}: camera.fps")):
        RigConfig.load(bad)
    bad.write_text("[ur\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        RigConfig.load(bad)


def test_workspace_box() -> None:
    limits = SafetyLimits()
    assert limits.in_workspace([0.0, -0.5, 0.1])
    assert not limits.in_workspace([0.0, -0.5, -0.2])  # below the bed top
    assert not limits.in_workspace([0.0, 0.1, 0.3])  # behind the robot's base


def test_the_virtual_rig_changes_only_the_endpoints(tmp_path: Path) -> None:
    ready_file = tmp_path / "ready.json"
    ReadyFile.from_dict(_ready_doc()).write(ready_file)
    real = RigConfig.load(EXAMPLE)
    virtual = RigConfig.for_virtual_rig(ready_file, template=real)
    assert virtual.ur == replace(real.ur, host="127.0.0.42")
    assert virtual.camera == replace(
        real.camera, backend="virtual", endpoint="tcp://127.0.0.42:50515", serial="f0515000"
    )
    assert virtual.netft == replace(real.netft, host="127.0.0.42", http_port=49180)
    assert virtual.servo == replace(real.servo, port="/dev/pts/7")
    assert virtual.daq == replace(real.daq, backend="virtual", host="127.0.0.42", port=49160)
    assert virtual.stethoscope == replace(
        real.stethoscope, backend="virtual", host="127.0.0.42", port=49170
    )
    assert (virtual.name, virtual.calibration, virtual.safety) == (
        real.name,
        real.calibration,
        real.safety,
    )
    # Without a template: defaults, the ready file's nominal calibration.
    bare = RigConfig.for_virtual_rig(ready_file)
    assert bare.name == "virtual-rig-127.0.0.42"
    assert bare.calibration.T_tool0_netft is None
    np.testing.assert_array_equal(bare.calibration.T_tool0_camera, CAD_CALIBRATION.T_tool0_camera)


def test_a_camera_mode_mismatch_says_what_to_change(tmp_path: Path) -> None:
    doc = _ready_doc()
    doc["camera"]["depth_resolution"] = [640, 480]
    with pytest.raises(ConfigError, match=r"sim.toml \[camera\]"):
        RigConfig.for_virtual_rig(ReadyFile.from_dict(doc), template=RigConfig.load(EXAMPLE))
    assert RigConfig.for_virtual_rig(ReadyFile.from_dict(doc)).camera.depth_resolution == (640, 480)


def test_ready_file_round_trip(tmp_path: Path) -> None:
    ready = ReadyFile.from_dict(_ready_doc())
    path = ready.write(tmp_path / "ready.json")
    assert ReadyFile.load(path) == ready
    assert json.loads(path.read_text()) == _ready_doc()
    assert not list(tmp_path.glob(".*tmp"))  # written through a temporary file, renamed


def _without(doc: dict[str, Any], table: str, key: str) -> dict[str, Any]:
    doc = json.loads(json.dumps(doc))
    del doc[table][key]
    return doc


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: {**d, "schema": "other"}, "not an auscult virtual-rig ready-file document"),
        (lambda d: {**d, "schema_version": [2, 0]}, "newer than this auscult reads"),
        (lambda d: {**d, "schema_version": "1"}, r"\[major, minor\]"),
        (lambda d: _without(d, "ur", "rtde_port"), "ur.rtde_port"),
        (lambda d: {**d, "netft": {**d["netft"], "http_port": 0}}, "netft.http_port"),
        (lambda d: {**d, "camera": {**d["camera"], "fps": "30"}}, "camera.fps"),
        (lambda d: {**d, "camera": {**d["camera"], "depth_resolution": [640]}}, "depth_resolution"),
        (lambda d: {**d, "calibration": {"T_tool0_camera": [[1]]}}, "calibration"),
        (lambda d: {**d, "daq": None}, "daq"),
    ],
)
def test_malformed_ready_files_are_refused(mutate: Any, message: str) -> None:
    with pytest.raises(ReadyFileError, match=message):
        ReadyFile.from_dict(mutate(_ready_doc()))


def test_unreadable_ready_files_say_what_to_do(tmp_path: Path) -> None:
    with pytest.raises(ReadyFileError, match="auscult sim up"):
        ReadyFile.load(tmp_path / "nothing.json")
    truncated = tmp_path / "ready.json"
    truncated.write_text(json.dumps(_ready_doc())[:200])
    with pytest.raises(ReadyFileError, match="cannot read"):
        ReadyFile.load(truncated)
    newer_minor = {**_ready_doc(), "schema_version": [1, 3], "extra": {"added": "later"}}
    assert ReadyFile.from_dict(newer_minor).host == "127.0.0.42"
