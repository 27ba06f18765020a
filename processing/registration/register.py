"""Multi-way registration of scan views with robot pose feedback (paper §II-B), three modes.

``register_views(views, T_tool0_camera, mode=...)`` returns every view's camera pose in ``base``
and a report of every edge; :mod:`processing.registration.surface` merges the clouds with those
poses.

* ``kinematic``: ``T_base_camera = T_base_tool0 @ T_tool0_camera`` (Eq. 1); the edges are only
  measured (fitness, point-to-plane RMSE under the chain's poses).
* ``multiway``: the chain is the initial guess. Only view pairs that overlap under the guess get
  an edge; each is one point-to-plane ICP level started from the guess with a tight gate
  (:mod:`processing.registration.pairwise`); the pose graph keeps every view tied to its
  kinematic pose by a prior and weighs loop edges by the line process
  (:mod:`processing.registration.pose_graph`).
* ``global``: no pose feedback. FPFH + FGR between every pair, ICP refinement, a pose graph with
  consecutive views as odometry and the rest as loop closures, as in Open3D's multiway recipe;
  the middle view is placed at its kinematic pose so the result is in ``base``.

The disagreement between each registered and kinematic pose is reported as the mean
displacement of the view's points at the body surface; above
:attr:`RegistrationParams.warn_disagreement_mm` the hand-eye calibration is flagged.
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

import numpy as np

from formats.geometry import check_transform, invert
from formats.progress import ProgressCallback, no_progress
from processing.errors import ProcessingError
from processing.registration.global_mode import register_global
from processing.registration.params import Mode, RegistrationParams
from processing.registration.pose_graph import (
    GraphResult,
    GraphSettings,
    optimise,
    prior_information,
)
from processing.registration.result import EdgeReport, RegistrationResult, ViewPose
from processing.registration.steps import (
    RegistrationRun,
    check_connected,
    measured_edges,
    pose_difference,
    surface_displacement_mm,
)

if TYPE_CHECKING:
    from collections.abc import Sequence

    from formats.geometry import Matrix
    from processing.registration.pairwise import PairEdge
    from processing.views import ScanView

logger = logging.getLogger(__name__)


def _multiway(run: RegistrationRun) -> tuple[list[Matrix], list[PairEdge], GraphResult]:
    pairs = run.overlapping_pairs(run.kinematic)
    check_connected(run, pairs, mode=Mode.MULTIWAY)
    guesses = {(i, j): invert(run.kinematic[j]) @ run.kinematic[i] for i, j, _ in pairs}
    run.total_steps = len(run.views) + len(pairs) + 1
    edges = run.icp_edges(pairs, guesses)
    t = time.perf_counter()
    graph = optimise(
        run.kinematic,
        edges,
        settings=GraphSettings(
            line_process_chi2=run.p.line_process_chi2,
            edge_prune_threshold=run.p.edge_prune_threshold,
        ),
        priors=run.kinematic,
        prior_info=prior_information(
            run.p.prior_sigma_translation_m, np.radians(run.p.prior_sigma_rotation_deg)
        ),
    )
    run.timings["pose_graph"] = time.perf_counter() - t
    return graph.T_base_camera, edges, graph


def register_views(
    views: Sequence[ScanView],
    T_tool0_camera: Matrix,
    *,
    mode: Mode | str = Mode.MULTIWAY,
    params: RegistrationParams | None = None,
    progress: ProgressCallback = no_progress,
) -> RegistrationResult:
    """Register the views of one scan; see the module docstring.

    Parameters
    ----------
    views : sequence of ScanView
        At least two views with valid depth.
    T_tool0_camera : ndarray, shape (4, 4)
        Hand-eye transform (depth optical frame in ``tool0``) used for the chain.
    mode : Mode or str
        ``kinematic``, ``multiway`` or ``global``.
    params : RegistrationParams, optional
        Defaults documented on the class.
    progress : callable, optional
        ``progress(done, total)``.

    Raises
    ------
    ProcessingError
        Fewer than two views, a view without depth, no overlap at all, an unknown mode.

    """
    try:
        mode = Mode(mode)
    except ValueError as err:
        raise ProcessingError(
            f"unknown registration mode {mode!r}; choose one of {[m.value for m in Mode]}"
        ) from err
    p = params or RegistrationParams()
    X = check_transform(T_tool0_camera, name="T_tool0_camera")
    if len(views) < 2:
        raise ProcessingError(
            f"registration needs at least two views with depth, got {len(views)}; record the "
            "scan again (every scan pose must deliver frames)"
        )
    run = RegistrationRun(views, X, p, progress)
    run.total_steps = len(views) + 1
    t0 = time.perf_counter()
    run.build_clouds()
    graph: GraphResult | None = None
    dropped: list[int] = []
    if mode is Mode.KINEMATIC:
        pairs = run.overlapping_pairs(run.kinematic)
        check_connected(run, pairs, mode=mode)
        poses, edges = run.kinematic, measured_edges(run, pairs)
    elif mode is Mode.MULTIWAY:
        poses, edges, graph = _multiway(run)
    else:
        poses, edges, graph, dropped = register_global(run)
    t = time.perf_counter()
    edge_reports = run.report_edges(edges, poses, graph)
    run.timings["report"] = time.perf_counter() - t
    view_poses = []
    for k, v in enumerate(run.views):
        d_mm, d_deg = pose_difference(run.kinematic[k], poses[k])
        view_poses.append(
            ViewPose(
                index=v.index,
                label=v.label,
                stamp_ns=v.stamp_ns,
                T_base_tool0=v.T_base_tool0,
                T_base_camera_kinematic=run.kinematic[k],
                T_base_camera=poses[k],
                disagreement_mm=d_mm,
                disagreement_deg=d_deg,
                surface_disagreement_mm=surface_displacement_mm(
                    run.clouds[k], run.kinematic[k], poses[k]
                ),
                points=len(run.clouds[k]),
                frames_used=v.frames_used,
                frames_total=v.frames_total,
            )
        )
    suspect = False
    unknown = [v for v in run.views if not v.rest_phase_known]
    if unknown and mode is not Mode.KINEMATIC:
        longest = max(v.frames_total for v in unknown)
        run.warnings.append(
            f"{len(unknown)} of {len(run.views)} scan poses were captured for less than a "
            f"breath (up to {longest} frames each), so the views may show the chest at "
            "different breathing phases: ICP is given little weight against the robot's poses "
            "and the hand-eye check is off. Capture at least 4 s per scan pose (auscult record "
            "--frames-per-pose 150 at 30 fps) for a breathing-robust registration"
        )
    if mode is Mode.MULTIWAY and not unknown:
        worst = max(view_poses, key=lambda vp: vp.surface_disagreement_mm)
        if worst.surface_disagreement_mm > p.warn_disagreement_mm:
            suspect = True
            run.warnings.append(
                f"the registered poses disagree with the robot's by up to "
                f"{worst.surface_disagreement_mm:.1f} mm at the body (view {worst.index}), more "
                f"than {p.warn_disagreement_mm:g} mm: the hand-eye calibration (T_tool0_camera) "
                "looks wrong. Redo it: record a ChArUco calibration session (auscult record "
                "--routine hand-eye), run auscult calibrate hand-eye SESSION --rig rig.toml "
                "--write, then process again with --rig rig.toml"
            )
    for w in run.warnings:
        logger.info("%s", w)  # returned in the result; the caller decides how to show them
    run.timings["total"] = time.perf_counter() - t0
    progress(run.total_steps, run.total_steps)
    return RegistrationResult(
        mode=mode,
        views=tuple(view_poses),
        edges=edge_reports,
        params=p,
        T_tool0_camera=X,
        warnings=tuple(run.warnings),
        hand_eye_suspect=suspect,
        dropped_views=tuple(run.views[i].index for i in dropped),
        timings_s=dict(run.timings),
    )


__all__ = ["EdgeReport", "RegistrationResult", "ViewPose", "register_views"]
