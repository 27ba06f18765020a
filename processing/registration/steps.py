"""The state and steps shared by the registration modes: clouds, overlaps, ICP edges, reports."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import cKDTree

from formats.geometry import Matrix, invert, rotation_angle, transform_points
from processing.clouds import ViewCloud, view_cloud
from processing.errors import ProcessingError
from processing.registration.overlap import overlap_fraction
from processing.registration.pairwise import IcpSettings, PairEdge, alignment, icp_pair
from processing.registration.result import EdgeReport

if TYPE_CHECKING:
    from collections.abc import Sequence

    from formats.progress import ProgressCallback
    from processing.registration.params import Mode, RegistrationParams
    from processing.registration.pose_graph import GraphResult
    from processing.views import ScanView


def icp_settings(
    p: RegistrationParams, *, correspondence_m: float | None = None, phase_known: bool = True
) -> IcpSettings:
    """ICP settings from the parameters.

    A wider gate for global mode's first pass; the breathing term when a view's phase is unknown.
    """
    return IcpSettings(
        max_correspondence_m=correspondence_m or p.max_correspondence_m,
        max_iterations=p.icp_max_iterations,
        source_points=p.icp_source_points,
        tukey_k_m=p.tukey_k_m if correspondence_m is None else correspondence_m,
        sigma_floor_m=p.icp_sigma_floor_m,
        correlation_length_m=p.correlation_length_m,
        voxel_m=p.voxel_m,
        systematic_m=p.icp_systematic_m if phase_known else p.breathing_systematic_m,
    )


def pose_difference(A: Matrix, B: Matrix) -> tuple[float, float]:
    """Translation (mm) and rotation (deg) of ``inv(A) @ B``."""
    D = invert(A) @ B
    return float(np.linalg.norm(D[:3, 3]) * 1000.0), float(np.degrees(rotation_angle(D[:3, :3])))


def surface_displacement_mm(cloud: ViewCloud, A: Matrix, B: Matrix) -> float:
    """Mean displacement (mm) of the cloud's points between camera poses ``A`` and ``B``."""
    p = cloud.points[:: max(1, len(cloud) // 2000)]
    return float(
        np.mean(np.linalg.norm(transform_points(A, p) - transform_points(B, p), axis=1)) * 1000.0
    )


class RegistrationRun:
    """State of one registration call (clouds, trees, edges) and its steps."""

    def __init__(
        self,
        views: Sequence[ScanView],
        T_tool0_camera: Matrix,
        params: RegistrationParams,
        progress: ProgressCallback,
    ) -> None:
        self.views = list(views)
        self.p = params
        self.progress = progress
        self.kinematic = [v.T_base_camera(T_tool0_camera) for v in self.views]
        self.warnings: list[str] = []
        self.timings: dict[str, float] = {}
        self.clouds: list[ViewCloud] = []
        self._trees: dict[int, cKDTree] = {}
        self.total_steps = 1
        self.done = 0

    def step(self, n: int = 1) -> None:
        """Advance the progress by ``n`` steps."""
        self.done += n
        self.progress(min(self.done, self.total_steps), self.total_steps)

    def build_clouds(self) -> None:
        """Every view's registration cloud."""
        t = time.perf_counter()
        for v in self.views:
            self.clouds.append(
                view_cloud(v, voxel_m=self.p.voxel_m, normal_span_m=self.p.normal_span_m)
            )
            self.step()
        self.timings["clouds"] = time.perf_counter() - t

    def phase_known(self, i: int, j: int) -> bool:
        """Both views show the end of expiration (their captures spanned a breath)."""
        return self.views[i].rest_phase_known and self.views[j].rest_phase_known

    def tree(self, pos: int) -> cKDTree:
        """The KD-tree of view ``pos``'s cloud, built on first use and reused."""
        if pos not in self._trees:
            self._trees[pos] = cKDTree(self.clouds[pos].points)
        return self._trees[pos]

    def overlapping_pairs(self, poses: list[Matrix]) -> list[tuple[int, int, float]]:
        """Pairs (i < j) whose overlap under ``poses`` reaches ``min_overlap``."""
        t = time.perf_counter()
        out = []
        n = len(self.views)
        for i in range(n):
            for j in range(i + 1, n):
                T_ji = invert(poses[j]) @ poses[i]
                share = max(
                    overlap_fraction(self.clouds[i], self.views[j], T_ji),
                    overlap_fraction(self.clouds[j], self.views[i], invert(T_ji)),
                )
                if share >= self.p.min_overlap:
                    out.append((i, j, share))
        self.timings["overlap"] = self.timings.get("overlap", 0.0) + time.perf_counter() - t
        return out

    def icp_edges(
        self, pairs: list[tuple[int, int, float]], guesses: dict[tuple[int, int], Matrix]
    ) -> list[PairEdge]:
        """One ICP edge per pair, from the given relative-pose guesses."""
        t = time.perf_counter()
        edges = []
        for k, (i, j, share) in enumerate(pairs):
            settings = icp_settings(self.p, phase_known=self.phase_known(i, j))
            edge = icp_pair(
                self.clouds[i],
                self.clouds[j],
                source_pos=i,
                target_pos=j,
                T_target_source_guess=guesses[i, j],
                overlap=share,
                settings=settings,
                seed=self.p.seed + k,
            )
            if edge.fitness < self.p.min_fitness:
                self.warnings.append(
                    f"views {self.views[i].index} and {self.views[j].index}: ICP matched only "
                    f"{edge.fitness:.0%} of the points (< {self.p.min_fitness:.0%}); edge dropped"
                )
                edge = edge.dropped(overlap=share)
            edges.append(edge)
            self.step()
        self.timings["icp"] = time.perf_counter() - t
        return edges

    def report_edges(
        self,
        edges: list[PairEdge],
        poses: list[Matrix],
        graph: GraphResult | None,
    ) -> tuple[EdgeReport, ...]:
        """Each edge's figures, measured again under the final poses."""
        out = []
        for e in edges:
            T_final = invert(poses[e.target]) @ poses[e.source]
            final = alignment(
                self.clouds[e.source],
                self.clouds[e.target],
                self.tree(e.target),
                T_final,
                max_distance_m=self.p.max_correspondence_m,
            )
            key = (e.source, e.target)
            used = bool(np.any(e.information))
            confidence = (
                graph.confidence.get(key, 0.0) if graph is not None and used else float(used)
            )
            res_mm, res_deg = pose_difference(e.T_target_source, T_final)
            out.append(
                EdgeReport(
                    source=self.views[e.source].index,
                    target=self.views[e.target].index,
                    method=e.method,
                    overlap=e.overlap,
                    fitness=e.fitness,
                    inlier_rmse_mm=e.inlier_rmse_m * 1000.0,
                    correspondences=e.correspondences,
                    confidence=confidence,
                    pruned=graph is not None and (key in graph.pruned or not used),
                    final_fitness=final.fitness,
                    final_rmse_mm=final.rmse_m * 1000.0,
                    residual_mm=res_mm,
                    residual_deg=res_deg,
                )
            )
        return tuple(out)


def measured_edges(run: RegistrationRun, pairs: list[tuple[int, int, float]]) -> list[PairEdge]:
    """Kinematic mode: edges that only record how the chain's poses agree."""
    edges = []
    for i, j, share in pairs:
        T = invert(run.kinematic[j]) @ run.kinematic[i]
        a = alignment(
            run.clouds[i],
            run.clouds[j],
            run.tree(j),
            T,
            max_distance_m=run.p.max_correspondence_m,
        )
        edges.append(
            PairEdge(
                source=i,
                target=j,
                T_target_source=T,
                information=np.zeros((6, 6)),
                fitness=a.fitness,
                inlier_rmse_m=a.rmse_m,
                correspondences=a.correspondences,
                overlap=share,
                method="kinematic",
            )
        )
    return edges


def check_connected(
    run: RegistrationRun, pairs: list[tuple[int, int, float]], *, mode: Mode
) -> None:
    """Refuse a scan whose views overlap nowhere; warn about a view that overlaps nothing."""
    touched = {i for i, _, _ in pairs} | {j for _, j, _ in pairs}
    if not pairs:
        raise ProcessingError(
            f"no two of the {len(run.views)} views overlap (each shares less than "
            f"{run.p.min_overlap:.0%} with every other under the kinematic poses): the scan "
            "poses do not look at the same surface. Check that the body lay where the scan "
            "expected it and that T_tool0_camera is right, or use --mode kinematic"
        )
    for i, v in enumerate(run.views):
        if i not in touched:
            run.warnings.append(
                f"view {v.index} ({v.label}) overlaps no other view; in {mode} mode it keeps "
                "its kinematic pose"
            )
