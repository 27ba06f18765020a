"""The world a sample session is recorded in, built exactly as ``auscult sim up`` builds it.

``build_scenario(config)`` takes the virtual rig's ``SimConfig`` and makes the same patient
(``simulator.world.patient.build_patient``: body, seeded placement, breathing, ground truth),
the same mounting (``simulator.world.mounting.build_mounting``: nominal calibration and the true
camera off by the configured error) and the same camera unit
(``simulator.world.camera_process.camera_model_of``) as the live world. So a sample session and
a live rig started from the same ``sim.toml`` describe one world; only the recorder differs.

:func:`configure` applies the command line's choices (body, sex, seed, resolutions, breathing,
hand-eye error) to a ``SimConfig``. The seed chooses the *patient* (body and placement); the rig
(camera unit, mounting error) stays as configured, as it would across a real rig's sessions.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from simulator.calibration_routine import BoardOnBed, board_on_bed, check_board_clear
from simulator.errors import SimulationError
from simulator.sample_session.spec import Routine
from simulator.world.camera_process import camera_model_of, camera_simulator
from simulator.world.mounting import Mounting, build_mounting
from simulator.world.patient import Patient, build_patient

if TYPE_CHECKING:
    from formats.camera import CameraModel
    from simulator.config import SimConfig
    from simulator.l515.simulator import L515Simulator


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """One virtual rig with its patient, as the live world has them.

    Attributes
    ----------
    config : SimConfig
        The virtual rig's configuration.
    patient : Patient
        The placed body and its ground truth.
    mounting : Mounting
        Nominal calibration (what the session carries) and the true camera transform.
    camera : CameraModel
        The virtual L515 unit's factory calibration (depth in its 0.25 mm Z16 unit).
    board : BoardOnBed or None
        The calibration board, for the hand-eye routine.

    """

    config: SimConfig
    patient: Patient
    mounting: Mounting
    camera: CameraModel
    board: BoardOnBed | None = None

    def camera_simulator(self) -> L515Simulator:
        """The configured virtual L515 looking at the scene (and the board, if any)."""
        quads = () if self.board is None else (self.board.quad,)
        return camera_simulator(
            self.config.camera, self.camera, self.patient.placed.scene, quads=quads
        )


def parse_resolution(value: str | None, option: str) -> tuple[int, int] | None:
    """``"WIDTHxHEIGHT"`` as ``(width, height)``; ``None`` stays ``None`` (the configured mode).

    ``option`` names the command-line option in the error, so the user knows what to fix.
    """
    if value is None:
        return None
    try:
        width, height = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise SimulationError(f"{option} {value!r} must be WIDTHxHEIGHT, e.g. 640x480") from None
    return (width, height)


def configure(
    config: SimConfig,
    *,
    body: str | None = None,
    sex: str | None = None,
    seed: int | None = None,
    breathing: bool | None = None,
    depth_resolution: tuple[int, int] | None = None,
    color_resolution: tuple[int, int] | None = None,
    camera_error_mm: float | None = None,
    camera_error_deg: float | None = None,
    skin_tone: int | None = None,
    markers: str | None = None,
    distractors: int | None = None,
    robot_error: bool | None = None,
) -> SimConfig:
    """``config`` with the given choices applied (``None`` keeps the configured value).

    ``seed`` seeds the body (dimensions, features, skin, distractors) and its placement on the
    bed, not the robot: one rig keeps its arm (``[ur] robot_error_seed``) from patient to
    patient, as its hand-eye calibration assumes. ``skin_tone`` is a Fitzpatrick type, 0 to draw
    it from the seed.
    """
    body_values = _given(
        source=body,
        sex=None if sex is None else {"m": "male", "f": "female"}.get(sex.lower(), sex.lower()),
        seed=seed,
        placement_seed=seed,
        breathing=breathing,
        skin_tone=skin_tone,
        markers=markers,
        distractors=distractors,
    )
    cam_values = _given(
        depth_resolution=None if depth_resolution is None else tuple(depth_resolution),
        color_resolution=None if color_resolution is None else tuple(color_resolution),
    )
    cal_values = _given(camera_error_mm=camera_error_mm, camera_error_deg=camera_error_deg)
    return replace(
        config,
        body=replace(config.body, **body_values),  # type: ignore[arg-type]
        camera=replace(config.camera, **cam_values),  # type: ignore[arg-type]
        calibration=replace(config.calibration, **cal_values),  # type: ignore[arg-type]
        ur=replace(config.ur, **_given(robot_error=robot_error)),  # type: ignore[arg-type]
    )


def _given(**values: object) -> dict[str, object]:
    """The values that were given (``None``: keep the configured one)."""
    return {k: v for k, v in values.items() if v is not None}


def build_scenario(
    config: SimConfig, *, routine: Routine = Routine.SCAN, patient: Patient | None = None
) -> Scenario:
    """The world of ``config`` (the hand-eye routine adds the board beside the patient).

    ``patient`` reuses an already built patient of the same ``[body]`` table (tests).
    """
    patient = patient or build_patient(config.body)
    mounting = build_mounting(
        config.calibration, spring_rate_n_per_mm=config.endeffector.spring_rate_n_per_mm
    )
    board = None
    if routine is Routine.HAND_EYE:
        board = board_on_bed(patient.placed.layout.bed_top_z_m)
        check_board_clear(board, patient.placed.body_mesh.vertices)
    return Scenario(
        config=config,
        patient=patient,
        mounting=mounting,
        camera=camera_model_of(config.camera),
        board=board,
    )
