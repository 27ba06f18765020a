"""The pose graph on synthetic edges: priors hold the robot's poses, the line process prunes."""

from __future__ import annotations

import numpy as np

from formats.geometry import invert, make_transform, rotvec_to_matrix
from processing.registration.pairwise import PairEdge
from processing.registration.pose_graph import GraphSettings, optimise, prior_information


def _pose(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_transform(rotvec_to_matrix(rng.normal(0, 0.3, 3)), rng.normal(0, 0.3, 3))


def _edge(i: int, j: int, T: list[np.ndarray], info: np.ndarray, noise: np.ndarray | None = None):
    rel = invert(T[j]) @ T[i]
    if noise is not None:
        rel = rel @ noise
    return PairEdge(
        source=i,
        target=j,
        T_target_source=rel,
        information=info,
        fitness=1.0,
        inlier_rmse_m=0.0,
        correspondences=1000,
        overlap=1.0,
    )


def _err_mm(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.linalg.norm((invert(A) @ B)[:3, 3]) * 1000.0)


def test_consistent_edges_pull_perturbed_views_onto_the_truth() -> None:
    truth = [_pose(k) for k in range(4)]
    info = np.diag([1e6] * 3 + [1e8] * 3)  # ~1 mrad, 0.1 mm per edge
    edges = [_edge(i, j, truth, info) for i in range(4) for j in range(i + 1, 4)]
    start = [truth[0]] + [
        T @ make_transform(rotvec_to_matrix([0.01, 0, 0]), [0.003, 0, 0]) for T in truth[1:]
    ]
    res = optimise(start, edges, settings=GraphSettings(), reference=0)
    for T, Tt in zip(res.T_base_camera, truth, strict=True):
        assert _err_mm(T, Tt) < 0.01  # noise-free edges: recovered to the solver's precision
    assert not res.pruned


def test_priors_keep_a_common_offset_that_edges_cannot_see() -> None:
    truth = [_pose(k) for k in range(3)]
    shift = make_transform(np.eye(3), [0.002, 0.0, 0.0])
    kinematic = [shift @ T for T in truth]  # every view off by the same 2 mm (a shared error)
    info = np.diag([1e6] * 3 + [1e8] * 3)
    edges = [_edge(i, j, truth, info) for i in range(3) for j in range(i + 1, 3)]
    res = optimise(
        kinematic,
        edges,
        settings=GraphSettings(),
        priors=kinematic,
        prior_info=prior_information(0.0005, np.radians(0.05)),
    )
    # Relative poses agree with the edges, and the common offset stays where the robot put it.
    for T, K in zip(res.T_base_camera, kinematic, strict=True):
        assert _err_mm(T, K) < 0.01


def test_the_line_process_prunes_an_inconsistent_loop_closure() -> None:
    truth = [_pose(k) for k in range(4)]
    info = np.diag([1e6] * 3 + [1e8] * 3)
    edges = [_edge(i, i + 1, truth, info) for i in range(3)]
    edges += [_edge(0, 2, truth, info), _edge(1, 3, truth, info)]
    bad = make_transform(rotvec_to_matrix([0.0, 0.2, 0.0]), [0.05, 0.0, 0.0])
    edges.append(_edge(0, 3, truth, info, noise=bad))  # 50 mm and 11 deg wrong
    res = optimise(
        truth,
        edges,
        settings=GraphSettings(line_process_chi2=100.0),
        certain={(0, 1), (1, 2), (2, 3)},
        reference=0,
    )
    assert (0, 3) in res.pruned
    for T, Tt in zip(res.T_base_camera, truth, strict=True):
        assert _err_mm(T, Tt) < 0.01
