"""``auscult bench landing``'s population: every placement counts, bodies vary as people do."""

from __future__ import annotations

import math

import pytest

from bench.landing import WRONG_SITE_MM, Failure, SiteRow, _body, rates

pytestmark = pytest.mark.offline  # no device server, no real-time loop: runs beside others


def _row(seed: int, error_mm: float, *, site: bool = False, session: bool = False) -> SiteRow:
    return SiteRow(
        bodies="generated", seed=seed, body="b", detector="blob", site="mitral",
        error_mm=error_mm, tangential_mm=0.0, normal_mm=0.0, up_mm=0.0, across_mm=0.0,
        uncertainty_95_mm=6.0, covered=error_mm < 6.0, session_needs_review=session or site,
        site_needs_review=site, landing_s=0.1, acoustic_mm=math.nan,
    )  # fmt: skip


def test_a_placement_that_placed_nothing_counts_against_detection() -> None:
    wrong = WRONG_SITE_MM + 5.0
    rows = [_row(0, 2.0), _row(1, wrong), _row(2, wrong, site=True), _row(4, wrong, session=True)]
    failed = [Failure(bodies="generated", seed=3, body="b", detector="blob", reason="no navel")]
    (r,) = rates(rows, failed, placements=5)
    assert r["detection_rate"] == pytest.approx(4 / 5)
    # Seed 1 is wrong and unflagged; seed 2's site and seed 4's session are flagged for review
    # (approval waits for a tick on each session-level reason): not counted.
    assert r["wrong_placement_rate"] == pytest.approx(1 / 5)
    assert r["needs_review_rate"] == pytest.approx(2 / 5)
    # A detector that placed nothing anywhere still has its row (0 %), not no row.
    only_failed = rates([], failed, placements=4)
    assert only_failed == [
        {"bodies": "generated", "detector": "blob", "placements": 4, "detection_rate": 0.0,
         "wrong_placement_rate": 0.0, "needs_review_rate": 0.0}
    ]  # fmt: skip


def test_placements_cycle_the_skin_types_and_carry_distractors_on_every_other() -> None:
    even, even_desc = _body("generated", 0, "none", 4)
    odd, odd_desc = _body("generated", 5, "none", 4)
    assert even.params.appearance.skin_tone.fitzpatrick == 1  # type: ignore[attr-defined]
    assert odd.params.appearance.skin_tone.fitzpatrick == 6  # type: ignore[attr-defined]
    assert even.params.appearance.distractors == ()  # type: ignore[attr-defined]
    assert len(odd.params.appearance.distractors) == 4  # type: ignore[attr-defined]
    assert "type 6, 4 distractors" in odd_desc
    assert "none" in even_desc
