"""Grouping, fusing and labelling landmark candidates (synthetic detections, known answer)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from processing.landmarks.detector_kind import Detector
from processing.landmarks.fusion import Cluster, cluster_detections, fuse_cluster
from processing.landmarks.model import Detection, Landmark
from processing.landmarks.selection import select_landmarks

OUT = np.array([0.0, 0.0, 1.0])  # supine patient, cameras above
HEAD = np.array([0.0, 1.0, 0.0])
LEFT = np.array([0.10, 0.0, 0.10])  # patient's left = base +x (as on this rig)
RIGHT = np.array([-0.10, 0.0, 0.10])
NAVEL = np.array([0.0, -0.21, 0.08])


def det(
    p: npt.ArrayLike, *, view: int = 0, score: float = 1.0, cos: float = 0.9, radius_mm: float = 8.0
) -> Detection:
    return Detection(
        view=view,
        u=0.0,
        v=0.0,
        radius_px=20.0,
        radius_mm=radius_mm,
        score=score,
        roundness=0.9,
        position=np.asarray(p, dtype=np.float64),
        normal=OUT.copy(),
        cos_incidence=cos,
        method=Detector.BLOB,
    )


def spot(
    p: npt.ArrayLike, *, views: int = 4, score: float = 1.0, radius_mm: float = 8.0
) -> Cluster:
    dets = tuple(det(p, view=i, score=score, radius_mm=radius_mm) for i in range(views))
    return Cluster(detections=dets, centre=np.asarray(p, dtype=np.float64))


def test_clusters_group_the_same_spot_across_views() -> None:
    rng = np.random.default_rng(0)
    dets = [det(LEFT + rng.normal(0, 0.002, 3), view=i) for i in range(5)]
    dets += [det(NAVEL + rng.normal(0, 0.002, 3), view=i, score=2.0) for i in range(3)]
    clusters = cluster_detections(dets)
    assert len(clusters) == 2
    assert {len(c.detections) for c in clusters} == {5, 3}
    # Support sums the views' best scores x viewing cosines: 3 x 2.0 x 0.9 > 5 x 1.0 x 0.9.
    assert clusters[0].score == pytest.approx(5.4)


def test_fusion_rejects_an_outlier_and_weights_head_on_views() -> None:
    rng = np.random.default_rng(1)
    dets = [det(LEFT + rng.normal(0, 0.0005, 3), view=i, cos=0.95) for i in range(4)]
    dets.append(det(LEFT + np.array([0.012, 0.0, 0.0]), view=4, cos=0.4))  # a grazing view
    est = fuse_cluster(Cluster(detections=tuple(dets), centre=LEFT), Landmark.NIPPLE_LEFT)
    assert [d.view for d in est.rejected] == [4]
    # Four detections of 0.5 mm noise: their mean is within ~3 sigma/2 of the truth.
    assert np.linalg.norm(est.position - LEFT) < 0.8e-3
    evals = np.linalg.eigvalsh(est.covariance)
    assert np.all(evals > 0)
    # The floor keeps the covariance from collapsing to the (tiny) scatter.
    assert est.sigma_mm >= 1.5


def test_fusion_covariance_grows_with_disagreement() -> None:
    tight = [det(LEFT + np.array([0.0005 * i, 0, 0]), view=i) for i in range(3)]
    loose = [det(LEFT + np.array([0.002 * i, 0, 0]), view=i) for i in range(3)]
    a = fuse_cluster(Cluster(detections=tuple(tight), centre=LEFT), Landmark.NIPPLE_LEFT)
    b = fuse_cluster(Cluster(detections=tuple(loose), centre=LEFT), Landmark.NIPPLE_LEFT)
    assert b.covariance[0, 0] > a.covariance[0, 0]
    assert b.scatter_mm > a.scatter_mm


def test_selection_labels_the_arrangement_and_ignores_distractors() -> None:
    mole = spot(
        NAVEL + np.array([0.06, 0.05, 0.0]), score=1.5, radius_mm=4.0
    )  # a mole on the belly
    shoulder = spot([0.2, 0.15, 0.05], score=1.2)
    clusters = [mole, spot(LEFT), shoulder, spot(NAVEL, radius_mm=5.0), spot(RIGHT)]
    sel = select_landmarks(clusters, outward=OUT, head_hint=HEAD)
    assert sel.best is not None
    assert sel.rival is None
    got = {k: c.centre for k, c in sel.best.clusters.items()}
    np.testing.assert_allclose(got[Landmark.NIPPLE_LEFT], LEFT)
    np.testing.assert_allclose(got[Landmark.NIPPLE_RIGHT], RIGHT)
    np.testing.assert_allclose(got[Landmark.NAVEL], NAVEL)
    assert sel.best.geometry["nipple_distance_mm"] == pytest.approx(200.0)


def test_left_and_right_follow_the_outward_direction() -> None:
    """Seen from below (outward = -z) the same points are a mirrored body: labels swap."""
    sel = select_landmarks([spot(LEFT), spot(RIGHT), spot(NAVEL)], outward=-OUT, head_hint=HEAD)
    assert sel.best is not None
    np.testing.assert_allclose(sel.best.clusters[Landmark.NIPPLE_LEFT].centre, RIGHT)


def test_missing_navel_gives_no_triple() -> None:
    sel = select_landmarks([spot(LEFT), spot(RIGHT), spot([0.3, 0.3, 0.0])], outward=OUT)
    assert sel.best is None
    assert sel.feasible == 0


def test_head_hint_refuses_an_upside_down_arrangement() -> None:
    """A 'navel' above the nipples is not one when the head is known to be towards +y."""
    above = spot([0.0, 0.21, 0.08])
    assert (
        select_landmarks([spot(LEFT), spot(RIGHT), above], outward=OUT, head_hint=HEAD).best is None
    )
    assert select_landmarks([spot(LEFT), spot(RIGHT), above], outward=OUT).best is not None


def test_two_equally_plausible_navels_are_ambiguous() -> None:
    # Midlines of 195 and 235 mm sit symmetrically about the prior's 215 mm: equal scores.
    a = spot([0.0, -0.195, 0.08], radius_mm=5.0)
    b = spot([0.0, -0.235, 0.08], radius_mm=5.0)
    sel = select_landmarks([spot(LEFT), spot(RIGHT), a, b], outward=OUT, head_hint=HEAD)
    assert sel.best is not None
    assert sel.rival is not None
    assert sel.best.log_score - sel.rival.log_score < 0.1
