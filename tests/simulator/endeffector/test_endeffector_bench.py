"""The benchmark's measurement functions work (not timed: the figures come from the CLI)."""

import os

import numpy as np

from bench.endeffector import (
    ProcessCpu,
    measure_netft,
    measure_section,
    measure_servo_round_trip,
    section_rows,
)
from rig.mightyzap.config import MightyZapConfig
from rig.mightyzap.protocol import byte_time_s
from rig.netft.config import NetFTConfig
from simulator.mightyzap.config import MightyZapSimConfig
from simulator.mightyzap.model import ServoModel
from simulator.mightyzap.server import MightyZapServer
from simulator.netft.config import NetFTSimConfig
from simulator.netft.server import NetFTServer


def test_measure_netft_counts_records_and_loss() -> None:
    host = f"127.{20 + os.getpid() % 200}.250.1"
    with NetFTServer(NetFTSimConfig(host=host), lambda: np.zeros(6)) as server:
        config = NetFTConfig(host=host, http_port=server.http_port)
        figures = measure_netft(config, duration_s=0.3, warmup_s=0.05)
    assert figures.received > 200
    assert figures.lost == 0
    assert figures.loss_fraction == 0.0
    assert figures.interarrival_p99_s > 0.0


def test_measure_servo_round_trip_sees_the_wire_time() -> None:
    with MightyZapServer(ServoModel(MightyZapSimConfig())) as server:
        figures = measure_servo_round_trip(MightyZapConfig(port=server.port), reads=20)
    assert figures.reads == 20
    assert figures.median_s >= 17 * byte_time_s() * 0.98
    assert figures.p99_s >= figures.median_s


def test_process_cpu_share_of_a_busy_loop() -> None:
    cpu = ProcessCpu(os.getpid())
    total = 0
    for i in range(2_000_000):
        total += i
    share = cpu.share()
    assert total > 0
    # This process was busy computing; clock ticks are 10 ms so the share is coarse.
    assert 0.0 < share <= 2.0


def test_section_for_bench_rig_measures_a_ready_file_worth_of_endpoints() -> None:
    host = f"127.{20 + os.getpid() % 200}.250.2"
    with (
        NetFTServer(NetFTSimConfig(host=host), lambda: np.zeros(6)) as ft,
        MightyZapServer(ServoModel(MightyZapSimConfig())) as servo,
    ):
        endpoints = {"netft": ft.endpoints(), "servo": servo.endpoints()}
        figures = measure_section(endpoints, 0.3, simulator_pid=os.getpid(), reads=20)
    rows = {name: ok for name, _, _, ok in section_rows(figures)}
    assert rows["F/T loss"] is True
    assert "end-effector simulator CPU" in rows
    assert figures["netft_records_per_s"] > 0
