"""``auscult bench registration``'s speed duel: ours and the Open3D recipe at both voxels."""

from __future__ import annotations

import pytest

from bench.registration import BASELINE_VOXELS_M, speed
from processing.evaluation import Truth
from processing.registration.params import RegistrationParams


def test_the_duel_runs_the_recipe_at_both_voxels_and_says_the_load(still_scan) -> None:
    rig = still_scan.rig
    truth = Truth(
        T_tool0_camera=rig.T_tool0_camera_true,
        targets={},
        target_normals={},
        camera_poses={c.index: c.T_base_camera_true for c in still_scan.captures},
    )
    out = speed(still_scan.views, rig.T_tool0_camera_true, truth, 1, RegistrationParams())
    assert [f"baseline_{v * 1000:g}mm" for v in BASELINE_VOXELS_M] == [
        "baseline_3mm",
        "baseline_4mm",
    ]
    for name in ("multiway", "baseline_3mm", "baseline_4mm"):
        assert out[f"{name}_median_s"] > 0.0
        assert out[f"{name}_cpu_median_s"] > 0.0
        # Every method starts from the true chain on a still body: it stays within a millimetre.
        assert out[f"{name}_pose_error"][0] < 1.0
    for name in ("baseline_3mm", "baseline_4mm"):
        assert out[f"{name}_ratio"] == pytest.approx(
            out[f"{name}_median_s"] / out["multiway_median_s"]
        )
    assert len(out["load_average_before"]) == len(out["load_average_after"]) == 3
    assert 0.0 <= out["others_share_of_machine"] <= 1.0
