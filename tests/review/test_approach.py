"""The approach plan the page previews: replay's own planner on the sites as they stand."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

if TYPE_CHECKING:
    from collections.abc import Callable
    from pathlib import Path

    from review.session import ReviewSession


def test_the_approach_plan_covers_the_enabled_sites_as_moved(
    session_dir: Path, make_review: Callable[..., ReviewSession]
) -> None:
    review = make_review(session_dir)
    keep = ["tricuspid", "mitral"]
    for name in review.plan.sites:
        if name not in keep:
            review.update(name, enabled=False)
    review.nudge("mitral", -5.0, 0.0)
    review.update("mitral", force_n=8.0)
    plan = review.compute_approach()
    assert plan["ok"], plan["error"]
    assert plan["version"] == review.plan.version
    assert list(plan["sites"]) == keep
    mitral = plan["sites"]["mitral"]
    assert mitral["force_n"] == 8.0
    # Stand-off: replay's 30 mm plus the site's 95 % radius (replay.config.PlanConfig).
    radius_mm = 1e3 * review.plan.site("mitral").original.uncertainty_95_m
    assert mitral["standoff_mm"] == pytest.approx(30.0 + radius_mm, abs=0.01)
    assert mitral["duration_s"] > 5.0  # includes the 5 s dwell
    assert plan["total_s"] > sum(s["duration_s"] for s in plan["sites"].values())
    state = review.state()
    cards = {s["name"]: s for s in state["sites"]}
    assert cards["mitral"]["approach"] == mitral
    assert cards["aortic"]["approach"] is None
    assert state["plan"]["approach"]["current"]
    # After any change the preview is marked as stale and no card shows it.
    review.update("tricuspid", force_n=6.0)
    state = review.state()
    assert not state["plan"]["approach"]["current"]
    assert all(s["approach"] is None for s in state["sites"])
    assert np.isfinite(plan["transit_z_mm"])


def test_no_enabled_site_has_no_plan(
    session_dir: Path, make_review: Callable[..., ReviewSession]
) -> None:
    review = make_review(session_dir)
    for name in review.plan.sites:
        review.update(name, enabled=False)
    plan = review.compute_approach()
    assert not plan["ok"]
    assert "no site" in plan["error"]
