"""The rig config: one TOML file describing a rig's devices, its calibration and its safety limits.

``rig.toml`` (every option with its default and meaning: ``examples/rig.toml``)::

    name = "aist-rig-1"
    [ur]           host = "192.168.1.10", speeds...           -> rig.ur.config.UrConfig
    [camera]       serial, resolutions, fps...                -> rig.l515.config.L515Config
    [netft]        host...                                    -> rig.netft.config.NetFTConfig
    [servo]        port = "/dev/ttyUSB0"...      -> rig.mightyzap.config.MightyZapConfig
    [daq]          backend, device_serial...     -> rig.daq.config.DaqConfig
    [stethoscope]  device...                     -> rig.stethoscope.config.StethoscopeConfig
    [calibration]  T_tool0_camera, T_tool0_stethoscope, T_tool0_netft, spring constant
    [safety]       force ceiling, workspace box, speed limits -> SafetyLimits

Transforms are UR pose vectors ``[x, y, z, rx, ry, rz]`` (metres, axis-angle radians) or 4x4
matrices (rows). Every table refuses unknown keys by name and every value is range-checked
where it is built, so a bad file fails at load time with one line naming the key.

A virtual rig is the same config with the devices pointed at ``auscult sim up``'s endpoints
(:meth:`RigConfig.for_virtual_rig`): UR host, camera backend ``virtual`` and its channel, F/T
host and ports, the servo's pseudo-terminal, the DAQ's and stethoscope's ``virtual`` backends.
Nothing else differs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any, Final

import numpy as np

from formats.config import ConfigTable, load_config, parse_transform
from formats.geometry import pose_vector_to_matrix
from formats.metadata import CALIBRATION_SOURCES, Calibration
from rig.daq.config import DaqConfig
from rig.errors import ConfigError
from rig.l515.config import L515Config
from rig.mightyzap.config import MightyZapConfig
from rig.netft.config import NetFTConfig
from rig.ready_file import ReadyFile
from rig.stethoscope.config import StethoscopeConfig
from rig.ur.config import UrConfig

if TYPE_CHECKING:
    from collections.abc import Mapping
    from pathlib import Path

CAD_CALIBRATION: Final = Calibration(
    T_tool0_camera=pose_vector_to_matrix([0.0, 0.06, 0.04, 0.0, 0.0, math.pi / 2]),
    T_tool0_stethoscope=pose_vector_to_matrix([0.0, 0.0, 0.18, 0.0, 0.0, 0.0]),
    T_tool0_netft=pose_vector_to_matrix([0.0, 0.0, 0.01, 0.0, 0.0, 0.0]),
    spring_constant_n_per_m=900.0,
    source="cad",
)
"""The mounting from the drawings (the virtual rig's nominal mounting has the same values)."""

_TRANSFORMS: Final = ("T_tool0_camera", "T_tool0_stethoscope", "T_tool0_netft")


_SAFETY: Final = ConfigTable("safety")
_CALIBRATION: Final = ConfigTable("calibration")
_RIG: Final = ConfigTable("")


def _xyz(name: str, value: object) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise ConfigError(f"safety.{name} = {value!r} must be [x, y, z] in metres")
    for v in value:
        _SAFETY.check_range(name, v, -5.0, 5.0)
    return (float(value[0]), float(value[1]), float(value[2]))


@dataclass(frozen=True, kw_only=True)
class SafetyLimits:
    """Hard limits that replay and the recorder enforce on top of the robot's own (``[safety]``).

    Positions are of the stethoscope's contact point (and of the camera) in ``base``.
    """

    force_ceiling_n: float = 20.0
    """Contact force (F/T) above which motion stops and the tool retracts."""
    max_site_force_n: float = 15.0
    """Largest contact force a clinician may approve for a site (the paper's highest test)."""
    max_spring_compression_m: float = 0.025
    """Spring compression beyond which the loop stops (the guide bottoms out at 30 mm)."""
    workspace_min_m: tuple[float, float, float] = (-0.45, -0.90, -0.12)
    workspace_max_m: tuple[float, float, float] = (0.45, -0.15, 0.70)
    """The box (``base``) the tool must stay inside: above the bed, in front of the robot."""
    max_linear_speed_m_s: float = 0.15
    """TCP speed limit anywhere (below the driver's cap ``ur.max_linear_speed_m_s``)."""
    near_body_distance_m: float = 0.05
    """Within this of the body surface the slower limit below applies."""
    near_body_speed_m_s: float = 0.02
    """TCP speed limit near the body (contact descents)."""
    stale_after_s: float = 0.1
    """A sensor whose newest sample is older than this is stale: the monitors stop the robot."""
    subject_moved_rms_m: float = 0.005
    """Preflight: RMS distance between a fresh depth frame and the scanned surface above which
    the subject is taken to have moved since the scan."""

    def __post_init__(self) -> None:
        _SAFETY.check_range("force_ceiling_n", self.force_ceiling_n, 0.5, 100.0)
        _SAFETY.check_range("max_site_force_n", self.max_site_force_n, 0.1, self.force_ceiling_n)
        _SAFETY.check_range("max_spring_compression_m", self.max_spring_compression_m, 0.001, 0.03)
        lo = _xyz("workspace_min_m", self.workspace_min_m)
        hi = _xyz("workspace_max_m", self.workspace_max_m)
        if not all(a < b for a, b in zip(lo, hi, strict=True)):
            raise ConfigError(
                f"safety.workspace_min_m {list(lo)} must be below workspace_max_m {list(hi)} "
                "on every axis"
            )
        object.__setattr__(self, "workspace_min_m", lo)
        object.__setattr__(self, "workspace_max_m", hi)
        _SAFETY.check_range("max_linear_speed_m_s", self.max_linear_speed_m_s, 0.001, 1.0)
        _SAFETY.check_range("near_body_distance_m", self.near_body_distance_m, 0.0, 0.5)
        _SAFETY.check_range(
            "near_body_speed_m_s", self.near_body_speed_m_s, 0.001, self.max_linear_speed_m_s
        )
        _SAFETY.check_range("stale_after_s", self.stale_after_s, 0.001, 10.0)
        _SAFETY.check_range("subject_moved_rms_m", self.subject_moved_rms_m, 0.0005, 0.1)

    def in_workspace(self, point_m: Any) -> bool:
        """Whether a point (3,) in ``base`` lies inside the workspace box."""
        p = np.asarray(point_m, dtype=np.float64).reshape(3)
        return bool(np.all(p >= self.workspace_min_m) and np.all(p <= self.workspace_max_m))

    @classmethod
    def from_toml(cls, table: Mapping[str, Any]) -> SafetyLimits:
        """Build from the ``[safety]`` table; unknown keys are refused by name."""
        _SAFETY.refuse_unknown(table, (f.name for f in fields(cls)))
        values = dict(table)
        for key in ("workspace_min_m", "workspace_max_m"):
            if key in values:
                values[key] = _xyz(key, values[key])
        return cls(**values)


def calibration_from_toml(table: Mapping[str, Any]) -> Calibration:
    """The ``[calibration]`` table as a session :class:`~formats.metadata.Calibration`."""
    _CALIBRATION.refuse_unknown(
        table, {*_TRANSFORMS, "spring_constant_n_per_m", "source", "calibrated_on", "notes"}
    )
    missing = [k for k in ("T_tool0_camera", "T_tool0_stethoscope") if k not in table]
    if missing:
        raise ConfigError(
            f"calibration needs {missing}: the camera's depth optical frame and the stethoscope's "
            "contact point in tool0 (from CAD, or from auscult calibrate hand-eye)"
        )
    source = str(table.get("source", "cad"))
    if source not in CALIBRATION_SOURCES:
        raise ConfigError(f"calibration.source = {source!r} must be one of {CALIBRATION_SOURCES}")
    spring = table.get("spring_constant_n_per_m", 900.0)
    _CALIBRATION.check_range("spring_constant_n_per_m", spring, 10.0, 100_000.0)
    netft = table.get("T_tool0_netft")
    return Calibration(
        T_tool0_camera=parse_transform(table["T_tool0_camera"], "calibration.T_tool0_camera"),
        T_tool0_stethoscope=parse_transform(
            table["T_tool0_stethoscope"], "calibration.T_tool0_stethoscope"
        ),
        T_tool0_netft=None
        if netft is None
        else parse_transform(netft, "calibration.T_tool0_netft"),
        spring_constant_n_per_m=float(spring),
        source=source,
        calibrated_on=str(table.get("calibrated_on", "")),
        notes=str(table.get("notes", "")),
    )


_DEVICE_TABLES: Final[dict[str, Any]] = {
    "ur": UrConfig,
    "camera": L515Config,
    "netft": NetFTConfig,
    "servo": MightyZapConfig,
    "daq": DaqConfig,
    "stethoscope": StethoscopeConfig,
}
"""Table name -> device config class (each has ``from_toml``)."""


def _devices(doc: Mapping[str, Any], calibration: Calibration) -> dict[str, Any]:
    """The device configs of the tables present (the DAQ's spring rate from the calibration)."""
    out: dict[str, Any] = {}
    spring = calibration.spring_constant_n_per_m / 1000.0
    for name, config_cls in _DEVICE_TABLES.items():
        if name in doc:
            table = dict(doc[name])
            if name == "daq":
                table.setdefault("spring_rate_n_per_mm", spring)
            out[name] = config_cls.from_toml(table)
    out.setdefault("daq", DaqConfig(spring_rate_n_per_mm=spring))
    return out


@dataclass(frozen=True, kw_only=True)
class RigConfig:
    """A whole rig: devices, calibration and safety limits."""

    name: str = "rig"
    ur: UrConfig
    camera: L515Config = field(default_factory=L515Config)
    netft: NetFTConfig = field(default_factory=NetFTConfig)
    servo: MightyZapConfig = field(default_factory=MightyZapConfig)
    daq: DaqConfig = field(default_factory=DaqConfig)
    stethoscope: StethoscopeConfig = field(default_factory=StethoscopeConfig)
    calibration: Calibration = field(default_factory=lambda: CAD_CALIBRATION)
    safety: SafetyLimits = field(default_factory=SafetyLimits)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ConfigError(f"name = {self.name!r} must name the rig (recorded in sessions)")
        daq_spring = self.daq.spring_rate_n_per_mm * 1000.0
        if abs(daq_spring - self.calibration.spring_constant_n_per_m) > 1e-6:
            raise ConfigError(
                f"daq.spring_rate_n_per_mm ({self.daq.spring_rate_n_per_mm} N/mm) disagrees with "
                f"calibration.spring_constant_n_per_m ({self.calibration.spring_constant_n_per_m}"
                " N/m); set the spring constant once, in [calibration]"
            )
        if self.safety.max_linear_speed_m_s > self.ur.max_linear_speed_m_s:
            raise ConfigError(
                f"safety.max_linear_speed_m_s ({self.safety.max_linear_speed_m_s}) is above the "
                f"driver's cap ur.max_linear_speed_m_s ({self.ur.max_linear_speed_m_s}); lower it"
            )

    @classmethod
    def from_toml(cls, doc: Mapping[str, Any]) -> RigConfig:
        """Build from a parsed ``rig.toml``; unknown keys and tables are refused by name."""
        _RIG.refuse_unknown(doc, {"name", "calibration", "safety", *_DEVICE_TABLES})
        if "ur" not in doc:
            raise ConfigError("the rig config needs a [ur] table with the robot's host")
        _RIG.require_tables(doc, ("calibration", "safety", *_DEVICE_TABLES))
        calibration = (
            calibration_from_toml(doc["calibration"]) if "calibration" in doc else CAD_CALIBRATION
        )
        values: dict[str, Any] = {"calibration": calibration, **_devices(doc, calibration)}
        if "name" in doc:
            values["name"] = doc["name"]
        if "safety" in doc:
            values["safety"] = SafetyLimits.from_toml(doc["safety"])
        return cls(**values)

    @classmethod
    def load(cls, path: str | Path) -> RigConfig:
        """Read a ``rig.toml``; every error names the file."""
        return load_config(
            path,
            cls.from_toml,
            what="rig config",
            hint="start from examples/rig.toml (or use --rig sim for the virtual rig)",
        )

    def with_endpoints(self, ready: ReadyFile) -> RigConfig:
        """The same rig with every device pointed at a virtual rig's endpoints (nothing else).

        Raises
        ------
        ConfigError
            When the virtual camera does not serve the resolutions or rate this config asks
            for (start ``auscult sim up`` with a matching ``[camera]`` table).

        """
        cam = ready.camera
        if (self.camera.depth_resolution, self.camera.color_resolution, self.camera.fps) != (
            cam.depth_resolution,
            cam.color_resolution,
            cam.fps,
        ):
            raise ConfigError(
                f"the virtual L515 serves depth {list(cam.depth_resolution)}, colour "
                f"{list(cam.color_resolution)} at {cam.fps} fps, the rig config asks depth "
                f"{list(self.camera.depth_resolution)}, colour "
                f"{list(self.camera.color_resolution)} at {self.camera.fps} fps; set the same "
                "modes in sim.toml [camera] or in the rig config"
            )
        return replace(
            self,
            ur=replace(self.ur, host=ready.ur.host),
            camera=replace(
                self.camera, backend="virtual", endpoint=cam.endpoint, serial=cam.serial
            ),
            netft=replace(
                self.netft,
                host=ready.netft.host,
                rdt_port=ready.netft.rdt_port,
                http_port=ready.netft.http_port,
            ),
            servo=replace(
                self.servo,
                port=ready.servo.port,
                baud_rate=ready.servo.baud_rate,
                servo_id=ready.servo.servo_id,
            ),
            daq=replace(
                self.daq,
                backend="virtual",
                host=ready.daq.host,
                port=ready.daq.port,
                channel=ready.daq.channel,
            ),
            stethoscope=replace(
                self.stethoscope,
                backend="virtual",
                host=ready.stethoscope.host,
                port=ready.stethoscope.port,
                sample_rate_hz=ready.stethoscope.sample_rate_hz,
                chunk_frames=ready.stethoscope.chunk_frames,
            ),
        )

    @classmethod
    def for_virtual_rig(
        cls, ready_file: str | Path | ReadyFile, template: RigConfig | None = None
    ) -> RigConfig:
        """The rig config of a running ``auscult sim up``, from its ready file.

        Parameters
        ----------
        ready_file : path or ReadyFile
            What ``auscult sim up --ready-file`` wrote.
        template : RigConfig, optional
            A rig config to take everything but the endpoints from (speeds, safety limits,
            calibration, e.g. a hand-eye result). Without one: the defaults, the virtual rig's
            name, and the nominal calibration the ready file states.

        """
        ready = ready_file if isinstance(ready_file, ReadyFile) else ReadyFile.load(ready_file)
        if template is None:
            cam = ready.camera
            template = cls(
                name=f"virtual-rig-{ready.host}",
                ur=UrConfig(host=ready.ur.host),
                camera=L515Config(
                    backend="virtual",
                    endpoint=cam.endpoint,
                    depth_resolution=cam.depth_resolution,
                    color_resolution=cam.color_resolution,
                    fps=cam.fps,
                ),
                daq=DaqConfig(
                    backend="virtual",
                    spring_rate_n_per_mm=ready.calibration.spring_constant_n_per_m / 1000.0,
                ),
                calibration=ready.calibration,
            )
        return template.with_endpoints(ready)
