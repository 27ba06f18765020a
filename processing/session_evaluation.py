"""``auscult evaluate SESSION``'s work: the processed outputs measured against the ground truth.

Only simulated sessions (or phantoms with a ``ground_truth.json``) have a truth to compare with;
the caller states it in processing's terms (:class:`SessionTruth`), so this module never needs
to know where the truth came from. Reads ``processed/registration.json`` and ``surface.ply``, the
session's views (for which targets each view saw) and, if the landing stage has run,
``processed/targets.json``; writes ``processed/evaluation.json`` with one section per stage.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import open3d as o3d

from formats.session_folder import EVALUATION_FILE, TARGETS_FILE
from formats.targets import TargetsError, load_targets
from processing.errors import ProcessingError
from processing.evaluation import (
    PAPER_TARGETS,
    RegistrationEvaluation,
    Truth,
    evaluate_registration,
    evaluation_document,
)
from processing.landing.evaluation import LandingEvaluation, evaluate_landing
from processing.registration.record import read_registration
from processing.registration.stage import processed_dir
from processing.session_views import load_scan_session
from processing.staged_files import StagedFiles

if TYPE_CHECKING:
    from pathlib import Path

    import numpy.typing as npt

    from formats.sitemap import BodyFrame


@dataclass(frozen=True, kw_only=True)
class LandingTruth:
    """The true sites (position, outward normal), landmarks and body frame, in ``base``."""

    sites: dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]
    """The map applied to the true landmarks: the best the pipeline can reach."""
    landmarks: dict[str, npt.NDArray[np.float64]]
    frame: BodyFrame
    acoustic_sites: dict[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] | None = None
    """Where each sound is truly heard (ground truth 1.1), or ``None`` when not known. The error
    to these is the clinical error: the pipeline's error plus the map's own."""


@dataclass(frozen=True, kw_only=True)
class SessionTruth:
    """Everything a session's evaluation compares against."""

    registration: Truth
    landing: LandingTruth


@dataclass(frozen=True, kw_only=True)
class SessionEvaluation:
    """The measures of every evaluated stage, and where they were written."""

    mode: str
    registration: RegistrationEvaluation
    landing: LandingEvaluation | None
    """``None`` when the landing stage has not run (``landing_skipped`` says why)."""
    acoustic: LandingEvaluation | None
    """The same targets against the acoustic sites, when the truth has them."""
    landing_skipped: str | None
    path: Path


def _registration(session: Path, processed: Path, truth: Truth) -> tuple[str, Any]:
    record = read_registration(processed)
    scan = load_scan_session(session)
    if record.session_sha256 != scan.sha256:
        raise ProcessingError(
            f"{processed / 'registration.json'} was made from another session.mcap "
            "(SHA-256 differs); run auscult process SESSION --stage registration again"
        )
    by_index = {v.index: v for v in record.views}
    views = [v for v in scan.views if v.index in by_index]
    poses = [by_index[v.index].T_base_camera for v in views]
    kinematic = [by_index[v.index].T_base_camera_kinematic for v in views]
    surface_points = None
    if record.surface_file is not None and (processed / record.surface_file).is_file():
        pcd = o3d.io.read_point_cloud(processed / record.surface_file)
        surface_points = np.asarray(pcd.points, dtype=np.float64)
    ev = evaluate_registration(
        views, poses, truth, kinematic_poses=kinematic, surface_points=surface_points
    )
    return record.mode, ev


def _landing(
    processed: Path, truth: LandingTruth
) -> tuple[LandingEvaluation, LandingEvaluation | None]:
    """The landing error to the map's sites and, when known, to the acoustic sites."""
    try:
        targets = load_targets(processed / TARGETS_FILE)
    except TargetsError as err:
        raise ProcessingError(f"{err}; run auscult process SESSION first") from err
    pipeline, clinical = (
        None
        if sites is None
        else evaluate_landing(
            targets, true_sites=sites, true_landmarks=truth.landmarks, true_frame=truth.frame
        )
        for sites in (truth.sites, truth.acoustic_sites)
    )
    assert pipeline is not None  # the map's sites are always given
    return pipeline, clinical


def evaluate_session(
    session: Path, truth: SessionTruth, *, software_version: str
) -> SessionEvaluation:
    """Evaluate every stage that has run and write ``processed/evaluation.json``.

    The registration section is required (every later stage builds on it); a later stage that
    has not been run is recorded as skipped, with the reason.
    """
    processed = processed_dir(session)
    mode, registration = _registration(session, processed, truth.registration)
    sections: dict[str, dict[str, Any]] = {
        "registration": {
            "mode": mode,
            "targets_used": list(PAPER_TARGETS),
            **registration.as_dict(),
        }
    }
    landing: LandingEvaluation | None = None
    acoustic: LandingEvaluation | None = None
    skipped: str | None = None
    try:
        landing, acoustic = _landing(processed, truth.landing)
        sections["landing"] = landing.as_dict()
        if acoustic is not None:
            sections["landing"]["acoustic"] = {
                k: v
                for k, v in acoustic.as_dict().items()
                if k in ("sites", "mean_error_mm", "coverage")
            }
    except ProcessingError as err:  # that stage has not been run (yet): say so, go on
        skipped = str(err)
        sections["landing"] = {"skipped": skipped}
    record = read_registration(processed)
    doc = evaluation_document(
        sections, session_sha256=record.session_sha256, software_version=software_version
    )
    with StagedFiles(processed) as staged:
        staged.write_json(EVALUATION_FILE, doc)
        staged.commit()
    return SessionEvaluation(
        mode=mode,
        registration=registration,
        landing=landing,
        acoustic=acoustic,
        landing_skipped=skipped,
        path=processed / EVALUATION_FILE,
    )
