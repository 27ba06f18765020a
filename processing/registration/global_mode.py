"""The ``global`` mode: views registered without pose feedback (FPFH + FGR, then ICP and the graph).

Every pair is aligned from its geometry alone; consecutive views become odometry edges and the
rest loop closures, as in Open3D's multiway recipe. The middle view is placed at its kinematic
pose (the gauge), so the result is in ``base`` like the other modes'.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from formats.geometry import invert
from processing.errors import ProcessingError
from processing.registration.fgr import feature_cloud, fgr_pair
from processing.registration.overlap import overlap_fraction
from processing.registration.pairwise import PairEdge, icp_pair
from processing.registration.pose_graph import GraphResult, GraphSettings, optimise
from processing.registration.steps import icp_settings

if TYPE_CHECKING:
    from formats.geometry import Matrix
    from processing.registration.steps import RegistrationRun


def _spanning_poses(
    n: int, edges: list[PairEdge], reference: int, T_reference: Matrix
) -> dict[int, Matrix]:
    """Poses by walking the best edges out from ``reference`` (a maximum spanning tree)."""
    poses = {reference: T_reference}
    usable = sorted((e for e in edges if np.any(e.information)), key=lambda e: -e.fitness)
    grown = True
    while grown and len(poses) < n:
        grown = False
        for e in usable:
            if e.source in poses and e.target not in poses:
                poses[e.target] = poses[e.source] @ invert(e.T_target_source)
                grown = True
            elif e.target in poses and e.source not in poses:
                poses[e.source] = poses[e.target] @ e.T_target_source
                grown = True
    return poses


def register_global(
    run: RegistrationRun,
) -> tuple[list[Matrix], list[PairEdge], GraphResult, list[int]]:
    """Poses without pose feedback, the edges, the graph's result and the views left out."""
    n = len(run.views)
    pairs_all = [(i, j) for i in range(n) for j in range(i + 1, n)]
    run.total_steps = 2 * n + len(pairs_all) + 1
    t = time.perf_counter()
    features = [
        feature_cloud(
            c, voxel_m=run.p.global_voxel_m, feature_radius_m=run.p.global_feature_radius_m
        )
        for c in run.clouds
    ]
    run.step(n)
    coarse = icp_settings(run.p, correspondence_m=run.p.global_icp_correspondence_m)
    edges = []
    for k, (i, j) in enumerate(pairs_all):
        fine = icp_settings(run.p, phase_known=run.phase_known(i, j))
        T0 = fgr_pair(features[i], features[j], voxel_m=run.p.global_voxel_m, seed=run.p.seed)
        rough = icp_pair(
            run.clouds[i],
            run.clouds[j],
            source_pos=i,
            target_pos=j,
            T_target_source_guess=T0,
            overlap=0.0,
            settings=coarse,
            seed=run.p.seed + k,
        )
        share = overlap_fraction(run.clouds[i], run.views[j], rough.T_target_source)
        edge = icp_pair(
            run.clouds[i],
            run.clouds[j],
            source_pos=i,
            target_pos=j,
            T_target_source_guess=rough.T_target_source,
            overlap=share,
            settings=fine,
            seed=run.p.seed + k,
            method="fgr+icp",
        )
        if share < run.p.min_overlap or edge.fitness < run.p.min_fitness:
            edge = edge.dropped(overlap=share)
        edges.append(edge)
        run.step()
    run.timings["icp"] = time.perf_counter() - t
    reference = n // 2
    tree = _spanning_poses(n, edges, reference, run.kinematic[reference])
    dropped = [i for i in range(n) if i not in tree]
    for i in dropped:
        run.warnings.append(
            f"view {run.views[i].index} could not be registered without pose feedback (no pair "
            "with it matched); it is left out. Use --mode multiway to keep the robot's poses"
        )
    if len(tree) < 2:
        raise ProcessingError(
            "global registration (no pose feedback) could not match any two views; the chest "
            "offers too few features for it. Use --mode multiway (the default) or kinematic"
        )
    initial = [tree.get(i, run.kinematic[i]) for i in range(n)]
    t = time.perf_counter()
    kept = [e for e in edges if e.source in tree and e.target in tree]
    graph = optimise(
        initial,
        kept,
        settings=GraphSettings(
            line_process_chi2=run.p.line_process_chi2,
            edge_prune_threshold=run.p.edge_prune_threshold,
        ),
        certain={(i, i + 1) for i in range(n - 1)},
        reference=reference,
    )
    run.timings["pose_graph"] = time.perf_counter() - t
    poses = [graph.T_base_camera[i] if i in tree else initial[i] for i in range(n)]
    return poses, edges, graph, dropped
