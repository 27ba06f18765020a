"""Targets revisions: numbered after what exists, never overwriting, readable by every loader."""

from __future__ import annotations

import datetime as dt
import hashlib
from typing import TYPE_CHECKING

import numpy as np

from formats.session_folder import SessionFolder
from formats.targets import ReviewCode, load_targets
from replay.sites import load_targets as replay_load_targets
from review.plan import ReviewPlan
from review.revision import write_revision

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path

    from review.session import ReviewSession


def test_revisions_count_up_and_never_replace_a_file(
    session_dir: Path, make_review: Callable[..., ReviewSession]
) -> None:
    processed = session_dir / "processed"
    review = make_review(session_dir)
    assert review.surface is not None
    base = review.inputs.targets
    plan = ReviewPlan(targets=base, max_force_n=15.0)
    site = base.site("lung_middle_right")
    plan.move(
        "lung_middle_right",
        review.surface.place(site.name, site.up_mm, site.across_mm - 6.0),
        "nudged",
    )
    (processed / "targets-r2.json").write_text("someone else's file")
    (processed / "targets-r7.txt").write_text("not a revision")
    before = {p.name: p.read_bytes() for p in processed.iterdir()}
    assert SessionFolder(processed.parent).next_revision_number() == 3
    when = dt.datetime(2026, 1, 2, 3, 4, 5, tzinfo=dt.UTC)
    path, sha = write_revision(
        session_dir,
        plan,
        base_path="processed/targets.json",
        base_sha256=review.inputs.targets_sha256,
        clinician="Dr Test",
        now=when,
    )
    assert path == "processed/targets-r3.json"
    written = processed / "targets-r3.json"
    assert hashlib.sha256(written.read_bytes()).hexdigest() == sha
    for name, data in before.items():  # nothing that existed was touched
        assert (processed / name).read_bytes() == data
    assert sorted(p.name for p in processed.iterdir() if p.name.startswith(".")) == []

    doc = load_targets(written)
    assert replay_load_targets(written).sha256 == sha
    moved = doc.site("lung_middle_right")
    state = plan.site("lung_middle_right")
    assert np.array_equal(moved.position, state.position)
    assert np.array_equal(moved.normal, state.normal)
    assert np.array_equal(moved.approach, -state.normal)
    assert moved.across_mm == round(site.across_mm - 6.0, 3)
    assert moved.normal_tilt_deg == state.tilt_deg
    assert moved.uncertainty_95_m == site.uncertainty_95_m  # kept as processing estimated it
    assert "moved" in moved.method
    assert "Dr Test" in moved.method
    assert {r.code for r in moved.review_reasons} <= {
        ReviewCode.SITE_STEEP,
        ReviewCode.SITE_UNMEASURED,
        ReviewCode.SITE_UNCERTAIN,
    }
    for other in base.sites:
        if other.name != "lung_middle_right":
            assert np.array_equal(doc.site(other.name).position, other.position)
    assert doc.inputs["revision_of"] == {
        "file": "processed/targets.json",
        "sha256": review.inputs.targets_sha256,
    }
    assert doc.method["review"]["moved"] == ["lung_middle_right"]
    assert doc.created_utc == "2026-01-02T03:04:05+00:00"
    assert doc.session_sha256 == base.session_sha256
