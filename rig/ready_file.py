"""The virtual rig's ready file: where each simulated device listens (a codec on JSON).

``auscult sim up --ready-file PATH`` writes this document, atomically, once every server
accepts connections; :meth:`rig.config.RigConfig.for_virtual_rig` reads it to point the real
drivers at the simulator. It is the contract between the two sides, so it lives here beside the
drivers (which never import the simulator) as plain data with a versioned schema::

    {
      "schema": "auscult-virtual-rig", "schema_version": [1, 0],
      "host": "127.0.0.5", "pids": {"main": 4242, "camera": 4250},
      "started_wall_ns": 1765584000000000000, "config": "/path/sim.toml" | null,
      "tick_hz": 500.0,
      "ur":          {"host", "rtde_port", "dashboard_port", "script_port", "controller_version"},
      "netft":       {"host", "rdt_port", "http_port"},
      "servo":       {"port", "baud_rate", "servo_id"},
      "daq":         {"host", "port", "channel"},
      "stethoscope": {"host", "port", "sample_rate_hz", "chunk_frames"},
      "camera":      {"endpoint", "serial", "depth_resolution", "color_resolution", "fps"},
      "side_channel": {"host", "port"},
      "calibration": {"T_tool0_camera", "T_tool0_stethoscope", "T_tool0_netft": 4x4 lists,
                      "spring_constant_n_per_m", "source", "calibrated_on", "notes"}
    }

Readers refuse a newer major version; a newer minor version only adds keys.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formats.documents import READY_FILE
from formats.errors import AuscultError
from formats.metadata import Calibration
from rig.errors import ConfigError


class ReadyFileError(ConfigError):
    """A ready file is missing, malformed or from a newer simulator."""


@dataclass(frozen=True, kw_only=True)
class UrEndpoint:
    """The simulated controller (RTDE, dashboard and script ports on one address)."""

    host: str
    rtde_port: int
    dashboard_port: int
    script_port: int
    controller_version: str


@dataclass(frozen=True, kw_only=True)
class NetFTEndpoint:
    """RDT over UDP and the calibration page over HTTP."""

    host: str
    rdt_port: int
    http_port: int


@dataclass(frozen=True, kw_only=True)
class ServoEndpoint:
    """The servo's pseudo-terminal (or its symlink)."""

    port: str
    baud_rate: int
    servo_id: int


@dataclass(frozen=True, kw_only=True)
class DaqEndpoint:
    """The DAQ's simulated backend."""

    host: str
    port: int
    channel: int


@dataclass(frozen=True, kw_only=True)
class StethoscopeEndpoint:
    """The stethoscope's simulated audio stream."""

    host: str
    port: int
    sample_rate_hz: int
    chunk_frames: int


@dataclass(frozen=True, kw_only=True)
class CameraEndpoint:
    """The virtual L515's frame channel and the one mode it serves."""

    endpoint: str
    serial: str
    depth_resolution: tuple[int, int]
    color_resolution: tuple[int, int]
    fps: int


@dataclass(frozen=True, kw_only=True)
class SideChannelEndpoint:
    """The JSON-lines side channel (faults, ground truth, state)."""

    host: str
    port: int


@dataclass(frozen=True, kw_only=True)
class ReadyFile:
    """Everything the ready file says."""

    host: str
    pids: dict[str, int]
    started_wall_ns: int
    config: str | None
    tick_hz: float
    ur: UrEndpoint
    netft: NetFTEndpoint
    servo: ServoEndpoint
    daq: DaqEndpoint
    stethoscope: StethoscopeEndpoint
    camera: CameraEndpoint
    side_channel: SideChannelEndpoint
    calibration: Calibration

    def to_dict(self) -> dict[str, Any]:
        """The JSON document."""
        cal = self.calibration
        return {
            **READY_FILE.header(),
            "host": self.host,
            "pids": dict(self.pids),
            "started_wall_ns": self.started_wall_ns,
            "config": self.config,
            "tick_hz": self.tick_hz,
            "ur": vars(self.ur).copy(),
            "netft": vars(self.netft).copy(),
            "servo": vars(self.servo).copy(),
            "daq": vars(self.daq).copy(),
            "stethoscope": vars(self.stethoscope).copy(),
            "camera": {
                **vars(self.camera),
                "depth_resolution": list(self.camera.depth_resolution),
                "color_resolution": list(self.camera.color_resolution),
            },
            "side_channel": vars(self.side_channel).copy(),
            "calibration": {
                "T_tool0_camera": cal.T_tool0_camera.tolist(),
                "T_tool0_stethoscope": cal.T_tool0_stethoscope.tolist(),
                "T_tool0_netft": None if cal.T_tool0_netft is None else cal.T_tool0_netft.tolist(),
                "spring_constant_n_per_m": cal.spring_constant_n_per_m,
                "source": cal.source,
                "calibrated_on": cal.calibrated_on,
                "notes": cal.notes,
            },
        }

    def write(self, path: str | Path) -> Path:
        """Write atomically (a reader sees no file or the whole file, never half of one)."""
        target = Path(path)
        tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2) + "\n", encoding="utf-8")
        tmp.replace(target)
        return target

    @classmethod
    def from_dict(cls, doc: object, *, origin: str = "<ready file>") -> ReadyFile:
        """Parse and validate a ready-file document."""
        r = _Reader(origin)
        d = r.obj(doc, "document")
        READY_FILE.check(
            d,
            where=origin,
            error=ReadyFileError,
            advice="upgrade auscult or the simulator to match",
        )
        pids = r.obj(d.get("pids", {}), "pids")
        cam = r.obj(d.get("camera"), "camera")
        return cls(
            host=r.text(d, "host"),
            pids={str(k): int(v) for k, v in pids.items()},
            started_wall_ns=int(d.get("started_wall_ns", 0)),
            config=None if d.get("config") is None else str(d["config"]),
            tick_hz=float(d.get("tick_hz", 500.0)),
            ur=UrEndpoint(
                host=r.text(r.obj(d.get("ur"), "ur"), "host"),
                rtde_port=r.port(d, "ur", "rtde_port"),
                dashboard_port=r.port(d, "ur", "dashboard_port"),
                script_port=r.port(d, "ur", "script_port"),
                controller_version=str(r.obj(d.get("ur"), "ur").get("controller_version", "")),
            ),
            netft=NetFTEndpoint(
                host=r.text(r.obj(d.get("netft"), "netft"), "host"),
                rdt_port=r.port(d, "netft", "rdt_port"),
                http_port=r.port(d, "netft", "http_port"),
            ),
            servo=ServoEndpoint(
                port=r.text(r.obj(d.get("servo"), "servo"), "port"),
                baud_rate=r.integer(d, "servo", "baud_rate"),
                servo_id=r.integer(d, "servo", "servo_id"),
            ),
            daq=DaqEndpoint(
                host=r.text(r.obj(d.get("daq"), "daq"), "host"),
                port=r.port(d, "daq", "port"),
                channel=r.integer(d, "daq", "channel"),
            ),
            stethoscope=StethoscopeEndpoint(
                host=r.text(r.obj(d.get("stethoscope"), "stethoscope"), "host"),
                port=r.port(d, "stethoscope", "port"),
                sample_rate_hz=r.integer(d, "stethoscope", "sample_rate_hz"),
                chunk_frames=r.integer(d, "stethoscope", "chunk_frames"),
            ),
            camera=CameraEndpoint(
                endpoint=r.text(cam, "endpoint"),
                serial=r.text(cam, "serial"),
                depth_resolution=r.size(cam, "depth_resolution"),
                color_resolution=r.size(cam, "color_resolution"),
                fps=r.integer(d, "camera", "fps"),
            ),
            side_channel=SideChannelEndpoint(
                host=r.text(r.obj(d.get("side_channel"), "side_channel"), "host"),
                port=r.port(d, "side_channel", "port"),
            ),
            calibration=r.calibration(r.obj(d.get("calibration"), "calibration")),
        )

    @classmethod
    def load(cls, path: str | Path) -> ReadyFile:
        """Read a ready file."""
        p = Path(path)
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError as err:
            raise ReadyFileError(
                f"no ready file at {p}: start the virtual rig with `auscult sim up "
                f"--ready-file {p}` and wait until it prints its endpoints"
            ) from err
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ReadyFileError(f"cannot read the ready file {p}: {err}") from err
        return cls.from_dict(doc, origin=str(p))


class _Reader:
    """Typed access with errors that name the file and the key."""

    def __init__(self, origin: str) -> None:
        self.origin = origin

    def fail(self, where: str, what: str) -> ReadyFileError:
        return ReadyFileError(f"{self.origin}: {where} {what}; was it written by auscult sim up?")

    def obj(self, value: object, where: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(where, "must be a JSON object")
        return value

    def text(self, obj: dict[str, Any], key: str) -> str:
        value = obj.get(key)
        if not isinstance(value, str) or not value:
            raise self.fail(key, f"must be a non-empty string, got {value!r}")
        return value

    def integer(self, doc: dict[str, Any], table: str, key: str) -> int:
        value = self.obj(doc.get(table), table).get(key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(f"{table}.{key}", f"must be an integer, got {value!r}")
        return value

    def port(self, doc: dict[str, Any], table: str, key: str) -> int:
        value = self.integer(doc, table, key)
        if not 1 <= value <= 65535:
            raise self.fail(f"{table}.{key}", f"must be a port in [1, 65535], got {value}")
        return value

    def size(self, obj: dict[str, Any], key: str) -> tuple[int, int]:
        value = obj.get(key)
        if not (
            isinstance(value, list) and len(value) == 2 and all(isinstance(v, int) for v in value)
        ):
            raise self.fail(f"camera.{key}", f"must be [width, height], got {value!r}")
        return (int(value[0]), int(value[1]))

    def calibration(self, cal: dict[str, Any]) -> Calibration:
        try:
            netft = cal.get("T_tool0_netft")
            return Calibration(
                T_tool0_camera=np.asarray(cal["T_tool0_camera"], dtype=np.float64),
                T_tool0_stethoscope=np.asarray(cal["T_tool0_stethoscope"], dtype=np.float64),
                T_tool0_netft=None if netft is None else np.asarray(netft, dtype=np.float64),
                spring_constant_n_per_m=float(cal.get("spring_constant_n_per_m", 900.0)),
                source=str(cal.get("source", "cad")),
                calibrated_on=str(cal.get("calibrated_on", "")),
                notes=str(cal.get("notes", "")),
            )
        except (KeyError, TypeError, ValueError, AuscultError) as err:
            raise self.fail("calibration", f"is invalid ({err})") from err
