"""The frame channel between the virtual rig's L515 and the camera driver: a pure codec on bytes.

The simulator's frame server and the driver's channel client share this module; the transport
(a loopback TCP or Unix stream socket) is theirs. One connection carries, server to client::

    HELLO            once: device description, stream rate, both sensors' intrinsics, extrinsic
    FRAME            per frame pair: counters, stamps, annotations; then Z16 depth and BGR colour
    BYE              optional, before the server closes

Every message is a 16-byte little-endian header, JSON metadata (UTF-8), then binary data::

    offset  size  field
    0       4     magic      b"L5FC"
    4       1     version    1
    5       1     kind       1 HELLO, 2 FRAME, 3 BYE
    6       2     reserved   0
    8       4     meta_len   bytes of JSON metadata that follow the header (<= 1 MiB)
    12      4     data_len   bytes of binary data that follow the metadata (<= 64 MiB)

A FRAME's data is the depth image (``H * W`` uint16, little-endian, row-major, in the device's
Z16 units given in HELLO) followed by the colour image (``Hc * Wc * 3`` uint8, BGR). Its metadata
holds ``frame_number``, ``stamp_ns`` (acquisition time, host wall clock), ``depth`` ``[H, W]``,
``color`` ``[Hc, Wc]`` and ``annotations`` (a JSON object passed through to the driver).
Documented in ``docs/virtual-l515.md``.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np
import numpy.typing as npt

from formats.camera import CameraIntrinsics, CameraModel, DepthToColor
from formats.errors import AuscultError
from rig.errors import DeviceError
from rig.l515.frames import CameraIdentity

MAGIC = b"L5FC"
VERSION = 1
HEADER = struct.Struct("<4sBBHII")
HEADER_SIZE = HEADER.size
MAX_META_BYTES = 1 << 20
MAX_DATA_BYTES = 64 << 20


class ChannelProtocolError(DeviceError):
    """Bytes on the frame channel do not follow the protocol (wrong peer, version or corruption)."""


class Kind(IntEnum):
    """Message kinds."""

    HELLO = 1
    FRAME = 2
    BYE = 3


@dataclass(frozen=True, kw_only=True)
class Header:
    """A decoded message header."""

    kind: Kind
    meta_len: int
    data_len: int


@dataclass(frozen=True, kw_only=True)
class Hello:
    """What the server says once per connection: the device and its stream profiles."""

    device: CameraIdentity
    fps: int
    camera: CameraModel
    """Both sensors' intrinsics and the extrinsic; ``depth_scale_m`` = the device's Z16 unit."""


@dataclass(frozen=True, kw_only=True)
class FrameMessage:
    """One frame pair on the wire."""

    frame_number: int
    stamp_ns: int
    depth_z16: npt.NDArray[np.uint16]
    color_bgr: npt.NDArray[np.uint8]
    annotations: dict[str, Any] = field(default_factory=dict)


def encode_header(kind: Kind, meta_len: int, data_len: int) -> bytes:
    """The 16-byte header of a message."""
    if not 0 <= meta_len <= MAX_META_BYTES or not 0 <= data_len <= MAX_DATA_BYTES:
        raise ChannelProtocolError(
            f"message too large: meta {meta_len} B (max {MAX_META_BYTES}), data {data_len} B "
            f"(max {MAX_DATA_BYTES})"
        )
    return HEADER.pack(MAGIC, VERSION, int(kind), 0, meta_len, data_len)


def decode_header(buf: bytes | bytearray | memoryview) -> Header:
    """Parse a 16-byte header, refusing anything that is not this protocol's."""
    if len(buf) != HEADER_SIZE:
        raise ChannelProtocolError(f"header must be {HEADER_SIZE} bytes, got {len(buf)}")
    magic, version, kind, _reserved, meta_len, data_len = HEADER.unpack(bytes(buf))
    if magic != MAGIC:
        raise ChannelProtocolError(
            f"not an L515 frame channel (magic {magic!r}, expected {MAGIC!r}); "
            "check camera.endpoint points at the virtual rig's camera server"
        )
    if version != VERSION:
        raise ChannelProtocolError(
            f"frame channel version {version}, this driver speaks {VERSION}; "
            "run the simulator and the driver from the same auscult version"
        )
    try:
        k = Kind(kind)
    except ValueError as err:
        raise ChannelProtocolError(f"unknown message kind {kind}") from err
    if meta_len > MAX_META_BYTES or data_len > MAX_DATA_BYTES:
        raise ChannelProtocolError(
            f"message too large: meta {meta_len} B, data {data_len} B; the stream is corrupt"
        )
    return Header(kind=k, meta_len=meta_len, data_len=data_len)


def _intrinsics_to_json(i: CameraIntrinsics) -> dict[str, Any]:
    return {
        "width": i.width,
        "height": i.height,
        "fx": i.fx,
        "fy": i.fy,
        "ppx": i.ppx,
        "ppy": i.ppy,
        "model": i.model,
        "coeffs": list(i.coeffs),
    }


def _intrinsics_from_json(d: Any, name: str) -> CameraIntrinsics:
    try:
        coeffs = tuple(float(c) for c in d["coeffs"])
        return CameraIntrinsics(
            width=int(d["width"]),
            height=int(d["height"]),
            fx=float(d["fx"]),
            fy=float(d["fy"]),
            ppx=float(d["ppx"]),
            ppy=float(d["ppy"]),
            model=str(d["model"]),
            coeffs=coeffs,  # type: ignore[arg-type]
        )
    except (KeyError, TypeError, ValueError, AuscultError) as err:
        raise ChannelProtocolError(f"HELLO has malformed {name} intrinsics: {err}") from err


def _json(meta: dict[str, Any]) -> bytes:
    return json.dumps(meta, separators=(",", ":"), allow_nan=False).encode()


def _parse(meta: bytes | bytearray | memoryview, what: str) -> dict[str, Any]:
    try:
        value = json.loads(bytes(meta))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ChannelProtocolError(f"{what} metadata is not JSON: {err}") from err
    if not isinstance(value, dict):
        raise ChannelProtocolError(f"{what} metadata must be a JSON object, got {type(value)}")
    return value


def encode_hello(hello: Hello) -> bytes:
    """A whole HELLO message (header + metadata; it has no data)."""
    dev = hello.device
    meta = _json(
        {
            "device": {
                "name": dev.name,
                "serial": dev.serial,
                "firmware": dev.firmware,
                "product_line": dev.product_line,
            },
            "fps": hello.fps,
            "depth_units_m": hello.camera.depth_scale_m,
            "depth": _intrinsics_to_json(hello.camera.depth),
            "color": _intrinsics_to_json(hello.camera.color),
            "T_color_depth": hello.camera.depth_to_color.T_color_depth.tolist(),
        }
    )
    return encode_header(Kind.HELLO, len(meta), 0) + meta


def decode_hello(meta: bytes | bytearray | memoryview) -> Hello:
    """The HELLO message's metadata as a :class:`Hello`."""
    d = _parse(meta, "HELLO")
    try:
        dev = d["device"]
        units = float(d["depth_units_m"])
        fps = int(d["fps"])
        T = np.asarray(d["T_color_depth"], dtype=np.float64)
        device = CameraIdentity(
            name=str(dev["name"]),
            serial=str(dev["serial"]),
            firmware=str(dev["firmware"]),
            product_line=str(dev["product_line"]),
            backend="virtual",
            depth_units_m=units,
        )
        camera = CameraModel(
            depth=_intrinsics_from_json(d["depth"], "depth"),
            color=_intrinsics_from_json(d["color"], "color"),
            depth_to_color=DepthToColor(T_color_depth=T),
            depth_scale_m=units,
        )
    except ChannelProtocolError:
        raise
    except (KeyError, TypeError, ValueError, AuscultError) as err:
        raise ChannelProtocolError(f"malformed HELLO metadata: {err}") from err
    if not (0.0 < units < 1.0) or not (1 <= fps <= 1000):
        raise ChannelProtocolError(f"HELLO has depth_units_m={units}, fps={fps}: out of range")
    return Hello(device=device, fps=fps, camera=camera)


def encode_frame(frame: FrameMessage) -> list[bytes | memoryview]:
    """A FRAME message as buffers to send in order (the images are not copied)."""
    depth = np.ascontiguousarray(frame.depth_z16, dtype="<u2")
    color = np.ascontiguousarray(frame.color_bgr, dtype=np.uint8)
    if depth.ndim != 2 or color.ndim != 3 or color.shape[2] != 3:
        raise ChannelProtocolError(
            f"frame images must be (H, W) depth and (H, W, 3) colour, got {depth.shape} and "
            f"{color.shape}"
        )
    meta = _json(
        {
            "frame_number": int(frame.frame_number),
            "stamp_ns": int(frame.stamp_ns),
            "depth": list(depth.shape),
            "color": list(color.shape[:2]),
            "annotations": frame.annotations,
        }
    )
    header = encode_header(Kind.FRAME, len(meta), depth.nbytes + color.nbytes)
    return [header + meta, depth.data.cast("B"), color.data.cast("B")]


def decode_frame(
    meta: bytes | bytearray | memoryview, data: bytes | bytearray | memoryview
) -> FrameMessage:
    """A FRAME message from its metadata and data; the images are views on ``data``."""
    d = _parse(meta, "FRAME")
    try:
        number = int(d["frame_number"])
        stamp = int(d["stamp_ns"])
        dh, dw = (int(v) for v in d["depth"])
        ch, cw = (int(v) for v in d["color"])
        annotations = d.get("annotations", {})
    except (KeyError, TypeError, ValueError) as err:
        raise ChannelProtocolError(f"malformed FRAME metadata: {err}") from err
    if min(dh, dw, ch, cw) <= 0 or not isinstance(annotations, dict):
        raise ChannelProtocolError(
            f"FRAME {number}: bad image sizes depth {dh}x{dw}, colour {ch}x{cw} or annotations"
        )
    depth_bytes = dh * dw * 2
    expected = depth_bytes + ch * cw * 3
    if len(data) != expected:
        raise ChannelProtocolError(
            f"FRAME {number}: {len(data)} data bytes, expected {expected} for depth {dw}x{dh} "
            f"and colour {cw}x{ch}"
        )
    buf = memoryview(data)
    depth = np.frombuffer(buf[:depth_bytes], dtype="<u2").reshape(dh, dw)
    color = np.frombuffer(buf[depth_bytes:], dtype=np.uint8).reshape(ch, cw, 3)
    return FrameMessage(
        frame_number=number,
        stamp_ns=stamp,
        depth_z16=depth.astype(np.uint16, copy=False),
        color_bgr=color,
        annotations=annotations,
    )


BYE_MESSAGE = encode_header(Kind.BYE, 0, 0)


@dataclass(frozen=True, kw_only=True)
class Endpoint:
    """A parsed channel address: ``tcp://HOST:PORT`` or ``unix:PATH`` (``unix:///PATH`` too)."""

    scheme: str
    host: str = ""
    port: int = 0
    path: str = ""

    def __str__(self) -> str:
        return f"tcp://{self.host}:{self.port}" if self.scheme == "tcp" else f"unix:{self.path}"


def parse_endpoint(text: str) -> Endpoint:
    """Parse a frame-channel address, naming what is wrong with a bad one."""
    if text.startswith("tcp://"):
        rest = text[len("tcp://") :]
        host, sep, port = rest.rpartition(":")
        if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
            raise ChannelProtocolError(
                f"camera endpoint {text!r} must look like tcp://127.0.0.1:50515"
            )
        return Endpoint(scheme="tcp", host=host.strip("[]"), port=int(port))
    if text.startswith("unix:"):
        path = text[len("unix:") :]
        path = path.removeprefix("//")
        if not path:
            raise ChannelProtocolError(f"camera endpoint {text!r} must look like unix:/run/x.sock")
        return Endpoint(scheme="unix", path=path)
    raise ChannelProtocolError(
        f"camera endpoint {text!r} must start with tcp:// or unix: "
        "(e.g. tcp://127.0.0.1:50515 or unix:/run/auscult/l515.sock)"
    )
