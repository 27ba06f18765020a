"""The virtual DAQ against our DistanceSensor over TCP."""

import time
from collections.abc import Iterator

import numpy as np
import pytest
from virtual_rig import wait_until

from rig.daq.config import DaqConfig
from rig.daq.driver import DistanceSensor
from rig.errors import DeviceConnectionError, DeviceError, DeviceTimeoutError
from simulator.daq.config import DaqSimConfig
from simulator.daq.server import DaqServer


class Level:
    def __init__(self, volts: float) -> None:
        self.volts = volts

    def __call__(self) -> float:
        return self.volts


@pytest.fixture
def level() -> Level:
    return Level(1.444)  # 114.44 mm: 5.56 mm of compression, 5 N


@pytest.fixture
def server(level: Level) -> Iterator[DaqServer]:
    with DaqServer(DaqSimConfig(seed=3), {0: level}) as srv:
        yield srv


def sensor_for(srv: DaqServer, **overrides: object) -> DistanceSensor:
    return DistanceSensor(DaqConfig(backend="virtual", port=srv.port, **overrides))  # type: ignore[arg-type]


def test_reads_the_source_through_the_virtual_front_end(server: DaqServer) -> None:
    with sensor_for(server) as sensor:
        reading = sensor.read()
    # 2 mV noise averaged over 32 samples (0.35 mV) plus half a 3.05 mV step of quantisation.
    assert reading.volts == pytest.approx(1.444, abs=0.003)
    assert reading.force_n == pytest.approx(5.0, abs=0.03)
    assert reading.in_range
    assert 0.0005 < reading.volts_std < 0.004


def test_samples_are_quantised_to_the_adc_step(server: DaqServer) -> None:
    lsb = DaqSimConfig().lsb_v
    with sensor_for(server) as sensor:
        reader = sensor._reader
        block = reader.read(64, 100_000.0)
    steps = block.samples / lsb
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)


def test_an_acquisition_takes_its_time(server: DaqServer) -> None:
    with sensor_for(server, samples_per_read=200, sample_rate_hz=10_000.0) as sensor:
        t0 = time.perf_counter()
        sensor.read()
        elapsed = time.perf_counter() - t0
    assert elapsed >= 0.02  # 200 samples at 10 kHz


def test_a_changing_source_is_followed(server: DaqServer, level: Level) -> None:
    with sensor_for(server) as sensor:
        first = sensor.read().compression_m
        level.volts = 0.444  # 10 mm closer: 10 mm more compression
        second = sensor.read().compression_m
    assert second - first == pytest.approx(0.010, abs=0.00005)


def test_dropout_times_out_then_recovers(server: DaqServer) -> None:
    with sensor_for(server, timeout_s=0.05) as sensor:
        server.inject_dropout(0.1)
        with pytest.raises(DeviceTimeoutError, match="did not answer"):
            sensor.read()
        wait_until(lambda: _answers(sensor), 5.0, "the DAQ answering again")
        assert sensor.read().in_range


def _answers(sensor: DistanceSensor) -> bool:
    """Whether the DAQ answers a read now (its dropout over)."""
    try:
        sensor.read()
    except DeviceTimeoutError:
        return False
    return True


def test_stuck_rail_reads_out_of_range(server: DaqServer) -> None:
    with sensor_for(server) as sensor:
        server.inject_volts(0, -4.0, 0.5)
        assert not sensor.read().in_range


def test_missing_channel_is_refused_at_open(server: DaqServer) -> None:
    with pytest.raises(DeviceError, match="channel 1 does not exist"):
        sensor_for(server, channel=1).connect()


def test_no_server_is_a_clear_connection_error() -> None:
    with DaqServer(DaqSimConfig(), {0: Level(0.0)}) as srv:
        port = srv.port
    with pytest.raises(DeviceConnectionError, match=r"auscult sim up"):
        DistanceSensor(DaqConfig(backend="virtual", port=port, timeout_s=0.2)).connect()


def test_bad_request_gets_an_error_line(server: DaqServer) -> None:
    assert server.reply(b"READ 0 0 100\n") == b"ERR DAQ sample count 0 outside 1..4096\n"
    assert server.reply(b"READ 5 1 100\n").startswith(b"ERR")
    assert server.reply(b"INFO\n") == b"INFO auscult-daq 1 channels=1 range_v=25 bits=14\n"
