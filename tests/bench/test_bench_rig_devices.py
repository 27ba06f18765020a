"""The end-effector and camera sections of ``auscult bench rig`` (rows; refusals without a rig)."""

from __future__ import annotations

import math

import pytest

from bench.rig import all_sections
from bench.rig_devices import (
    camera_rows,
    endeffector_rows,
    measure_camera,
    measure_endeffector,
    measure_world,
    world_rows,
)
from bench.rig_sections import RigTarget
from formats.errors import AuscultError


def test_sections_are_rtde_then_the_devices() -> None:
    assert [s.name for s in all_sections()] == ["rtde", "world", "endeffector", "camera"]


def test_endeffector_rows_judge_the_targets_and_name_the_simulator_process() -> None:
    rows = {
        r.name: r
        for r in endeffector_rows(
            {
                "netft_records_per_s": 999.0,
                "netft_loss_fraction": 0.002,
                "netft_interarrival_p99_s": 0.0015,
                "servo_round_trip_median_s": 0.0031,
                "servo_round_trip_p99_s": 0.0042,
                "simulator_cpu_share": 0.4,
            }
        )
    }
    assert rows["F/T records/s"].ok is True
    assert rows["F/T loss"].ok is False  # 0.2 % >= 0.1 %
    assert rows["servo read round trip"].ok is True
    assert "virtual rig main process CPU" in rows
    assert "end-effector simulator CPU" not in rows


def test_camera_rows() -> None:
    rows = {
        r.name: r
        for r in camera_rows(
            {
                "camera_fps": 28.0,
                "camera_frame_gaps": 4.0,
                "camera_cpu_share": 0.9,
                "simulator_total_cpu_share": math.nan,
            }
        )
    }
    fps = rows["camera frames/s (1024x768 depth + 1280x720 colour)"]
    assert (fps.value, fps.ok) == ("28.0", False)
    assert rows["camera processes CPU (frame server + renderer)"].value.startswith("90 %")
    assert "virtual rig CPU, all processes" not in rows  # unknown: not printed


@pytest.mark.parametrize("measure", [measure_camera, measure_endeffector, measure_world])
def test_device_sections_need_a_virtual_rig(measure: object) -> None:
    with pytest.raises(AuscultError, match="--ready-file"):
        measure(RigTarget(ur_host="192.168.1.10"), 1.0)  # type: ignore[operator]


def test_world_rows() -> None:
    rows = {
        r.name: r
        for r in world_rows(
            {
                "world_ticks_per_s": 499.8,
                "world_missed_fraction": 0.0004,
                "world_period_p99_s": 0.0024,
                "world_tick_cost_p99_s": 0.00031,
            }
        )
    }
    assert rows["world tick rate"].ok is True
    assert rows["world cycles skipped (woke late)"].value == "0.04 %"
    assert rows["world tick body p99"].value == "0.310 ms"
