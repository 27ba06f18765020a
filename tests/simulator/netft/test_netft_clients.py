"""The virtual Net F/T against both independent PyPI clients (`netft`, `pynetft`) and our driver.

Each test binds its own loopback address (the `netft` client can only talk to port 49152), so
tests and other simulator instances on this machine never share a socket.
"""

import itertools
import os
import time
from collections.abc import Iterator

import NetFT  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt
import pynetft
import pytest
from virtual_rig import wait_until

from rig.errors import DeviceConnectionError, DeviceTimeoutError
from rig.netft.config import NetFTConfig
from rig.netft.driver import NetFTDriver
from rig.netft.protocol import Status
from simulator.netft.config import NetFTSimConfig
from simulator.netft.server import NetFTServer

pytestmark = pytest.mark.real_time  # 30 fps / 1 kHz streams on a shared machine


WRENCH = np.array([1.5, -2.0, -8.0, 0.1, -0.2, 0.05])
NOISE_N = 0.01
NOISE_NM = 0.0005
# Noise is white with the sigmas above and drift is off, so 6 sigma bounds every sample.
TOL_N = 6 * NOISE_N
TOL_NM = 6 * NOISE_NM
_counter = itertools.count(1)


def loopback() -> str:
    """A loopback address of its own for one test (127.0.0.0/8 is all loopback on Linux)."""
    n = next(_counter)
    return f"127.{20 + os.getpid() % 200}.{n // 250}.{1 + n % 250}"


def sim_config(host: str, **overrides: object) -> NetFTSimConfig:
    values: dict[str, object] = {
        "host": host,
        "force_noise_n": NOISE_N,
        "torque_noise_nm": NOISE_NM,
        "drift_force_n": 0.0,
        "drift_torque_nm": 0.0,
        "seed": 7,
    }
    values.update(overrides)
    return NetFTSimConfig(**values)  # type: ignore[arg-type]


class Load:
    """A settable wrench source standing in for the contact model."""

    def __init__(self, wrench: npt.NDArray[np.float64]) -> None:
        self.wrench = wrench

    def __call__(self) -> npt.NDArray[np.float64]:
        return self.wrench


@pytest.fixture
def server() -> Iterator[NetFTServer]:
    with NetFTServer(sim_config(loopback()), Load(WRENCH.copy())) as srv:
        yield srv


def driver_for(srv: NetFTServer, **overrides: object) -> NetFTDriver:
    return NetFTDriver(
        NetFTConfig(
            host=srv.config.host,
            rdt_port=srv.rdt_port,
            http_port=srv.http_port,
            **overrides,  # type: ignore[arg-type]
        )
    )


def latest_status(ft: NetFTDriver) -> int:
    sample = ft.latest()
    assert sample is not None
    return sample.status


def latest_ft(ft: NetFTDriver) -> int:
    sample = ft.latest()
    assert sample is not None
    return sample.ft_sequence


def latest_fz(ft: NetFTDriver) -> float:
    sample = ft.latest()
    assert sample is not None
    return float(sample.wrench[2])


def test_pynetft_discovers_calibration_and_streams_without_faults(server: NetFTServer) -> None:
    config = pynetft.Config(
        sensor_host=server.config.host, rdt_port=server.rdt_port, http_port=server.http_port
    )
    with pynetft.Client(config, queue_size=2000) as client:
        samples = list(itertools.islice(client.samples(timeout=2.0), 300))
        health = client.health()
    assert health.fault_code == pynetft.FaultCode.NONE
    assert health.lost_count == 0
    assert health.duplicate_count == 0
    assert health.out_of_order_count == 0
    assert health.ft_stall_count == 0
    assert health.ft_backward_count == 0
    assert health.malformed_count == 0
    assert health.sensor_configuration is not None
    assert health.sensor_configuration.product_name == "Ethernet Axia"
    assert [s.rdt_sequence for s in samples] == list(range(1, 301))
    assert all(b.ft_sequence > a.ft_sequence for a, b in itertools.pairwise(samples))
    last = samples[-1]
    assert last.force_unit == pynetft.ForceUnit.NEWTON
    assert last.torque_unit == pynetft.TorqueUnit.NEWTON_METER
    np.testing.assert_allclose(last.force, WRENCH[:3], atol=TOL_N)
    np.testing.assert_allclose(last.torque, WRENCH[3:], atol=TOL_NM)


def test_pynetft_bias_zeroes_the_reading(server: NetFTServer) -> None:
    config = pynetft.Config(
        sensor_host=server.config.host, rdt_port=server.rdt_port, http_port=server.http_port
    )
    with pynetft.Client(config, queue_size=1) as client:
        assert client.wait_for_first_sample(2.0)
        unbiased_page = server.calibration_page()  # it serves the bias counts
        client.bias()
        wait_until(lambda: server.calibration_page() != unbiased_page, 2.0, "the bias applied")
        # Every record for a later slot of the device's clock is read with the new bias (the
        # client restarts the stream, so rdt_sequence cannot tell).
        biased_from = server.ft_sequence()
        sample = next(s for s in client.samples(timeout=2.0) if s.ft_sequence > biased_from)
    # After a bias the reading is the difference of two noisy samples: sqrt(2) x 6 sigma.
    np.testing.assert_allclose(sample.force, 0.0, atol=np.sqrt(2) * TOL_N)


def test_netft_client_single_measurement_and_streaming() -> None:
    host = loopback()
    with NetFTServer(sim_config(host), Load(WRENCH.copy())):
        sensor = NetFT.Sensor(host)  # always port 49152, requires exactly 36-byte datagrams
        counts = np.array(sensor.getMeasurement(), dtype=float)
        single = sensor.measurement()
        sensor.startStreaming()
        # The client's handler thread replaces its reading with every datagram it receives.
        wait_until(lambda: sensor.measurement() is not single, 2.0, "a streamed datagram")
        streamed = np.array(sensor.measurement(), dtype=float)
        sensor.stopStreaming()
        sensor.sock.close()
    # The `netft` client returns raw counts: 1,000,000 per N and per N·m on this sensor.
    for reading in (counts, streamed):
        np.testing.assert_allclose(reading[:3] / 1e6, WRENCH[:3], atol=TOL_N)
        np.testing.assert_allclose(reading[3:] / 1e6, WRENCH[3:], atol=TOL_NM)


def test_driver_streams_at_the_configured_rate_with_converted_samples(
    server: NetFTServer,
) -> None:
    with driver_for(server) as ft:
        started = ft.start_streaming()
        wait_until(lambda: ft.sequence() >= started + 500, 5.0, "500 records")
        samples = ft.drain()
        health = ft.health()
    assert health.lost == 0
    assert health.duplicated == 0
    assert health.out_of_order == 0
    assert health.malformed == 0
    # The rate is what the device stamped, not how fast this machine delivered it (that is
    # `auscult bench endeffector`'s F/T records per second): ft_sequence runs at the internal
    # 7 kHz, so 7 counts between 1 kHz records.
    assert [s.rdt_sequence for s in samples] == list(range(1, len(samples) + 1))
    steps = np.diff([s.ft_sequence for s in samples])
    assert np.median(steps) == 7
    wrenches = np.array([s.wrench for s in samples])
    np.testing.assert_allclose(wrenches.mean(axis=0), WRENCH, atol=0.002)
    assert np.all(np.abs(wrenches[:, :3] - WRENCH[:3]) < TOL_N)
    stamps = np.array([s.receive_ns for s in samples])
    assert np.all(np.diff(stamps) >= 0)


def test_driver_uses_the_counts_per_unit_the_device_serves() -> None:
    host = loopback()
    cfg = sim_config(host, counts_per_force=1000.0, counts_per_torque=1000.0, torque_unit="Nmm")
    with NetFTServer(cfg, Load(WRENCH.copy())) as srv, driver_for(srv) as ft:
        assert ft.calibration.counts_per_force == 1000.0
        assert ft.calibration.torque_unit == "Nmm"
        sample = ft.wait_for_sample(1.0, after_seq=ft.start_streaming())
    # 1000 counts per N: one count is 1 mN, and torque counts are 1 µN·m.
    np.testing.assert_allclose(sample.wrench[:3], WRENCH[:3], atol=TOL_N + 1e-3)
    np.testing.assert_allclose(sample.wrench[3:], WRENCH[3:], atol=TOL_NM + 1e-6)
    assert sample.counts[2] == pytest.approx(WRENCH[2] * 1000, abs=TOL_N * 1000 + 1)


def test_only_the_last_sender_is_answered(server: NetFTServer) -> None:
    with driver_for(server) as first, driver_for(server) as second:
        first.wait_for_sample(1.0, after_seq=first.start_streaming())
        second.wait_for_sample(1.0, after_seq=second.start_streaming())
        wait_until(lambda: first.is_stale(0.05), 2.0, "the first client no longer answered")
        with pytest.raises(DeviceTimeoutError):
            first.wait_for_sample(0.2, after_seq=first.sequence())
        second.wait_for_sample(1.0, after_seq=second.sequence())  # the last sender still is


def test_sample_count_sends_exactly_that_many_records(server: NetFTServer) -> None:
    with driver_for(server) as ft:
        ft.start_streaming(sample_count=5)
        wait_until(lambda: ft.health().received >= 5, 2.0, "five records")
        with pytest.raises(DeviceTimeoutError):  # and no sixth
            ft.wait_for_sample(0.1, after_seq=ft.sequence())
        samples = ft.drain()
    assert [s.rdt_sequence for s in samples] == [1, 2, 3, 4, 5]


def test_restart_numbers_from_one_without_counting_loss(server: NetFTServer) -> None:
    with driver_for(server) as ft:
        ft.wait_for_sample(1.0, after_seq=ft.start_streaming())
        restarted = ft.start_streaming()
        wait_until(lambda: ft.sequence() >= restarted + 50, 2.0, "50 records after the restart")
        health = ft.health()
        samples = ft.drain()
    assert health.lost == 0
    assert samples[0].rdt_sequence == 1


def test_buffered_mode_packs_records_without_loss() -> None:
    host = loopback()
    server = NetFTServer(sim_config(host, buffer_size=10), Load(WRENCH.copy()))
    with server as srv, driver_for(srv, mode="buffered") as ft:
        started = ft.start_streaming()
        wait_until(lambda: ft.sequence() >= started + 250, 5.0, "25 datagrams")
        samples = ft.drain()
        health = ft.health()
    assert health.lost == 0
    # Ten records per datagram share one arrival time and carry consecutive sequence numbers.
    stamps = [s.receive_ns for s in samples[:20]]
    assert len(set(stamps)) <= 3
    assert np.all(np.diff([s.rdt_sequence for s in samples]) == 1)
    assert np.all(np.diff([s.ft_sequence for s in samples]) == 7)


def test_overload_sets_out_of_range_status() -> None:
    host = loopback()
    load = Load(WRENCH.copy())
    with NetFTServer(sim_config(host), load) as srv, driver_for(srv) as ft:
        assert ft.wait_for_sample(1.0, after_seq=ft.start_streaming()).status == 0
        load.wrench = np.array([0.0, 0.0, -950.0, 0.0, 0.0, 0.0])  # Fz range is ±900 N
        wait_until(lambda: latest_status(ft) != 0, 2.0, "a record of the new load")
        status = latest_status(ft)
        load.wrench = np.array([0.0, 0.0, -1200.0, 0.0, 0.0, 0.0])  # beyond 120 %: gauges
        wait_until(lambda: latest_status(ft) != status, 2.0, "a record of the new load")
        saturated = latest_status(ft)
    assert status == Status.ERROR | Status.FT_OUT_OF_RANGE
    assert saturated & Status.GAGE_OUT_OF_RANGE
    assert ft.health().error_status > 0


def test_dropout_shows_as_lost_records_and_staleness(server: NetFTServer) -> None:
    with driver_for(server, stale_after_s=0.02) as ft:
        ft.wait_for_sample(1.0, after_seq=ft.start_streaming())
        assert not ft.is_stale()
        server.inject_dropout(0.1)
        wait_until(ft.is_stale, 1.0, "a stale sensor during the dropout")
        ft.wait_for_sample(2.0, after_seq=ft.sequence())  # the stream resumed
        health = ft.health()
    # Every record numbered during the dropout is missing at the client, and nothing else.
    assert health.lost == server.stats()["undelivered"]
    # How many that is depends on how many the host let the simulator send in those 100 ms of
    # wall time (a network fault is in wall time), so only that some were lost is asserted.
    assert health.lost > 0


def test_ft_stall_is_counted(server: NetFTServer) -> None:
    with driver_for(server) as ft:
        ft.wait_for_sample(1.0, after_seq=ft.start_streaming())
        server.inject_ft_stall(0.05)
        # The stall is in the device's time: wait for a record numbered for a slot after it.
        past_stall = server.ft_sequence(time.perf_counter_ns() + 50_000_000)
        wait_until(lambda: latest_ft(ft) > past_stall, 5.0, "a record after the stall")
        health = ft.health()
    # The 50 slots of 50 ms at 1 kHz share one ft_sequence: 49 repeats of the first. Only slots
    # the grid skipped (the send thread 250 ms behind, counted by the simulator) are missing.
    assert 49 - server.stats()["skipped"] <= health.ft_stalled <= 49


def test_spike_is_added_to_the_reading(server: NetFTServer) -> None:
    with driver_for(server) as ft:
        ft.wait_for_sample(1.0, after_seq=ft.start_streaming())
        server.inject_spike([0.0, 0.0, -30.0, 0.0, 0.0, 0.0], 0.2)
        wait_until(lambda: latest_fz(ft) < WRENCH[2] - 15.0, 1.0, "the spike in a record")
        fz = latest_fz(ft)
    assert fz == pytest.approx(WRENCH[2] - 30.0, abs=TOL_N)


def test_seven_kilohertz_mode() -> None:
    host = loopback()
    server = NetFTServer(sim_config(host, rate_hz=7000.0), Load(WRENCH.copy()))
    with server as srv, driver_for(srv) as ft:
        started = ft.start_streaming()
        wait_until(lambda: ft.sequence() >= started + 2000, 5.0, "2000 records")
        health = ft.health()
        samples = ft.drain()
    # The device numbers its records at the internal rate: one ft_sequence count apart. How
    # many of them this machine delivers per second is `auscult bench endeffector
    # --netft-rate 7000`'s figure, not a test.
    assert health.lost == 0
    assert np.median(np.diff([s.ft_sequence for s in samples])) == 1


def test_calibration_page_is_served_only_at_its_path(server: NetFTServer) -> None:
    import http.client

    connection = http.client.HTTPConnection(server.config.host, server.http_port, timeout=2)
    connection.request("GET", "/other.xml")
    assert connection.getresponse().status == 404
    connection.close()


def test_unreachable_calibration_page_is_a_clear_error() -> None:
    host = loopback()
    ft = NetFTDriver(NetFTConfig(host=host, http_port=9, http_timeout_s=0.5))
    with pytest.raises(DeviceConnectionError, match=r"netftapi2\.xml.*counts_per_force"):
        ft.connect()
