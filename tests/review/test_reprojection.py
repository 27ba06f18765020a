"""Moving sites on the reconstructed surface: nudges, drags, and what counts as off the body."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest
from review_support import table_pixel

from review.errors import EditRefusedError
from review.reprojection import MAX_SURFACE_DISTANCE_M

if TYPE_CHECKING:
    from review.inputs import ColourView
    from review.reprojection import BodySurface
    from review.session import ReviewSession


def _surface(review: ReviewSession) -> BodySurface:
    assert review.surface is not None
    return review.surface


def _middle_view(review: ReviewSession) -> ColourView:
    views = review.inputs.views
    return views[len(views) // 2]


def test_a_nudge_moves_the_site_by_the_step_in_the_body_frame(shared_review: ReviewSession) -> None:
    surface = _surface(shared_review)
    site = shared_review.inputs.targets.site("mitral")
    moved = surface.place("mitral", site.up_mm + 10.0, site.across_mm - 5.0)
    up, across, _ = surface.frame.offsets_mm(moved.position.reshape(1, 3))[0]
    # The site lies on the ray through its planar point along the anterior axis, so its planar
    # offsets are the requested ones to rounding (float32 ray casting: micrometres).
    assert up == pytest.approx(site.up_mm + 10.0, abs=0.01)
    assert across == pytest.approx(site.across_mm - 5.0, abs=0.01)
    assert (moved.up_mm, moved.across_mm) == (site.up_mm + 10.0, site.across_mm - 5.0)
    # ~11 mm of planar motion over a chest that curves a little.
    assert 10.0 < 1e3 * np.linalg.norm(moved.position - site.position) < 14.0
    assert surface.problem(moved.position) is None


def test_a_moved_site_gets_the_surface_normal_there(shared_review: ReviewSession) -> None:
    surface = _surface(shared_review)
    site = shared_review.inputs.targets.site("lung_lower_left")
    moved = surface.place("lung_lower_left", site.up_mm, site.across_mm + 10.0)
    assert np.linalg.norm(moved.normal) == pytest.approx(1.0, abs=1e-9)
    assert float(moved.normal @ surface.frame.anterior) > 0.0  # outwards
    origin = moved.position + 0.1 * moved.normal
    _, normals = surface.height_field.cast(origin.reshape(1, 3), -moved.normal.reshape(1, 3))
    assert float(normals[0] @ moved.normal) == pytest.approx(1.0, abs=1e-3)
    tilt = np.degrees(np.arccos(moved.normal @ surface.frame.anterior))
    assert moved.tilt_deg == pytest.approx(tilt, abs=1e-6)
    # Further towards the side of the chest the surface turns away from the anterior axis.
    assert moved.tilt_deg > site.normal_tilt_deg
    assert not np.allclose(moved.normal, site.normal)


def test_dropping_a_site_where_it_is_drawn_puts_it_back_in_place(
    shared_review: ReviewSession,
) -> None:
    surface = _surface(shared_review)
    checked = 0
    for view in shared_review.inputs.views:
        w, h = view.size
        for site in shared_review.inputs.targets.sites:
            u, v = view.project(site.position.reshape(1, 3))[0]
            if not (0 <= u < w and 0 <= v < h):
                continue
            placed = surface.place_at_pixel(site.name, view, float(u), float(v))
            # The pixel's ray meets the surface where processing placed the site; re-projecting
            # along the anterior axis lands on the same point (float32 casting: < 0.1 mm).
            assert 1e3 * np.linalg.norm(placed.position - site.position) < 0.1, site.name
            checked += 1
    assert checked >= len(shared_review.inputs.targets.sites)


def test_a_drag_moves_the_site_to_what_the_pixel_sees(shared_review: ReviewSession) -> None:
    surface = _surface(shared_review)
    view = _middle_view(shared_review)
    site = shared_review.inputs.targets.site("tricuspid")
    u, v = view.project(site.position.reshape(1, 3))[0]
    assert 0 <= u < view.size[0]
    assert 0 <= v < view.size[1]
    placed = surface.place_at_pixel("tricuspid", view, float(u) + 40.0, float(v) + 25.0)
    new_uv = view.project(placed.position.reshape(1, 3))[0]
    # Seen from the camera the new site lies under the dropped pixel (front-facing chest: the
    # anterior re-projection moves it along the surface by well under a millimetre = 2 px).
    assert np.linalg.norm(new_uv - [u + 40.0, v + 25.0]) < 2.0
    assert 1e3 * np.linalg.norm(placed.position - site.position) > 10.0


def test_a_drag_onto_the_table_is_refused(shared_review: ReviewSession) -> None:
    surface = _surface(shared_review)
    view = _middle_view(shared_review)
    u, v = table_pixel(shared_review, view)
    with pytest.raises(EditRefusedError, match="not connected to the patient"):
        surface.place_at_pixel("mitral", view, u, v)


def test_pixels_off_the_image_and_offsets_off_the_map_are_refused(
    shared_review: ReviewSession,
) -> None:
    surface = _surface(shared_review)
    view = _middle_view(shared_review)
    w, h = view.size
    for u, v in ((-1.0, 10.0), (w + 5.0, 10.0), (10.0, float(h)), (float("nan"), 1.0)):
        with pytest.raises(EditRefusedError, match="outside view"):
            surface.place_at_pixel("mitral", view, u, v)
    with pytest.raises(EditRefusedError, match="outside what a site may be"):
        surface.place("mitral", 0.0, 301.0)
    # Beyond the scanned chest's side but inside the map's range: nothing there (or the table).
    with pytest.raises(EditRefusedError, match=r"off the scanned body|not connected|lies"):
        surface.place("mitral", -20.0, 290.0)


def test_off_surface_positions_are_named_with_their_distance(shared_review: ReviewSession) -> None:
    surface = _surface(shared_review)
    site = shared_review.inputs.targets.site("aortic")
    assert surface.problem(site.position) is None
    above = site.position + 0.02 * site.normal
    why = surface.problem(above)
    assert why is not None
    assert "mm from the reconstructed surface" in why
    assert float(why.split(" mm")[0].split()[-1]) > 1e3 * MAX_SURFACE_DISTANCE_M
    assert surface.problem(np.array([np.nan, 0.0, 0.0])) is not None
