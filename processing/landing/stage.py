"""The landing stage of ``auscult process``: registration's outputs in, targets out.

``land_session(SESSION)`` reads ``processed/registration.json`` (the registered pose of every
view) and ``processed/surface.ply`` (the merged cloud), loads the scan views from
``session.mcap`` (or takes the ones the registration stage already loaded in the same run),
runs :func:`processing.landing.run.land` and writes, all-or-nothing
(:class:`processing.staged_files.StagedFiles`):

* ``processed/landmarks.json`` — every candidate, the fused landmarks, review reasons;
* ``processed/overlay_<view>.png`` — each colour view with landmarks, midline and sites;
* ``processed/targets.json`` — the sites (``formats.targets``), last, so that a reader who sees
  it sees the rest.

**Re-running.** ``targets.json`` records its inputs: the SHA-256 of ``session.mcap``,
``registration.json`` and ``surface.ply``, and a digest of the landing parameters (map content,
selected sites, detector, software version). If all are unchanged the stage is *up to date* and
writes nothing unless ``force``. The recorded ``session.mcap`` is only ever read.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import open3d as o3d

from formats.progress import ProgressCallback, no_progress
from formats.session_folder import (
    LANDMARKS_FILE,
    PROCESSED_DIR,
    REGISTRATION_FILE,
    SESSION_FILE,
    SURFACE_FILE,
    TARGETS_FILE,
)
from formats.targets import (
    ReviewCode,
    ReviewReason,
    TargetsDocument,
    TargetsError,
    load_targets,
    sha256_file,
    targets_to_dict,
)
from processing.errors import ProcessingError
from processing.landing.run import LandingOutcome, land
from processing.landing.sites import LandingParams
from processing.landmarks.detect import WORKERS, LandmarkParams
from processing.landmarks.detector_kind import Detector
from processing.landmarks.model import LandmarkView
from processing.overlays import draw_overlay, overlay_name, write_png
from processing.registration.record import (
    RegistrationRecord,
    read_registration,
)
from processing.session_views import ScanSession, load_scan_session, session_file
from processing.staged_files import StagedFiles
from processing.targets import build_targets, landmarks_document
from processing.uncertainty import UncertaintyParams

if TYPE_CHECKING:
    import os
    from pathlib import Path

    from formats.sitemap import SiteMap

logger = logging.getLogger(__name__)

CALIBRATED_SIGMA_M = 0.0006
"""Per-axis error at the body of a hand-eye calibration that meets issue 6's target (0.5 mm and
0.1 degree: 0.5 mm at the camera plus 0.3 m x 0.1 degree = 0.5 mm at the body, ~0.4 mm per axis),
rounded up for the pose graph's own residual error."""
UNCALIBRATED_SIGMA_M = 0.002
"""The same for a CAD hand-eye (the virtual rig's default mounting error, 2 mm and 0.5 degree, is
~3.3 mm at the body: ~2 mm per axis)."""


@dataclass(frozen=True, kw_only=True)
class LandingOptions:
    """What the user chooses for the landing stage (recorded as its parameters)."""

    site_map: SiteMap
    detector: Detector = Detector.BLOB
    use_head_hint: bool = True
    samples: int = 200
    software_version: str = ""

    def digest(self) -> str:
        """SHA-256 of the parameters that change the outputs."""
        doc = {
            "site_map": self.site_map.as_dict(),
            "detector": self.detector.value,
            "use_head_hint": self.use_head_hint,
            "samples": self.samples,
            "software_version": self.software_version,
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()


@dataclass(frozen=True, kw_only=True, eq=False)
class LandingStageResult:
    """What the stage did for one session."""

    session: Path
    targets: TargetsDocument
    outcome: LandingOutcome | None
    """``None`` when the stage was up to date and nothing ran."""
    written: tuple[Path, ...] = ()
    up_to_date: bool = False
    timings_s: dict[str, float] = field(default_factory=dict)


def registration_sigma(*, calibrated: bool, max_surface_disagreement_mm: float | None) -> float:
    """Per-axis SD of the reconstruction's pose error at the body.

    The calibration's own error (:data:`CALIBRATED_SIGMA_M` for a hand-eye calibration,
    :data:`UNCALIBRATED_SIGMA_M` otherwise) and, in quadrature, half the largest disagreement
    between a view's registered and kinematic poses at the body (what the pose graph had to
    correct is a measure of how wrong any one pose may still be).
    """
    sigma = CALIBRATED_SIGMA_M if calibrated else UNCALIBRATED_SIGMA_M
    moved = max_surface_disagreement_mm
    if moved is not None and math.isfinite(moved):
        sigma = math.hypot(sigma, 0.5e-3 * moved)
    return sigma


def registration_sigma_m(record: RegistrationRecord) -> float:
    """:func:`registration_sigma` from what ``registration.json`` recorded."""
    cal = record.document.get("calibration", {})
    source = str(cal.get("source", "")).lower() if isinstance(cal, dict) else ""
    residuals = record.document.get("residuals", {})
    moved = residuals.get("surface_disagreement_mm_max") if isinstance(residuals, dict) else None
    return registration_sigma(
        calibrated="hand-eye" in source or "hand_eye" in source,
        max_surface_disagreement_mm=float(moved) if isinstance(moved, int | float) else None,
    )


def read_surface_points(path: Path) -> np.ndarray:
    """Points (N, 3) of registration's ``surface.ply``."""
    if not path.is_file():
        raise ProcessingError(
            f"no reconstructed surface at {path}: run auscult process SESSION --stage "
            "registration first"
        )
    cloud = o3d.io.read_point_cloud(path)
    points = np.asarray(cloud.points, dtype=np.float64)
    if len(points) == 0:
        raise ProcessingError(f"{path} holds no points; run the registration again")
    return points


def landmark_views(session: ScanSession, record: RegistrationRecord) -> list[LandmarkView]:
    """The session's views with their registered poses (views registration dropped are left out)."""
    by_index = {v.index: v for v in record.views}
    out = []
    for v in session.views:
        reg = by_index.get(v.index)
        if reg is None or v.color_bgr is None:
            continue
        out.append(
            LandmarkView(
                index=v.index,
                label=v.label,
                color_bgr=v.color_bgr,
                depth_m=v.depth_m,
                camera=v.camera,
                T_base_depth=reg.T_base_camera,
            )
        )
    if not out:
        raise ProcessingError(
            f"{session.path}: no scan view has both a colour image and a registered pose; the "
            "landmarks cannot be detected"
        )
    return out


def _inputs(session_sha: str, out_dir: Path, options: LandingOptions) -> dict[str, dict[str, str]]:
    return {
        "session": {"file": SESSION_FILE, "sha256": session_sha},
        "registration": {
            "file": f"{PROCESSED_DIR}/{REGISTRATION_FILE}",
            "sha256": sha256_file(out_dir / REGISTRATION_FILE),
        },
        "surface": {
            "file": f"{PROCESSED_DIR}/{SURFACE_FILE}",
            "sha256": sha256_file(out_dir / SURFACE_FILE),
        },
        "parameters": {"sha256": options.digest()},
    }


def existing_targets(out_dir: Path) -> TargetsDocument | None:
    """The ``targets.json`` already there, or ``None`` (absent or unreadable)."""
    try:
        return load_targets(out_dir / TARGETS_FILE)
    except TargetsError:
        return None


def is_up_to_date(session_dir: str | os.PathLike[str], options: LandingOptions) -> bool:
    """Whether ``processed/targets.json`` was made from exactly these inputs and options."""
    f = session_file(session_dir)
    out_dir = f.parent / PROCESSED_DIR
    doc = existing_targets(out_dir)
    if doc is None or not (out_dir / REGISTRATION_FILE).is_file():
        return False
    if not (out_dir / SURFACE_FILE).is_file():
        return False
    return doc.inputs == _inputs(sha256_file(f), out_dir, options)


def _extra_reasons(record: RegistrationRecord) -> tuple[ReviewReason, ...]:
    if not record.document.get("hand_eye_suspect", False):
        return ()
    return (
        ReviewReason(
            code=ReviewCode.REGISTRATION,
            message=(
                "registration found the hand-eye calibration suspect (views disagree with the "
                "robot's poses); sites may be off by millimetres: recalibrate (auscult "
                "calibrate hand-eye) and process again"
            ),
        ),
    )


def land_session(
    session_dir: str | os.PathLike[str],
    options: LandingOptions,
    *,
    session: ScanSession | None = None,
    force: bool = False,
    progress: ProgressCallback = no_progress,
) -> LandingStageResult:
    """Run the landing stage on a processed session (see the module docstring).

    Parameters
    ----------
    session_dir : path
        The session folder (or its ``session.mcap``).
    options : LandingOptions
        Map, detector and Monte Carlo settings.
    session : ScanSession, optional
        The already loaded session (the registration stage of the same run loaded it).
    force : bool
        Run even if the outputs are up to date.
    progress : callable
        ``progress(done, total)``.

    Raises
    ------
    ProcessingError
        Registration has not run, its outputs belong to another recording, or no view is
        usable; nothing is written then.

    """
    t0 = time.perf_counter()
    f = session_file(session_dir)
    out_dir = f.parent / PROCESSED_DIR
    record = read_registration(out_dir / REGISTRATION_FILE)
    session_sha = session.sha256 if session is not None else sha256_file(f)
    if record.session_sha256 != session_sha:
        raise ProcessingError(
            f"{out_dir / REGISTRATION_FILE} was made from another recording (SHA-256 "
            f"{record.session_sha256[:12]}..., the session has {session_sha[:12]}...); run "
            "auscult process SESSION --stage registration again"
        )
    inputs = _inputs(session_sha, out_dir, options)
    old = existing_targets(out_dir)
    if not force and old is not None and old.inputs == inputs:
        logger.info("%s: landing is up to date", f.parent)
        return LandingStageResult(session=f.parent, targets=old, outcome=None, up_to_date=True)
    timings: dict[str, float] = {}
    points = read_surface_points(out_dir / SURFACE_FILE)
    if session is None:
        t = time.perf_counter()
        session = load_scan_session(f)
        timings["load"] = time.perf_counter() - t
    views = landmark_views(session, record)
    outcome = land(
        views,
        points,
        options.site_map,
        registration_sigma_m=registration_sigma_m(record),
        rest_phase_known=all(v.rest_phase_known for v in session.views),
        landmark_params=LandmarkParams(
            detector=options.detector, use_head_hint=options.use_head_hint
        ),
        landing_params=LandingParams(uncertainty=UncertaintyParams(samples=options.samples)),
        progress=progress,
    )
    timings.update(outcome.timings_s)
    doc = build_targets(
        outcome,
        site_map=options.site_map,
        session_sha256=session_sha,
        session_id=session.info.session_id,
        inputs=inputs,
        extra_reasons=_extra_reasons(record),
        software_version=options.software_version,
    )
    t = time.perf_counter()
    with StagedFiles(out_dir) as staged:
        staged.write_json(LANDMARKS_FILE, landmarks_document(outcome, session_sha256=session_sha))
        paths = [staged.path(overlay_name(v)) for v in views]
        with ThreadPoolExecutor(max_workers=WORKERS) as pool:  # PNG encoding releases the GIL
            list(pool.map(lambda v, path: write_png(path, draw_overlay(v, outcome)), views, paths))
        staged.write_json(TARGETS_FILE, targets_to_dict(doc))
        written = staged.commit()
    timings["write"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0
    logger.info("landing written to %s (%.2f s)", out_dir, timings["total"])
    return LandingStageResult(
        session=f.parent,
        targets=doc,
        outcome=outcome,
        written=tuple(written.values()),
        timings_s=timings,
    )


def summary_row(result: LandingStageResult) -> dict[str, Any]:
    """One flat row describing a session's landing (the batch summary table)."""
    doc = result.targets
    radii = [s.uncertainty_95_m for s in doc.sites]
    return {
        "session": result.session.name,
        "session_id": doc.session_id,
        "status": "up to date" if result.up_to_date else "processed",
        "needs_review": doc.needs_review,
        "reasons": "; ".join(
            [r.code for r in doc.review_reasons]
            + ([f"{len(doc.unplaced)} unplaced"] if doc.unplaced else [])
            + sorted({r.code for s in doc.sites for r in s.review_reasons})
        ),
        "sites_placed": len(doc.sites),
        "sites_unplaced": len(doc.unplaced),
        "max_uncertainty_mm": 1e3 * max(radii) if radii else math.nan,
        "landmark_views": ",".join(f"{k}:{len(v.views)}" for k, v in sorted(doc.landmarks.items())),
        "seconds": result.timings_s.get("total", 0.0),
    }
