"""The plan under review: forces, flags, reasons, and the edit list an approval records."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np
import pytest

from formats.targets import ReviewCode, ReviewReason
from review.errors import EditRefusedError
from review.plan import DEFAULT_FORCE_N, ReviewPlan

if TYPE_CHECKING:
    from formats.targets import TargetsDocument
    from review.session import ReviewSession


def _on_surface(_position: object) -> None:
    return None


def _flagged(doc: TargetsDocument, name: str, code: str = ReviewCode.SITE_STEEP) -> TargetsDocument:
    """``doc`` with site ``name`` flagged (as processing flags a steep or unmeasured site)."""
    reason = ReviewReason(code=code, subject=name, message=f"{name} flagged for the test")
    sites = tuple(
        replace(s, needs_review=True, review_reasons=(reason,)) if s.name == name else s
        for s in doc.sites
    )
    return replace(doc, sites=sites, needs_review=True)


def _unflagged(doc: TargetsDocument) -> TargetsDocument:
    sites = tuple(replace(s, needs_review=False, review_reasons=()) for s in doc.sites)
    return replace(doc, sites=sites, review_reasons=(), needs_review=False)


@pytest.fixture
def targets(shared_review: ReviewSession) -> TargetsDocument:
    return _unflagged(shared_review.inputs.targets)


def test_every_site_starts_enabled_at_the_default_force_and_unedited(
    targets: TargetsDocument,
) -> None:
    plan = ReviewPlan(targets=targets, max_force_n=15.0)
    assert [s.name for s in plan.enabled] == list(targets.names)
    assert {s.force_n for s in plan.enabled} == {DEFAULT_FORCE_N}
    assert plan.edits() == []
    assert plan.problems(_on_surface) == []
    # A rig whose limit is below the default starts every site at the limit.
    low = ReviewPlan(targets=targets, max_force_n=3.0)
    assert {s.force_n for s in low.enabled} == {3.0}


@pytest.mark.parametrize("force", [15.01, 0.0, -1.0, math.nan, math.inf, True])
def test_forces_outside_the_rigs_limit_are_refused(targets: TargetsDocument, force: float) -> None:
    plan = ReviewPlan(targets=targets, max_force_n=15.0)
    name = targets.names[0]
    with pytest.raises(EditRefusedError):
        plan.set_force(name, force)
    assert plan.site(name).force_n == DEFAULT_FORCE_N
    assert plan.version == 0


def test_a_force_change_is_an_edit_from_the_default(targets: TargetsDocument) -> None:
    plan = ReviewPlan(targets=targets, max_force_n=15.0)
    name = targets.names[1]
    plan.set_force(name, 15.0)
    (edit,) = plan.edits()
    assert (edit.site, edit.field, edit.original, edit.new) == (name, "force_n", 5.0, 15.0)
    assert plan.version == 1


def test_a_flagged_site_needs_an_acknowledgement(targets: TargetsDocument) -> None:
    name = targets.names[2]
    plan = ReviewPlan(targets=_flagged(targets, name), max_force_n=15.0)
    (problem,) = plan.problems(_on_surface)
    assert name in problem
    assert "flagged for the test" in problem
    plan.acknowledge(name, True)
    assert plan.problems(_on_surface) == []
    (edit,) = plan.edits()
    assert (edit.site, edit.field, edit.original, edit.new) == (name, "needs_review", True, False)
    assert "flagged for the test" in edit.reason
    # Leaving the flagged site out also clears the way.
    plan.acknowledge(name, False)
    plan.set_enabled(name, False)
    assert plan.problems(_on_surface) == []


def test_session_level_reasons_need_an_acknowledgement(targets: TargetsDocument) -> None:
    reason = ReviewReason(code=ReviewCode.REGISTRATION, message="hand-eye suspect")
    plan = ReviewPlan(
        targets=replace(targets, review_reasons=(reason,), needs_review=True), max_force_n=15.0
    )
    assert any("hand-eye suspect" in p for p in plan.problems(_on_surface))
    plan.acknowledge_session(0, True)
    assert plan.problems(_on_surface) == []
    assert [(e.site, e.field) for e in plan.edits()] == [("", "needs_review")]
    with pytest.raises(EditRefusedError):
        plan.acknowledge_session(1, True)


def test_nothing_selected_cannot_be_approved(targets: TargetsDocument) -> None:
    plan = ReviewPlan(targets=targets, max_force_n=15.0)
    for name in targets.names:
        plan.set_enabled(name, False)
    (problem,) = plan.problems(_on_surface)
    assert "no site is selected" in problem
    assert {e.field for e in plan.edits()} == {"enabled"}
    assert len(plan.edits()) == len(targets.names)


def test_moves_need_a_reason_and_are_recorded_original_to_new(
    shared_review: ReviewSession, targets: TargetsDocument
) -> None:
    assert shared_review.surface is not None
    plan = ReviewPlan(targets=targets, max_force_n=15.0)
    site = targets.site("mitral")
    placement = shared_review.surface.place("mitral", site.up_mm - 8.0, site.across_mm)
    plan.move("mitral", placement, "nudged")
    assert plan.problems(_on_surface) == ["mitral was moved: say why (the reason is recorded)"]
    plan.set_reason("mitral", "  apex palpated lower  ")
    assert plan.problems(_on_surface) == []
    edits = {e.field: e for e in plan.edits()}
    assert set(edits) == {"position", "normal", "offsets_mm"}
    assert edits["position"].original == [float(x) for x in site.position]
    assert edits["position"].new == [float(x) for x in placement.position]
    assert edits["position"].reason == "apex palpated lower"
    assert edits["offsets_mm"].new == {"up": round(site.up_mm - 8.0, 2), "across": site.across_mm}
    # Off the surface (as the checker says) is a problem whatever else is right.
    problems = plan.problems(lambda p: "far away" if p is plan.site("mitral").position else None)
    assert problems == ["mitral is off the body's reconstructed surface: far away"]
    plan.reset("mitral")
    assert plan.edits() == []
    assert not plan.site("mitral").moved


def test_a_moved_site_is_flagged_for_where_it_is_now(
    shared_review: ReviewSession, targets: TargetsDocument
) -> None:
    assert shared_review.surface is not None
    name = "aortic"
    plan = ReviewPlan(targets=_flagged(targets, name, ReviewCode.SITE_STEEP), max_force_n=15.0)
    site = targets.site(name)
    placement = shared_review.surface.place(name, site.up_mm - 5.0, site.across_mm)
    assert placement.tilt_deg < 50.0
    plan.move(name, placement, "nudged")
    # The steep flag described the old place; the new one is not steep.
    assert plan.site(name).review_reasons() == ()
    steep = replace(placement, tilt_deg=70.0)
    plan.move(name, steep, "nudged")
    (reason,) = plan.site(name).review_reasons()
    assert reason.code == ReviewCode.SITE_STEEP
    assert "70 degrees" in reason.message
    # Other flags (about the landmarks, say) stay with the site wherever it goes.
    other = ReviewReason(code=ReviewCode.SITE_UNCERTAIN, subject=name, message="wide")
    doc = replace(
        targets,
        sites=tuple(
            replace(s, needs_review=True, review_reasons=(other,)) if s.name == name else s
            for s in targets.sites
        ),
    )
    plan = ReviewPlan(targets=doc, max_force_n=15.0)
    plan.move(name, placement, "nudged")
    assert plan.site(name).review_reasons() == (other,)
    assert np.array_equal(plan.site(name).position, placement.position)
