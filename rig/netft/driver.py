"""Our RDT client for the ATI Net F/T: calibration over HTTP, streaming over UDP, gap accounting.

Usage::

    with NetFTDriver(NetFTConfig(host="192.168.1.1")) as ft:
        sample = ft.wait_for_sample(timeout_s=1.0, after_seq=ft.start_streaming())
        print(sample.wrench, ft.health().lost)

A receive thread decodes every datagram, converts counts to N and N·m with the counts-per-unit
read from the device's ``netftapi2.xml``, stamps each sample with the host's monotonic clock at
arrival, keeps the latest sample and a bounded queue, and accounts for what the network did:
lost, duplicated and out-of-order ``rdt_sequence`` values, and an ``ft_sequence`` that stalls or
runs backwards (a sensor whose internal loop stopped). Monitors use :meth:`NetFTDriver.age_s` to
detect a stale sensor.
"""

from __future__ import annotations

import http.client
import logging
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import numpy.typing as npt

from rig.description import describe_netft
from rig.device import DeviceLifecycle
from rig.errors import DeviceConnectionError, DeviceError, DeviceTimeoutError
from rig.netft.calibration import CALIBRATION_PATH, Calibration, parse_calibration_page
from rig.netft.protocol import (
    RECORD_SIZE,
    Command,
    RdtProtocolError,
    Record,
    Request,
    decode_records,
    encode_request,
    sequence_delta,
)

if TYPE_CHECKING:
    from collections.abc import Callable

    from formats.metadata import DeviceInfo
    from rig.netft.config import NetFTConfig

logger = logging.getLogger(__name__)

_RESTART_GRACE_NS = 50_000_000
"""After a start request, records other than number 1 that arrive within this time are taken to
be in flight from the previous stream and discarded; after it, the first record to arrive starts
the new accounting (its number minus one counts as lost)."""


class NetFTSample(NamedTuple):
    """One F/T record as received, converted to SI units."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple[int, int, int, int, int, int]
    wrench: npt.NDArray[np.float64]
    """Shape (6,): Fx, Fy, Fz [N], Tx, Ty, Tz [N·m] in the sensor frame (``netft_link``)."""
    receive_ns: int
    """Host monotonic time (``time.monotonic_ns``) when the datagram arrived."""


@dataclass(frozen=True, kw_only=True)
class NetFTHealth:
    """What the receive thread has seen since the last :meth:`NetFTDriver.start_streaming`."""

    streaming: bool
    received: int
    """Records accepted (delivered to latest/queue)."""
    lost: int
    """Records never received: gaps in ``rdt_sequence``."""
    duplicated: int
    out_of_order: int
    ft_stalled: int
    """Records whose ``ft_sequence`` did not advance."""
    ft_backward: int
    malformed: int
    """Datagrams that were not whole 36-byte records."""
    stale_discarded: int
    """Records still in flight from a previous stream when a new one was requested."""
    error_status: int
    """Records whose status word was not 0 (they are delivered; the status says why)."""
    queue_dropped: int
    """Samples pushed out of the bounded queue because no one consumed them."""
    last_status: int
    rate_hz: float
    """Records per second over the last second of arrivals."""
    age_s: float | None
    """Time since the last record arrived; ``None`` before the first."""

    @property
    def loss_fraction(self) -> float:
        """Lost records over expected records (received + lost)."""
        expected = self.received + self.lost
        return self.lost / expected if expected else 0.0


class NetFTDriver(DeviceLifecycle):
    """Client of one Net F/T sensor. Thread-safe; use as a context manager."""

    def __init__(
        self, config: NetFTConfig, *, clock: Callable[[], int] = time.monotonic_ns
    ) -> None:
        self.config = config
        self._clock = clock
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._closing = threading.Event()
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        self._queue: deque[NetFTSample] = deque(maxlen=config.queue_capacity)
        self._arrivals: deque[int] = deque(maxlen=16384)
        self._latest: NetFTSample | None = None
        self._calibration: Calibration | None = None
        self._n_per_count = 0.0
        self._nm_per_count = 0.0
        self._streaming = False
        self._sequence = 0
        self._reset_counters()

    # -- lifecycle ------------------------------------------------------------------------------

    def connect(self) -> Calibration:
        """Read the calibration page, open the UDP socket and start the receive thread."""
        if self._sock is not None:
            raise DeviceError("Net F/T driver is already connected; close() it first")
        calibration = self._read_calibration()
        self._calibration = calibration
        self._n_per_count = calibration.newtons_per_count
        self._nm_per_count = calibration.newton_metres_per_count
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, self.config.receive_buffer_bytes)
            sock.settimeout(self.config.receive_timeout_s)
            sock.connect((self.config.host, self.config.rdt_port))
        except OSError as err:
            raise DeviceConnectionError(
                f"cannot open UDP to Net F/T {self.config.host}:{self.config.rdt_port}: {err}; "
                "check netft.host and the network"
            ) from err
        self._sock = sock
        self._closing.clear()
        self._thread = threading.Thread(target=self._receive_loop, name="netft-rx", daemon=True)
        self._thread.start()
        logger.info(
            "Net F/T %s (%s, firmware %s): %g counts/%s, %g counts/%s",
            self.config.host,
            calibration.product_name or "unknown product",
            calibration.firmware or "?",
            calibration.counts_per_force,
            calibration.force_unit,
            calibration.counts_per_torque,
            calibration.torque_unit,
        )
        return calibration

    def close(self) -> None:
        """Stop streaming (best effort), stop the receive thread and close the socket."""
        if self._sock is None:
            return
        if self._streaming:
            try:
                self.stop_streaming()
            except DeviceError as err:
                logger.warning("could not stop Net F/T streaming on close: %s", err)
        self._closing.set()
        if self._thread is not None:
            self._thread.join(timeout=max(1.0, 5 * self.config.receive_timeout_s))
        self._sock.close()
        self._sock = None
        self._thread = None

    def describe(self) -> DeviceInfo:
        """The sensor's rig-record entry, from the calibration read at connect."""
        return describe_netft(self.calibration, self.config)

    @property
    def calibration(self) -> Calibration:
        """What the device (or the override in the config) says about units; after connect."""
        if self._calibration is None:
            raise DeviceError("Net F/T driver is not connected; call connect() first")
        return self._calibration

    # -- commands -------------------------------------------------------------------------------

    def start_streaming(self, sample_count: int = 0) -> int:
        """Ask for records (0 = until :meth:`stop_streaming`), resetting the gap accounting.

        Returns the :meth:`sequence` at the restart: ``wait_for_sample(t, after_seq=...)`` with
        it returns the first sample of the new stream, however soon it arrives.
        """
        command = (
            Command.START_BUFFERED if self.config.mode == "buffered" else Command.START_REALTIME
        )
        with self._lock:
            self._reset_counters()
            self._restart_pending = True
            self._restart_ns = self._clock()
            self._streaming = True
            restarted_at = self._sequence
        self._send(Request(command, sample_count))
        return restarted_at

    def stop_streaming(self) -> None:
        """Ask the sensor to stop sending."""
        self._send(Request(Command.STOP, 0))
        with self._lock:
            self._streaming = False

    def bias(self) -> None:
        """Software bias: the sensor subtracts its current reading from every later record."""
        self._send(Request(Command.SET_SOFTWARE_BIAS, 0))

    def _send(self, request: Request) -> None:
        if self._sock is None:
            raise DeviceError("Net F/T driver is not connected; call connect() first")
        try:
            self._sock.send(encode_request(request))
        except OSError as err:
            raise DeviceConnectionError(
                f"cannot send {request.command.name} to Net F/T "
                f"{self.config.host}:{self.config.rdt_port}: {err}"
            ) from err

    # -- data -----------------------------------------------------------------------------------

    def latest(self) -> NetFTSample | None:
        """The most recent in-order sample, or ``None`` before the first."""
        with self._lock:
            return self._latest

    def sequence(self) -> int:
        """Samples delivered since :meth:`connect` (never reset); the ``after_seq`` of a wait.

        Read it *before* triggering what should produce a sample (a start request, a sensor
        sending), then :meth:`wait_for_sample` returns as soon as one has arrived, even if the
        receive thread handled it before the wait began.
        """
        with self._lock:
            return self._sequence

    def wait_for_sample(self, timeout_s: float, *, after_seq: int) -> NetFTSample:
        """The latest sample once more than ``after_seq`` were delivered (see :meth:`sequence`).

        Returns at once when one already arrived since ``after_seq``; raises
        :class:`DeviceTimeoutError` if none arrives within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        with self._arrived:
            while self._sequence <= after_seq:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise DeviceTimeoutError(
                        f"no F/T record from {self.config.host}:{self.config.rdt_port} within "
                        f"{timeout_s} s; is the sensor powered, streaming and reachable?"
                    )
                self._arrived.wait(remaining)
            assert self._latest is not None
            return self._latest

    def get(self, timeout_s: float) -> NetFTSample:
        """The oldest queued sample, waiting up to ``timeout_s`` for one."""
        deadline = time.monotonic() + timeout_s
        with self._arrived:
            while not self._queue:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise DeviceTimeoutError(
                        f"no F/T sample queued within {timeout_s} s "
                        f"(sensor {self.config.host}:{self.config.rdt_port})"
                    )
                self._arrived.wait(remaining)
            return self._queue.popleft()

    def drain(self, max_samples: int | None = None) -> list[NetFTSample]:
        """Remove and return queued samples, oldest first (all of them by default)."""
        with self._lock:
            n = len(self._queue) if max_samples is None else min(max_samples, len(self._queue))
            return [self._queue.popleft() for _ in range(n)]

    def age_s(self) -> float | None:
        """Seconds since the last record arrived, ``None`` if none has."""
        with self._lock:
            last = self._last_receive_ns
        return None if last is None else (self._clock() - last) / 1e9

    def is_stale(self, max_age_s: float | None = None) -> bool:
        """True when no record arrived within ``max_age_s`` (default: ``config.stale_after_s``)."""
        age = self.age_s()
        limit = self.config.stale_after_s if max_age_s is None else max_age_s
        return age is None or age > limit

    def health(self) -> NetFTHealth:
        """Counters of the current stream."""
        now = self._clock()
        with self._lock:
            recent = [t for t in self._arrivals if now - t <= 1_000_000_000]
            span_ns = recent[-1] - recent[0] if len(recent) > 1 else 0
            rate = (len(recent) - 1) / (span_ns / 1e9) if span_ns > 0 else 0.0
            return NetFTHealth(
                streaming=self._streaming,
                received=self._received,
                lost=self._lost,
                duplicated=self._duplicated,
                out_of_order=self._out_of_order,
                ft_stalled=self._ft_stalled,
                ft_backward=self._ft_backward,
                malformed=self._malformed,
                stale_discarded=self._stale_discarded,
                error_status=self._error_status,
                queue_dropped=self._queue_dropped,
                last_status=self._last_status,
                rate_hz=rate,
                age_s=None
                if self._last_receive_ns is None
                else (now - self._last_receive_ns) / 1e9,
            )

    # -- receive thread -------------------------------------------------------------------------

    def _reset_counters(self) -> None:
        self._received = 0
        self._lost = 0
        self._duplicated = 0
        self._out_of_order = 0
        self._ft_stalled = 0
        self._ft_backward = 0
        self._malformed = 0
        self._stale_discarded = 0
        self._error_status = 0
        self._queue_dropped = 0
        self._last_status = 0
        self._last_rdt: int | None = None
        self._last_ft: int | None = None
        self._last_receive_ns: int | None = None
        self._restart_pending = False
        self._restart_ns = 0
        self._arrivals.clear()

    def _receive_loop(self) -> None:
        sock = self._sock
        assert sock is not None
        buffer = bytearray(RECORD_SIZE * 64)
        view = memoryview(buffer)
        while not self._closing.is_set():
            try:
                n = sock.recv_into(buffer)
            except TimeoutError:
                continue
            except OSError as err:
                if self._closing.is_set():
                    return
                # ICMP port unreachable surfaces as ConnectionRefusedError on a connected socket.
                logger.debug("Net F/T receive error (retrying): %s", err)
                time.sleep(self.config.receive_timeout_s)
                continue
            now = self._clock()
            try:
                records = decode_records(view[:n])
            except RdtProtocolError:
                with self._lock:
                    self._malformed += 1
                continue
            with self._arrived:
                for record in records:
                    self._account(record, now)
                self._arrived.notify_all()

    def _in_sequence(self, rdt: int, now: int) -> bool:
        """Account for ``rdt_sequence``; False for a record that must not be delivered."""
        if self._restart_pending:
            if rdt != 1 and now - self._restart_ns < _RESTART_GRACE_NS:
                self._stale_discarded += 1
                return False
            self._restart_pending = False
            self._lost += rdt - 1
            return True
        if self._last_rdt is None:
            return True
        delta = sequence_delta(rdt, self._last_rdt)
        if delta == 0:
            self._duplicated += 1
            return False
        if delta < 0:
            self._out_of_order += 1
            return False
        self._lost += delta - 1
        return True

    def _account(self, record: Record, now: int) -> None:
        rdt, ft, status, counts = record
        if not self._in_sequence(rdt, now):
            return
        if self._last_ft is not None:
            ft_delta = sequence_delta(ft, self._last_ft)
            if ft_delta == 0:
                self._ft_stalled += 1
            elif ft_delta < 0:
                self._ft_backward += 1
        self._last_rdt = rdt
        self._last_ft = ft
        self._last_status = status
        if status:
            self._error_status += 1
        f = self._n_per_count
        t = self._nm_per_count
        wrench = np.array(
            (
                counts[0] * f,
                counts[1] * f,
                counts[2] * f,
                counts[3] * t,
                counts[4] * t,
                counts[5] * t,
            )
        )
        sample = NetFTSample(rdt, ft, status, counts, wrench, now)
        self._latest = sample
        if len(self._queue) == self._queue.maxlen:
            self._queue_dropped += 1
        self._queue.append(sample)
        self._arrivals.append(now)
        self._received += 1
        self._sequence += 1
        self._last_receive_ns = now

    # -- calibration ----------------------------------------------------------------------------

    def _read_calibration(self) -> Calibration:
        cfg = self.config
        if cfg.counts_per_force is not None and cfg.counts_per_torque is not None:
            logger.warning(
                "Net F/T calibration from the config override (%g, %g), not from the device",
                cfg.counts_per_force,
                cfg.counts_per_torque,
            )
            return Calibration(
                counts_per_force=cfg.counts_per_force,
                counts_per_torque=cfg.counts_per_torque,
                force_unit=cfg.force_unit,
                torque_unit=cfg.torque_unit,
            )
        url = f"http://{cfg.host}:{cfg.http_port}{CALIBRATION_PATH}"
        connection = http.client.HTTPConnection(cfg.host, cfg.http_port, timeout=cfg.http_timeout_s)
        try:
            connection.request("GET", CALIBRATION_PATH)
            response = connection.getresponse()
            body = response.read(1 << 20)
        except (OSError, http.client.HTTPException) as err:
            raise DeviceConnectionError(
                f"cannot read the Net F/T calibration page {url}: {err}; check netft.host and "
                "netft.http_port, or set counts_per_force/counts_per_torque to override"
            ) from err
        finally:
            connection.close()
        if response.status != 200:
            raise DeviceConnectionError(
                f"Net F/T calibration page {url} answered HTTP {response.status}; "
                "is this a Net F/T with firmware that serves netftapi2.xml?"
            )
        return parse_calibration_page(body.decode("utf-8", errors="replace"))
