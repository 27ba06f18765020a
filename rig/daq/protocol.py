r"""The virtual rig's DAQ protocol ("auscult-daq/1"): ASCII lines over a local TCP socket.

The simulator has no Analog Discovery to emulate at the USB level (Digilent's runtime is closed),
so its distance-sensor voltage reaches the DAQ driver through this small protocol, the only
difference from the real rig being the backend. One request per line, one reply per line::

    INFO                          ->  INFO auscult-daq 1 channels=<n> range_v=<V> bits=<b>
    READ <channel> <count> <rate_hz>  ->  DATA <count> <v0> <v1> ... (volts, 6 decimals)
    anything wrong                ->  ERR <what happened>

A ``READ`` acquires ``count`` samples at ``rate_hz`` (it takes ``count / rate_hz`` seconds, as
an acquisition on the real device does). Lines end with ``\\n`` and are at most 64 KiB.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from rig.errors import DeviceError

PROTOCOL_NAME: Final = "auscult-daq"
PROTOCOL_VERSION: Final = 1
MAX_LINE: Final = 65536
MAX_COUNT: Final = 4096


class DaqProtocolError(DeviceError):
    """A line that is not valid auscult-daq/1."""


@dataclass(frozen=True, kw_only=True)
class ReadRequest:
    """Acquire ``count`` samples of ``channel`` at ``rate_hz``."""

    channel: int
    count: int
    rate_hz: float

    def __post_init__(self) -> None:
        if not 0 <= self.channel < 16:
            raise DaqProtocolError(f"DAQ channel {self.channel} outside 0..15")
        if not 1 <= self.count <= MAX_COUNT:
            raise DaqProtocolError(f"DAQ sample count {self.count} outside 1..{MAX_COUNT}")
        if not 1.0 <= self.rate_hz <= 100e6:
            raise DaqProtocolError(f"DAQ rate {self.rate_hz} Hz outside 1 Hz..100 MHz")


@dataclass(frozen=True, kw_only=True)
class DaqIdentity:
    """What the server says about its virtual instrument."""

    channels: int
    range_v: float
    bits: int


def encode_read(request: ReadRequest) -> bytes:
    """The request line."""
    return f"READ {request.channel} {request.count} {request.rate_hz:.9g}\n".encode("ascii")


def encode_info_request() -> bytes:
    """The line asking for the instrument's description."""
    return b"INFO\n"


def decode_request(line: bytes) -> ReadRequest | None:
    """A ``READ`` request, or ``None`` for ``INFO``; raises :class:`DaqProtocolError` otherwise."""
    words = line.decode("ascii", errors="replace").split()
    if words == ["INFO"]:
        return None
    if len(words) != 4 or words[0] != "READ":
        raise DaqProtocolError(f"expected 'READ <channel> <count> <rate_hz>' or 'INFO': {line!r}")
    try:
        return ReadRequest(channel=int(words[1]), count=int(words[2]), rate_hz=float(words[3]))
    except ValueError as err:
        raise DaqProtocolError(f"bad number in {line!r}") from err


def encode_data(samples: npt.NDArray[np.float64]) -> bytes:
    """The reply carrying ``samples`` (volts)."""
    values = " ".join(f"{v:.6f}" for v in samples.tolist())
    return f"DATA {samples.size} {values}\n".encode("ascii")


def encode_info(info: DaqIdentity) -> bytes:
    """The reply to ``INFO``."""
    return (
        f"INFO {PROTOCOL_NAME} {PROTOCOL_VERSION} channels={info.channels} "
        f"range_v={info.range_v:g} bits={info.bits}\n"
    ).encode("ascii")


def encode_error(message: str) -> bytes:
    """An error reply (newlines in ``message`` are flattened)."""
    return f"ERR {' '.join(message.split())}\n".encode("ascii", errors="replace")


def decode_data(line: bytes) -> npt.NDArray[np.float64]:
    """The samples of a ``DATA`` reply; an ``ERR`` reply raises with the server's message."""
    text = line.decode("ascii", errors="replace").strip()
    if text.startswith("ERR"):
        raise DaqProtocolError(f"DAQ server: {text[3:].strip()}")
    words = text.split()
    if len(words) < 2 or words[0] != "DATA":
        raise DaqProtocolError(f"expected a DATA reply, got {text[:80]!r}")
    try:
        count = int(words[1])
        values = np.array([float(w) for w in words[2:]], dtype=np.float64)
    except ValueError as err:
        raise DaqProtocolError(f"bad number in DATA reply {text[:80]!r}") from err
    if values.size != count:
        raise DaqProtocolError(f"DATA reply announces {count} samples but holds {values.size}")
    return values


def decode_info(line: bytes) -> DaqIdentity:
    """The instrument description of an ``INFO`` reply."""
    words = line.decode("ascii", errors="replace").split()
    if len(words) < 3 or words[:2] != ["INFO", PROTOCOL_NAME]:
        raise DaqProtocolError(f"not an {PROTOCOL_NAME} INFO reply: {line[:80]!r}")
    if words[2] != str(PROTOCOL_VERSION):
        raise DaqProtocolError(
            f"DAQ server speaks {PROTOCOL_NAME} version {words[2]}, this driver version "
            f"{PROTOCOL_VERSION}: use matching auscult versions"
        )
    fields = dict(w.split("=", 1) for w in words[3:] if "=" in w)
    try:
        return DaqIdentity(
            channels=int(fields["channels"]),
            range_v=float(fields["range_v"]),
            bits=int(fields["bits"]),
        )
    except (KeyError, ValueError) as err:
        raise DaqProtocolError(f"incomplete INFO reply {line[:80]!r}") from err
