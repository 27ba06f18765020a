"""Driver of the MightyZap linear servo over a serial port (pyserial), one servo per instance.

Usage::

    with MightyZap(MightyZapConfig(port="/dev/ttyUSB0")) as servo:
        servo.set_goal_mm(12.0)
        state = servo.read_state()
        if state.overload:
            servo.restart()

Writes follow the servo's feedback mode, read from register 0x10 at connect: in the default mode 1
only load-data (and echo) commands are answered, so a goal write is fire-and-forget and costs
only the 10 bytes on the wire (1.7 ms at 57600 baud), which is what lets a spring loop run at
200 Hz on this bus. Every reply's ERROR byte is kept: ``last_error`` / ``overloaded`` tell a
monitor that the non-self-locking servo has shut down under its spring load, which only
:meth:`MightyZap.restart` (or a power cycle) clears.

The byte transport is swappable (``ByteTransport``): pyserial on a device path by default, which
is also how the simulator's pseudo-terminal is opened.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from rig.description import describe_servo
from rig.device import DeviceLifecycle
from rig.errors import DeviceConnectionError, DeviceError, DeviceTimeoutError
from rig.mightyzap.protocol import (
    REGISTER_WIDTH,
    Command,
    ErrorBit,
    Feedback,
    FeedbackMode,
    Instruction,
    PacketSplitter,
    Register,
    ZapProtocolError,
    decode_feedback,
    echo,
    encode_command,
    factory_reset,
    load_data,
    parse_u16,
    restart,
    store_data,
    u16,
)

if TYPE_CHECKING:
    from formats.metadata import DeviceInfo
    from rig.mightyzap.config import MightyZapConfig

logger = logging.getLogger(__name__)

_STATE_FIRST = Register.FORCE_ON
_STATE_LENGTH = Register.MOVING - Register.FORCE_ON + 1


class ServoOverloadError(DeviceError):
    """The servo shut down on overload (ERROR bit 5); only a restart or power cycle clears it."""


class ByteTransport(Protocol):
    """What the driver needs from a serial line."""

    def write(self, data: bytes) -> None:
        """Send ``data``."""
        ...

    def read(self, size: int) -> bytes:
        """Up to ``size`` bytes, waiting at most the transport's timeout."""
        ...

    def discard_input(self) -> None:
        """Drop bytes received but not yet read (a late reply to a timed-out request)."""
        ...

    def close(self) -> None:
        """Release the port."""
        ...


class SerialTransport:
    """pyserial on a device path, 8N1 (imported lazily so the codec works without pyserial)."""

    def __init__(self, port: str, baud_rate: int, timeout_s: float) -> None:
        try:
            import serial  # noqa: PLC0415 (optional at import time of the package)
        except ImportError as err:
            raise DeviceConnectionError("pyserial is not installed: pip install pyserial") from err
        try:
            self._serial = serial.Serial(
                port=port,
                baudrate=baud_rate,
                bytesize=serial.EIGHTBITS,
                parity=serial.PARITY_NONE,
                stopbits=serial.STOPBITS_ONE,
                timeout=timeout_s,
                write_timeout=timeout_s,
            )
        except (serial.SerialException, OSError, ValueError) as err:
            raise DeviceConnectionError(
                f"cannot open servo serial port {port!r} at {baud_rate} baud: {err}; check "
                "servo.port, that the adapter is plugged in and that you may open it"
            ) from err
        self._port = port

    def write(self, data: bytes) -> None:
        """Send ``data``; the OS buffers it, the UART clocks it out."""
        try:
            self._serial.write(data)
        except Exception as err:
            raise DeviceConnectionError(
                f"write to servo port {self._port!r} failed: {err}"
            ) from err

    def read(self, size: int) -> bytes:
        """Up to ``size`` bytes within the port's timeout."""
        try:
            return bytes(self._serial.read(size))
        except Exception as err:
            raise DeviceConnectionError(
                f"read from servo port {self._port!r} failed: {err}"
            ) from err

    def discard_input(self) -> None:
        """Flush the OS input buffer."""
        try:
            self._serial.reset_input_buffer()
        except Exception as err:
            raise DeviceConnectionError(f"servo port {self._port!r} failed: {err}") from err

    def close(self) -> None:
        """Close the port."""
        self._serial.close()


@dataclass(frozen=True, kw_only=True)
class ServoInfo:
    """What the servo says about itself at connect."""

    servo_id: int
    model_number: int
    firmware_version: int
    feedback_mode: int
    short_stroke_limit_raw: int
    long_stroke_limit_raw: int


@dataclass(frozen=True, kw_only=True)
class ServoState:
    """One read of the servo's RAM registers (mirrors ``auscult_msgs/ServoState``)."""

    stamp_ns: int
    """Host monotonic time when the reply arrived."""
    servo_id: int
    goal_position_raw: int
    present_position_raw: int
    goal_position_m: float
    present_position_m: float
    moving: bool
    force_on: bool
    error_bits: int
    overload: bool
    voltage_v: float
    operating_rate: float
    """Motor operating rate (duty) as a fraction, 0..1 (register 0x90 scaled 0..1023)."""


class MightyZap(DeviceLifecycle):
    """One MightyZap servo. Thread-safe: transactions on the half-duplex bus are serialised."""

    def __init__(self, config: MightyZapConfig, *, transport: ByteTransport | None = None) -> None:
        self.config = config
        self._transport = transport
        self._owns_transport = transport is None
        self._splitter = PacketSplitter()
        self._lock = threading.Lock()
        self._feedback_mode = FeedbackMode.LOAD_DATA
        self._info: ServoInfo | None = None
        self.last_error = 0
        """ERROR byte of the most recent reply."""
        self.replies = 0
        self.timeouts = 0

    # -- lifecycle ------------------------------------------------------------------------------

    def connect(self) -> ServoInfo:
        """Open the port, find the servo and read its settings."""
        if self._transport is None:
            self._transport = SerialTransport(
                self.config.port, self.config.baud_rate, self.config.timeout_s
            )
        try:
            self.ping()
            info = self._read_info()
        except DeviceError:
            self.close()
            raise
        self._info = info
        logger.info(
            "MightyZap %d on %s: model %d, firmware %d, feedback mode %d, stroke %d..%d steps",
            info.servo_id,
            self.config.port,
            info.model_number,
            info.firmware_version,
            info.feedback_mode,
            info.short_stroke_limit_raw,
            info.long_stroke_limit_raw,
        )
        return info

    def close(self) -> None:
        """Close the port (if this driver opened it)."""
        if self._transport is not None and self._owns_transport:
            self._transport.close()
            self._transport = None

    def describe(self) -> DeviceInfo:
        """The servo's rig-record entry, from the registers read at connect."""
        return describe_servo(self.info, self.config)

    @property
    def info(self) -> ServoInfo:
        """Settings read at connect (or after the last restart)."""
        if self._info is None:
            raise DeviceError("servo is not connected; call connect() first")
        return self._info

    @property
    def overloaded(self) -> bool:
        """True when the last reply carried the overload bit."""
        return bool(self.last_error & ErrorBit.OVERLOAD)

    def raise_if_overloaded(self) -> None:
        """Raise :class:`ServoOverloadError` when the last reply reported an overload."""
        if self.overloaded:
            raise ServoOverloadError(
                f"servo {self.config.servo_id} on {self.config.port} is in overload shutdown "
                f"(ERROR 0x{self.last_error:02x}): it held the spring load above its duty limit "
                "too long; retract, call restart() (or power-cycle) and shorten the holds"
            )

    # -- raw register access --------------------------------------------------------------------

    def ping(self) -> int:
        """Echo; returns the ERROR byte. Answered in every feedback mode."""
        reply = self._transact(echo(self.config.servo_id), data_length=0)
        assert reply is not None
        return reply.error

    def read(self, address: int, length: int) -> bytes:
        """Load ``length`` bytes from ``address``."""
        reply = self._transact(load_data(self.config.servo_id, address, length), data_length=length)
        assert reply is not None
        if len(reply.data) != length:
            raise ZapProtocolError(
                f"servo answered {len(reply.data)} bytes to a {length}-byte read at 0x{address:02x}"
            )
        return reply.data

    def write(self, address: int, data: bytes) -> None:
        """Store ``data`` at ``address``; waits for the reply only in feedback mode 2."""
        answered = self._feedback_mode == FeedbackMode.ALL
        self._transact(
            store_data(self.config.servo_id, address, data),
            data_length=0 if answered else None,
        )

    def read_register(self, register: Register) -> int:
        """A register's value (1 or 2 bytes)."""
        data = self.read(register, REGISTER_WIDTH[register])
        return data[0] if len(data) == 1 else parse_u16(data)

    def write_register(self, register: Register, value: int) -> None:
        """Write all bytes of a register (never a partial write)."""
        width = REGISTER_WIDTH[register]
        if width == 1 and not 0 <= value <= 0xFF:
            raise DeviceError(f"register {register.name} holds one byte; {value} does not fit")
        self.write(register, u16(value) if width == 2 else bytes((value,)))

    # -- position and force ---------------------------------------------------------------------

    def raw_to_mm(self, raw: int) -> float:
        """Rod position in mm for a raw position."""
        return raw * self.config.mm_per_step

    def mm_to_raw(self, mm: float) -> int:
        """The raw position nearest ``mm`` (not clipped)."""
        return round(mm / self.config.mm_per_step)

    def set_goal_raw(self, raw: int) -> int:
        """Command a goal position; returns the value sent, clipped to the stroke limits."""
        info = self.info
        sent = min(max(int(raw), info.short_stroke_limit_raw), info.long_stroke_limit_raw)
        self.write_register(Register.GOAL_POSITION, sent)
        return sent

    def set_goal_mm(self, mm: float) -> float:
        """Command a goal in mm; returns the position actually commanded, in mm."""
        return self.raw_to_mm(self.set_goal_raw(self.mm_to_raw(mm)))

    def set_force(self, enabled: bool) -> None:
        """Force on (the motor drives and holds) or off (free, back-drivable by the springs)."""
        self.write_register(Register.FORCE_ON, 1 if enabled else 0)

    def present_raw(self) -> int:
        """Present position in steps (one 2-byte read: about 3 ms at 57600 baud)."""
        return self.read_register(Register.PRESENT_POSITION)

    def present_mm(self) -> float:
        """Present position in mm."""
        return self.raw_to_mm(self.present_raw())

    def goal_raw(self) -> int:
        """Goal position in steps, as the servo holds it."""
        return self.read_register(Register.GOAL_POSITION)

    def is_moving(self) -> bool:
        """True while the servo travels towards its goal."""
        return self.read_register(Register.MOVING) != 0

    def read_state(self) -> ServoState:
        """Force, goal, present position, duty, voltage and moving in one read of 0x80..0x96."""
        data = self.read(_STATE_FIRST, _STATE_LENGTH)
        stamp = time.monotonic_ns()

        def at(register: Register) -> int:
            offset = register - _STATE_FIRST
            if REGISTER_WIDTH[register] == 1:
                return data[offset]
            return parse_u16(data, offset)

        goal = at(Register.GOAL_POSITION)
        present = at(Register.PRESENT_POSITION)
        return ServoState(
            stamp_ns=stamp,
            servo_id=self.config.servo_id,
            goal_position_raw=goal,
            present_position_raw=present,
            goal_position_m=self.raw_to_mm(goal) / 1000.0,
            present_position_m=self.raw_to_mm(present) / 1000.0,
            moving=at(Register.MOVING) != 0,
            force_on=at(Register.FORCE_ON) != 0,
            error_bits=self.last_error,
            overload=self.overloaded,
            voltage_v=at(Register.PRESENT_VOLTAGE) / 10.0,
            operating_rate=min(at(Register.MOTOR_OPERATING_RATE), 1023) / 1023.0,
        )

    # -- recovery -------------------------------------------------------------------------------

    def restart(self) -> ServoInfo:
        """Reboot the servo (clears an overload shutdown) and wait until it answers again."""
        answered = self._feedback_mode == FeedbackMode.ALL
        self._transact(restart(self.config.servo_id), data_length=0 if answered else None)
        deadline = time.monotonic() + self.config.restart_timeout_s
        while True:
            time.sleep(0.05)
            try:
                self.ping()
                break
            except DeviceTimeoutError:
                if time.monotonic() > deadline:
                    raise DeviceTimeoutError(
                        f"servo {self.config.servo_id} on {self.config.port} did not answer "
                        f"within {self.config.restart_timeout_s} s of a restart; power-cycle it"
                    ) from None
        self._info = self._read_info()
        logger.info("servo %d restarted (ERROR 0x%02x)", self.config.servo_id, self.last_error)
        return self._info

    def factory_reset(self) -> None:
        """Restore factory settings (ID, limits, feedback mode): use with care."""
        answered = self._feedback_mode == FeedbackMode.ALL
        self._transact(factory_reset(self.config.servo_id), data_length=0 if answered else None)

    # -- transactions ---------------------------------------------------------------------------

    def read_info(self) -> ServoInfo:
        """Re-read ID-level settings (feedback mode, limits, model); after changing them."""
        self._info = self._read_info()
        return self._info

    def _read_info(self) -> ServoInfo:
        mode = self.read_register(Register.FEEDBACK_MODE)
        self._feedback_mode = FeedbackMode(mode) if mode in (0, 1, 2) else FeedbackMode.ALL
        return ServoInfo(
            servo_id=self.config.servo_id,
            model_number=self.read_register(Register.MODEL_NUMBER),
            firmware_version=self.read_register(Register.FIRMWARE_VERSION),
            feedback_mode=mode,
            short_stroke_limit_raw=self.read_register(Register.SHORT_STROKE_LIMIT),
            long_stroke_limit_raw=self.read_register(Register.LONG_STROKE_LIMIT),
        )

    def _transact(self, command: Command, *, data_length: int | None) -> Feedback | None:
        """Send ``command``; when ``data_length`` is given, wait for a reply carrying that much."""
        transport = self._transport
        if transport is None:
            raise DeviceError("servo is not connected; call connect() first")
        packet = encode_command(command)
        with self._lock:
            transport.discard_input()
            self._splitter.clear()
            transport.write(packet)
            if data_length is None:
                return None
            return self._await_reply(transport, command, packet, 7 + data_length)

    def _await_reply(
        self, transport: ByteTransport, command: Command, sent: bytes, expected: int
    ) -> Feedback:
        deadline = time.monotonic() + self.config.timeout_s
        received = bytearray()
        while time.monotonic() < deadline:
            chunk = transport.read(max(1, expected - self._splitter.pending))
            received += chunk
            for packet in self._splitter.feed(chunk):
                if packet == sent:
                    continue  # our own bytes echoed by a half-duplex adapter
                try:
                    reply = decode_feedback(packet)
                except ZapProtocolError as err:
                    raise ZapProtocolError(
                        f"bad reply from servo {command.servo_id} on {self.config.port} to "
                        f"{command.instruction.name}: {err}"
                    ) from err
                if reply.servo_id != command.servo_id or len(packet) != expected:
                    continue  # another servo, or a late reply to an earlier command
                self._note_error(reply.error)
                self.replies += 1
                return reply
        self.timeouts += 1
        what = command.instruction.name
        if command.instruction is Instruction.LOAD_DATA:
            what += f" 0x{command.params[0]:02x}"
        raise DeviceTimeoutError(
            f"servo {command.servo_id} on {self.config.port} did not answer {what} within "
            f"{self.config.timeout_s} s (got {len(received)} of {expected} bytes"
            f"{': ' + received.hex(' ') if received else ''}); check power, servo ID, "
            f"{self.config.baud_rate} baud and the cable"
        )

    def _note_error(self, error: int) -> None:
        if error & ErrorBit.OVERLOAD and not self.last_error & ErrorBit.OVERLOAD:
            logger.warning("servo %d reports overload shutdown", self.config.servo_id)
        if error & ErrorBit.INPUT_VOLTAGE and not self.last_error & ErrorBit.INPUT_VOLTAGE:
            logger.warning("servo %d reports input voltage out of range", self.config.servo_id)
        self.last_error = error
