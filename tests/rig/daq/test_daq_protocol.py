"""auscult-daq/1 codec: round trips and malformed lines."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rig.daq.protocol import (
    DaqIdentity,
    DaqProtocolError,
    ReadRequest,
    decode_data,
    decode_info,
    decode_request,
    encode_data,
    encode_error,
    encode_info,
    encode_info_request,
    encode_read,
)


@given(
    channel=st.integers(0, 15),
    count=st.integers(1, 4096),
    rate=st.floats(min_value=1.0, max_value=1e8),
)
def test_read_request_round_trip(channel: int, count: int, rate: float) -> None:
    request = ReadRequest(channel=channel, count=count, rate_hz=rate)
    decoded = decode_request(encode_read(request))
    assert decoded is not None
    assert (decoded.channel, decoded.count) == (channel, count)
    assert decoded.rate_hz == pytest.approx(rate, rel=1e-8)


def test_info_request_decodes_to_none() -> None:
    assert decode_request(encode_info_request()) is None


@given(samples=arrays(np.float64, st.integers(1, 200), elements=st.floats(-30.0, 30.0)))
def test_data_round_trip_to_a_microvolt(samples: np.ndarray) -> None:
    line = encode_data(samples)
    assert line.endswith(b"\n")
    np.testing.assert_allclose(decode_data(line.rstrip(b"\n")), samples, atol=5e-7)


def test_info_round_trip() -> None:
    info = DaqIdentity(channels=2, range_v=25.0, bits=14)
    assert decode_info(encode_info(info).rstrip(b"\n")) == info


@pytest.mark.parametrize(
    "line",
    [b"READ 0 10", b"READ x 10 100", b"WRITE 0 1 1", b"READ 0 0 100", b"READ 99 1 100", b""],
)
def test_malformed_requests(line: bytes) -> None:
    with pytest.raises(DaqProtocolError):
        decode_request(line)


@pytest.mark.parametrize(
    ("line", "message"),
    [
        (b"DATA 3 1.0 2.0", "announces 3"),
        (b"DATA two 1.0", "bad number"),
        (b"HELLO", "expected a DATA"),
        (encode_error("no channel 3\nreally").rstrip(b"\n"), "DAQ server: no channel 3 really"),
    ],
)
def test_malformed_and_error_replies(line: bytes, message: str) -> None:
    with pytest.raises(DaqProtocolError, match=message):
        decode_data(line)


def test_info_from_another_version_is_refused() -> None:
    with pytest.raises(DaqProtocolError, match="version 2"):
        decode_info(b"INFO auscult-daq 2 channels=1 range_v=25 bits=14")
    with pytest.raises(DaqProtocolError, match="incomplete"):
        decode_info(b"INFO auscult-daq 1 channels=1")
