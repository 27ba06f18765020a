"""``auscult bench rig`` end to end against a simulator it starts itself."""

from __future__ import annotations

import sys

import pytest

from auscult.cli import main
from bench.rig_sections import SECTIONS, Row, rtde_rows


def run(
    args: list[str], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``auscult ARGS``."""
    monkeypatch.setattr(sys, "argv", ["auscult", *args])
    monkeypatch.setenv("COLUMNS", "200")
    code = 0
    try:
        main()
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.slow
def test_bench_rig_measures_rtde_against_a_simulator(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    code, out, err = run(["bench", "rig", "--runs", "1", "--duration", "1"], capsys, monkeypatch)
    assert code == 0, err
    assert "simulated UR controller on 127.0.0." in out
    for figure in ("RTDE receive updates/s", "RTDE inter-arrival p99", "command round trip"):
        assert figure in out
    assert "UR simulator CPU" in out


def test_unknown_section_is_one_error_line(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    code, _, err = run(["bench", "rig", "--section", "nope"], capsys, monkeypatch)
    assert code == 1
    assert "known sections: rtde" in err
    assert "Traceback" not in err


def test_rtde_rows_judge_the_targets() -> None:
    figures = {
        "updates_per_s": 499.0,
        "interarrival_median_s": 0.002,
        "interarrival_p99_s": 0.0035,
        "interarrival_max_s": 0.01,
        "missed_packages": 3.0,
        "round_trip_median_s": 0.004,
        "round_trip_p99_s": 0.008,
        "simulator_cpu_share": float("nan"),  # an external rig: no simulator to watch
    }
    rows = {r.name: r for r in rtde_rows(figures)}
    assert rows["RTDE receive updates/s"] == Row(
        name="RTDE receive updates/s", value="499.0", target=">= 495", ok=True
    )
    assert rows["RTDE inter-arrival p99"].ok is False  # 3.5 ms > 3 ms
    assert "UR simulator CPU" not in rows
    assert next(s.name for s in SECTIONS) == "rtde"
