"""Our RDT client's accounting, fed crafted datagrams by a bare UDP socket playing the sensor."""

import socket
import time
from collections.abc import Iterator

import numpy as np
import pytest
from virtual_rig import wait_until

from rig.errors import DeviceTimeoutError
from rig.netft.config import NetFTConfig
from rig.netft.driver import NetFTDriver
from rig.netft.protocol import Command, Record, decode_request, encode_record, encode_records


class FakeSensor:
    """Receives the driver's requests and sends exactly the records a test wants."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.peer: tuple[str, int] | None = None

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def expect(self, command: Command) -> None:
        data, self.peer = self.sock.recvfrom(64)
        assert decode_request(data).command is command

    def send(self, *records: Record) -> None:
        assert self.peer is not None
        for record in records:
            self.sock.sendto(encode_record(record), self.peer)

    def send_raw(self, data: bytes) -> None:
        assert self.peer is not None
        self.sock.sendto(data, self.peer)


def rec(rdt: int, ft: int, fz: int = -5_000_000) -> Record:
    return Record(rdt, ft, 0, (0, 0, fz, 0, 0, 0))


@pytest.fixture
def pair() -> Iterator[tuple[FakeSensor, NetFTDriver]]:
    sensor = FakeSensor()
    # The override skips HTTP: 1e6 counts per N and per N·m, as an Axia serves them.
    config = NetFTConfig(
        host="127.0.0.1",
        rdt_port=sensor.port,
        counts_per_force=1e6,
        counts_per_torque=1e6,
        queue_capacity=100,
        receive_timeout_s=0.02,
    )
    driver = NetFTDriver(config)
    driver.connect()
    driver.start_streaming()
    sensor.expect(Command.START_REALTIME)
    yield sensor, driver
    driver.close()
    sensor.sock.close()


def settle(driver: NetFTDriver, handled: int) -> None:
    """Wait until the receive thread has accounted for ``handled`` records or bad datagrams."""

    def accounted() -> int:
        h = driver.health()
        return h.received + h.duplicated + h.out_of_order + h.stale_discarded + h.malformed

    wait_until(lambda: accounted() >= handled, 2.0, f"{handled} records accounted for")


def test_gaps_duplicates_reordering_and_stalls_are_counted(
    pair: tuple[FakeSensor, NetFTDriver],
) -> None:
    sensor, driver = pair
    sensor.send(rec(1, 7), rec(2, 14), rec(2, 14), rec(4, 28), rec(3, 21), rec(5, 28), rec(6, 20))
    settle(driver, 7)
    health = driver.health()
    assert health.received == 5  # 1, 2, 4, 5, 6
    assert health.duplicated == 1
    assert health.out_of_order == 1
    assert health.lost == 1  # record 3 was missing when 4 arrived; arriving late does not undo it
    assert health.ft_stalled == 1  # 5 repeats ft 28
    assert health.ft_backward == 1  # 6 goes back to ft 20
    assert [s.rdt_sequence for s in driver.drain()] == [1, 2, 4, 5, 6]


def test_counts_are_converted_and_stamped(pair: tuple[FakeSensor, NetFTDriver]) -> None:
    sensor, driver = pair
    before = time.monotonic_ns()
    sensor.send(Record(1, 7, 0, (1_500_000, -2_000_000, -5_000_000, 100_000, 0, -50_000)))
    sample = driver.get(timeout_s=1.0)
    np.testing.assert_allclose(sample.wrench, [1.5, -2.0, -5.0, 0.1, 0.0, -0.05])
    assert before <= sample.receive_ns <= time.monotonic_ns()
    assert driver.latest() == sample


def test_malformed_datagrams_are_counted_not_delivered(
    pair: tuple[FakeSensor, NetFTDriver],
) -> None:
    sensor, driver = pair
    sensor.send_raw(bytes(20))
    sensor.send_raw(encode_record(rec(1, 7)) + bytes(5))
    sensor.send(rec(1, 7))
    settle(driver, 3)
    health = driver.health()
    assert health.malformed == 2
    assert health.received == 1


def test_buffered_datagrams_deliver_every_record(pair: tuple[FakeSensor, NetFTDriver]) -> None:
    sensor, driver = pair
    sensor.send_raw(encode_records([rec(i, 7 * i) for i in range(1, 11)]))
    settle(driver, 10)
    samples = driver.drain()
    assert [s.rdt_sequence for s in samples] == list(range(1, 11))
    assert len({s.receive_ns for s in samples}) == 1


def test_full_queue_drops_the_oldest_and_counts(pair: tuple[FakeSensor, NetFTDriver]) -> None:
    sensor, driver = pair
    sensor.send_raw(encode_records([rec(i, 7 * i) for i in range(1, 31)]))
    sensor.send_raw(encode_records([rec(i, 7 * i) for i in range(31, 61)]))
    sensor.send_raw(encode_records([rec(i, 7 * i) for i in range(61, 91)]))
    sensor.send_raw(encode_records([rec(i, 7 * i) for i in range(91, 121)]))
    settle(driver, 120)
    health = driver.health()
    assert health.queue_dropped == 20  # capacity 100
    samples = driver.drain()
    assert [s.rdt_sequence for s in samples] == list(range(21, 121))


def test_records_of_the_previous_stream_are_discarded_after_restart(
    pair: tuple[FakeSensor, NetFTDriver],
) -> None:
    sensor, driver = pair
    sensor.send(rec(1, 7), rec(2, 14))
    settle(driver, 2)
    assert len(driver.drain()) == 2
    driver.start_streaming()
    sensor.expect(Command.START_REALTIME)
    sensor.send(rec(3, 21), rec(4, 28), rec(1, 35), rec(2, 42))
    settle(driver, 4)
    health = driver.health()
    assert health.stale_discarded == 2
    assert health.lost == 0
    assert [s.rdt_sequence for s in driver.drain()] == [1, 2]


def test_staleness_and_timeouts(pair: tuple[FakeSensor, NetFTDriver]) -> None:
    sensor, driver = pair
    assert driver.age_s() is None
    assert driver.is_stale()
    seen = driver.sequence()
    with pytest.raises(DeviceTimeoutError, match="no F/T record"):
        driver.wait_for_sample(0.05, after_seq=seen)
    sensor.send(rec(1, 7))
    settle(driver, 1)  # the receive thread handled the record before the wait begins
    assert driver.wait_for_sample(1.0, after_seq=seen).rdt_sequence == 1
    with pytest.raises(DeviceTimeoutError, match="no F/T record"):
        driver.wait_for_sample(0.05, after_seq=driver.sequence())
    assert not driver.is_stale(max_age_s=0.5)
    time.sleep(0.06)
    assert driver.is_stale(max_age_s=0.05)
    age = driver.age_s()
    assert age is not None
    assert age >= 0.06


def test_stop_and_bias_send_their_commands(pair: tuple[FakeSensor, NetFTDriver]) -> None:
    sensor, driver = pair
    driver.bias()
    sensor.expect(Command.SET_SOFTWARE_BIAS)
    driver.stop_streaming()
    sensor.expect(Command.STOP)
    assert not driver.health().streaming
