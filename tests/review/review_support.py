"""Helpers shared by the review tests (imported by name; fixtures live in conftest.py)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rig.config import RigConfig
from rig.ur.config import UrConfig

if TYPE_CHECKING:
    from review.inputs import ColourView
    from review.session import ReviewSession


def default_rig() -> RigConfig:
    """The rig config replay uses when none is given (default safety limits)."""
    return RigConfig(ur=UrConfig(host="127.0.0.1"))


def table_pixel(review: ReviewSession, view: ColourView) -> tuple[float, float]:
    """A pixel of ``view`` that sees the table beside the patient (not the patient).

    Table points are cloud points far behind the nipple plane and level with the chest (within
    150 mm of the body frame's origin along the body: beside the patient, not beyond the torso's
    end, where a site's offsets are refused first); of those that project into the image, one
    whose camera ray meets the surface at the point itself (so nothing of the body hides it)
    is returned.
    """
    surface = review.surface
    assert surface is not None
    P = review.inputs.surface_points
    rel = P - surface.frame.origin
    table = P[(rel @ surface.frame.anterior < -0.12) & (np.abs(rel @ surface.frame.up) < 0.15)]
    uv = view.project(table)
    w, h = view.size
    inside = (uv[:, 0] > 40) & (uv[:, 0] < w - 40) & (uv[:, 1] > 40) & (uv[:, 1] < h - 40)
    for point, (u, v) in zip(table[inside][::50], uv[inside][::50], strict=True):
        origin, direction = view.ray(float(u), float(v))
        t, _ = surface.height_field.cast(origin.reshape(1, 3), direction.reshape(1, 3))
        if np.isfinite(t[0]) and abs(float(t[0]) - float(np.linalg.norm(point - origin))) < 0.01:
            return float(u), float(v)
    msg = f"view {view.index} sees no table"
    raise AssertionError(msg)
