"""``auscult evaluate SESSION``: accuracy of the processed outputs against the ground truth.

Only simulated sessions (or phantoms with a ``ground_truth.json``) have a truth to compare with.
Reads ``processed/registration.json`` and ``surface.ply``, the session's views (for which targets
each view saw) and the ground truth; prints the measures of :mod:`processing.evaluation` and
writes ``processed/evaluation.json``. Each evaluated stage adds its section to
:data:`SECTIONS` (the landing stage adds ``landing``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path  # noqa: TC003 - typer reads the annotations at run time
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import open3d as o3d
import typer
from rich.table import Table

from auscult import __version__
from auscult.commands.evaluate_landing import landing_section
from auscult.console import console
from formats.session_folder import EVALUATION_FILE
from processing.errors import ProcessingError
from processing.evaluation import (
    PAPER_TARGETS,
    RegistrationEvaluation,
    Truth,
    evaluate_registration,
    evaluation_document,
)
from processing.registration_record import read_registration
from processing.session_views import load_scan_session
from processing.stage_registration import processed_dir
from processing.staged_files import StagedFiles

if TYPE_CHECKING:
    from collections.abc import Callable

    from simulator.ground_truth import GroundTruth


@dataclass(frozen=True, kw_only=True)
class EvaluationInput:
    """What every section's evaluator may use."""

    session: Path
    processed: Path
    ground_truth: GroundTruth
    truth: Truth


SECTIONS: dict[str, Callable[[EvaluationInput], dict[str, Any]]] = {}
"""Section name -> evaluator returning its JSON object (and printing its table)."""


def truth_of(gt: GroundTruth, directory: Path) -> Truth:
    """The processing-side :class:`Truth` of a simulator ground truth."""
    from simulator.ground_truth import GroundTruthError, load_true_surface  # noqa: PLC0415

    vertices, triangles = None, None
    if gt.surface is not None:
        try:
            vertices, triangles = load_true_surface(gt, directory)
        except GroundTruthError as err:
            raise ProcessingError(f"{err}; cloud-to-surface distances need it") from err
    field = gt.breathing_field() if gt.breathing is not None else None
    return Truth(
        T_tool0_camera=gt.T_tool0_camera,
        targets={s.name: s.position for s in gt.sites},
        target_normals={s.name: s.normal for s in gt.sites},
        surface_vertices=vertices,
        surface_triangles=triangles,
        displacement=None if field is None else field.displacement,
    )


def _fmt(x: float, digits: int = 2) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def print_registration_evaluation(ev: RegistrationEvaluation, mode: str) -> None:
    """Tables of the registration measures."""
    views = Table(title=f"camera pose error ({mode})", title_justify="left")
    for col in ("view", "label", "mm", "deg", "kinematic mm", "kinematic deg"):
        views.add_column(col, justify="left" if col == "label" else "right")
    for v in ev.views:
        views.add_row(
            str(v.index),
            v.label,
            _fmt(v.translation_mm),
            _fmt(v.rotation_deg, 3),
            _fmt(v.kinematic_translation_mm),
            _fmt(v.kinematic_rotation_deg, 3),
        )
    console.print(views)
    targets = Table(title=f"surface targets (breathing: {ev.breathing})", title_justify="left")
    for col in ("target", "3-D mm", "tangential mm", "normal mm", "views"):
        targets.add_column(col, justify="left" if col == "target" else "right")
    for t in ev.targets:
        targets.add_row(
            t.name, _fmt(t.error_mm), _fmt(t.tangential_mm), _fmt(t.normal_mm), str(t.views)
        )
    console.print(targets)
    t_mm, r_deg = ev.mean_pose_error
    console.print(
        f"mean pose error {_fmt(t_mm)} mm / {_fmt(r_deg, 3)} deg; mean target error "
        f"{_fmt(ev.mean_target_error_mm)} mm",
        highlight=False,
    )
    for name, d in (("views' clouds", ev.cloud_to_surface), ("merged cloud", ev.merged_to_surface)):
        if d is not None:
            console.print(
                f"{name} to true surface: mean {_fmt(d.mean_mm)} mm, p95 {_fmt(d.p95_mm)} mm "
                f"({d.body_share:.0%} of {d.points} points on the body)",
                highlight=False,
            )
    for note in ev.notes:
        console.print(f"note: {note}", highlight=False)


def _registration_section(inp: EvaluationInput) -> dict[str, Any]:
    record = read_registration(inp.processed)
    session = load_scan_session(inp.session)
    if record.session_sha256 != session.sha256:
        raise ProcessingError(
            f"{inp.processed / 'registration.json'} was made from another session.mcap "
            "(SHA-256 differs); run auscult process SESSION --stage registration again"
        )
    by_index = {v.index: v for v in record.views}
    views = [v for v in session.views if v.index in by_index]
    poses = [by_index[v.index].T_base_camera for v in views]
    kinematic = [by_index[v.index].T_base_camera_kinematic for v in views]
    surface_points = None
    if record.surface_file is not None and (inp.processed / record.surface_file).is_file():
        pcd = o3d.io.read_point_cloud(inp.processed / record.surface_file)
        surface_points = np.asarray(pcd.points, dtype=np.float64)
    ev = evaluate_registration(
        views, poses, inp.truth, kinematic_poses=kinematic, surface_points=surface_points
    )
    print_registration_evaluation(ev, record.mode)
    return {"mode": record.mode, "targets_used": list(PAPER_TARGETS), **ev.as_dict()}


SECTIONS["registration"] = _registration_section
SECTIONS["landing"] = landing_section


def register(app: typer.Typer) -> None:
    """Add ``evaluate`` to the root app."""
    app.command("evaluate")(evaluate_command)


def evaluate_command(
    session: Annotated[
        Path,
        typer.Argument(help="A processed simulated session folder.", show_default=False),
    ],
) -> None:
    """Measure the processed outputs against the session's ground_truth.json.

    Writes SESSION/processed/evaluation.json. Example: auscult evaluate sessions/sim-scan-s3
    """
    from simulator.ground_truth import GroundTruthError, load_ground_truth  # noqa: PLC0415

    directory = session.parent if session.is_file() else session
    try:
        gt = load_ground_truth(directory)
    except GroundTruthError as err:
        raise ProcessingError(str(err)) from err
    out = processed_dir(directory)
    inp = EvaluationInput(
        session=directory, processed=out, ground_truth=gt, truth=truth_of(gt, directory)
    )
    sections: dict[str, dict[str, Any]] = {}
    for name, run in SECTIONS.items():
        if name == "registration":
            sections[name] = run(inp)  # every later stage builds on it: its absence is an error
            continue
        try:
            sections[name] = run(inp)
        except ProcessingError as err:  # that stage has not been run (yet): say so, go on
            console.print(f"{name}: skipped ({err})", highlight=False)
            sections[name] = {"skipped": str(err)}
    record = read_registration(out)
    doc = evaluation_document(
        sections, session_sha256=record.session_sha256, software_version=__version__
    )
    with StagedFiles(out) as staged:
        staged.write_json(EVALUATION_FILE, doc)
        staged.commit()
    console.print(f"wrote {out / EVALUATION_FILE}", highlight=False)
