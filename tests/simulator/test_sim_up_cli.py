"""``auscult sim up`` and ``--rig`` at the command line: bad input is one error line, no rig."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from auscult.cli import main
from rig.errors import ConfigError
from simulator.rig_handle import open_rig

REPO = Path(__file__).resolve().parents[2]


def _run(
    args: list[str], capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> tuple[int, str]:
    monkeypatch.setattr(sys, "argv", ["auscult", *args])
    monkeypatch.setenv("COLUMNS", "200")
    try:
        main()
    except SystemExit as exc:
        return int(exc.code or 0), capsys.readouterr().err
    return 0, capsys.readouterr().err


def test_a_bad_sim_toml_is_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    bad = tmp_path / "sim.toml"
    bad.write_text("[camera]\nfps = 7\n")
    code, err = _run(["sim", "up", "--config", str(bad)], capsys, monkeypatch)
    assert code == 1
    assert "error:" in err
    assert "camera.fps = 7" in err
    assert "Traceback" not in err


def test_a_non_loopback_host_is_refused(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    code, err = _run(["sim", "up", "--host", "192.168.1.5"], capsys, monkeypatch)
    assert code == 1
    assert "loopback" in err


def test_open_rig_with_a_path_is_the_real_rig() -> None:
    with open_rig(REPO / "examples" / "rig.toml") as handle:
        assert handle.virtual is None
        assert handle.config.ur.host == "192.168.1.10"
    with pytest.raises(ConfigError, match="does not exist"), open_rig("no-such-rig.toml"):
        pass
