"""The end-effector rig through all four real drivers: one contact force, seen everywhere."""

import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Self

import numpy as np
import pytest
from virtual_rig import wait_until

from rig.daq.config import DaqConfig
from rig.daq.driver import DistanceSensor
from rig.mightyzap.config import MightyZapConfig
from rig.mightyzap.driver import MightyZap
from rig.netft.config import NetFTConfig
from rig.netft.driver import NetFTDriver
from rig.pacing import RateLoop
from rig.stethoscope.config import StethoscopeConfig
from rig.stethoscope.driver import Stethoscope
from rig.stethoscope.quality import estimate_snr_db
from simulator.daq.config import DaqSimConfig
from simulator.endeffector.config import EndEffectorConfig
from simulator.endeffector.rig import EndEffectorRig
from simulator.mightyzap.config import MightyZapSimConfig
from simulator.netft.config import NetFTSimConfig
from simulator.stethoscope.config import StethoscopeSimConfig
from simulator.stethoscope.listening import Listening

K_EQ = 900.0 * 3000.0 / 3900.0  # N/m: springs in series with the default tissue
_counter = itertools.count(1)


def loopback() -> str:
    n = next(_counter)
    return f"127.{20 + os.getpid() % 200}.{200 + n // 250}.{1 + n % 250}"


class Ticking:
    """The rig ticked at 500 Hz against a fixed surface, as the world would."""

    def __init__(self, rig: EndEffectorRig, gap_m: float) -> None:
        self.rig = rig
        self.gap_m = gap_m
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

        self.ticks = 0
        """Ticks run so far: 2 ms each of the rig's own time."""

    def _run(self) -> None:
        loop = RateLoop(500.0, name="test-world")
        while not self._stop.is_set():
            loop.sleep()
            self.rig.tick(0.002, self.gap_m, listening=Listening.at(0.0))
            self.ticks += 1

    def run_for(self, seconds: float) -> None:
        """Wait until the rig has ticked ``seconds`` more of its own time."""
        until = self.ticks + round(seconds / 0.002)
        wait_until(lambda: self.ticks >= until, 30.0, f"{seconds} s of the rig's ticks")

    def __enter__(self) -> Self:
        self.rig.start()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.rig.stop()


@pytest.fixture
def ticking() -> Iterator[Ticking]:
    host = loopback()
    rig = EndEffectorRig(
        physics=EndEffectorConfig(),
        servo=MightyZapSimConfig(initial_position_raw=2048),  # 13.5 mm: the reference
        netft=NetFTSimConfig(host=host, drift_force_n=0.0, drift_torque_nm=0.0, seed=1),
        daq=DaqSimConfig(host=host, seed=2),
        stethoscope=StethoscopeSimConfig(host=host, seed=3),
    )
    with Ticking(rig, gap_m=-0.005) as t:
        yield t


def test_every_device_reports_the_same_contact_force(ticking: Ticking) -> None:
    ends = ticking.rig.endpoints()
    netft = NetFTConfig(
        host=str(ends["netft"]["host"]),
        rdt_port=int(ends["netft"]["rdt_port"]),
        http_port=int(ends["netft"]["http_port"]),
    )
    daq = DaqConfig(backend="virtual", host=str(ends["daq"]["host"]), port=int(ends["daq"]["port"]))
    servo_cfg = MightyZapConfig(port=str(ends["servo"]["port"]))
    with NetFTDriver(netft) as ft, DistanceSensor(daq) as distance, MightyZap(servo_cfg) as servo:
        started = ft.start_streaming()
        wait_until(lambda: ft.sequence() >= started + 200, 5.0, "200 records")
        expected = 0.005 * K_EQ  # 3.46 N
        state = ticking.rig.physics.state
        fz = np.mean([s.wrench[2] for s in ft.drain()[-200:]])
        reading = distance.read()
        # Physics is exact; the F/T mean of 200 records has 0.0021 N of noise (5 sigma: 0.011);
        # the DAQ's force
        # has 0.35 mV of averaged noise plus 1.5 mV of quantisation = 0.015 N at 9 N/V.
        assert state.contact_force_n == pytest.approx(expected, rel=1e-3)
        assert state.tool_force_n[2] == pytest.approx(-expected, rel=1e-3)
        assert fz == pytest.approx(-expected, abs=0.011)
        assert reading.force_n == pytest.approx(expected, abs=0.02)

        servo.set_goal_mm(16.5)  # 3 mm further: 3 mm more push-in
        ticking.run_for(0.15)  # 3 mm at (slightly loaded) 80 mm/s is under 50 ms
        wait_until(lambda: not servo.is_moving(), 5.0, "the rod at its goal")
        ft.drain()
        pushed_from = ft.sequence()
        wait_until(lambda: ft.sequence() >= pushed_from + 200, 5.0, "200 records pushed in")
        pushed = (servo.present_mm() - 13.5) / 1000.0 + 0.005
        fz = np.mean([s.wrench[2] for s in ft.drain()[-200:]])
        reading = distance.read()
    assert pushed == pytest.approx(0.008, abs=27e-3 / 4096)
    assert fz == pytest.approx(-pushed * K_EQ, abs=0.011)
    assert reading.force_n == pytest.approx(pushed * K_EQ, abs=0.02)
    # The distance sensor sees the spring compression F / k_s.
    assert reading.compression_m == pytest.approx(pushed * K_EQ / 900.0, abs=3e-5)


def test_stethoscope_hears_the_contact(ticking: Ticking) -> None:
    port = int(ticking.rig.endpoints()["stethoscope"]["port"])
    host = str(ticking.rig.endpoints()["stethoscope"]["host"])
    with Stethoscope(StethoscopeConfig(backend="virtual", host=host, port=port)) as steth:
        on_site = steth.record(1.0)
        ticking.gap_m = 0.01  # lift off
        wait_until(lambda: ticking.rig.physics.state.contact_force_n == 0.0, 5.0, "lift-off")
        lifted = steth.record(1.0)
    assert estimate_snr_db(on_site.samples, 44100) > 15.0  # 3.5 N is inside the good range
    assert estimate_snr_db(lifted.samples, 44100) < 0.0


def test_standalone_process_writes_its_ready_file_and_stops_on_sigterm(tmp_path: Path) -> None:
    ready = tmp_path / "ready.json"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "simulator.endeffector",
            "--host",
            loopback(),
            "--ready-file",
            str(ready),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 20.0
        while not ready.exists() and time.monotonic() < deadline and process.poll() is None:
            time.sleep(0.05)
        endpoints = json.loads(ready.read_text())
        assert set(endpoints) == {"netft", "servo", "daq", "stethoscope"}
        with MightyZap(MightyZapConfig(port=endpoints["servo"]["port"])) as servo:
            assert servo.present_raw() == 2048
    finally:
        process.send_signal(signal.SIGTERM)
        out, _ = process.communicate(timeout=10)
    assert process.returncode == 0
    assert b"tick" in out
