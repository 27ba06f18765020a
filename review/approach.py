"""The approach plan of the sites as they stand: what replay would do, checked the same way.

The page asks for it on demand (it takes seconds): the enabled sites with their forces go
through :func:`replay.plan.build_plan` with the rig's limits and calibration, from the arm's
reference home configuration, exactly as ``auscult replay --plan-only`` plans them. A site the
robot cannot reach, or a path that would pass too close to the body, shows up here as the
plan check's own message before anyone approves it. The replay plans again from the arm's
actual joints; this is a preview, not a promise.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from replay.errors import PlanError, ReplayError
from replay.plan import PlanInputs, build_plan
from replay.sites import SiteTarget
from rig.scan_poses import HOME_Q_REFERENCE

if TYPE_CHECKING:
    from replay.config import ReplayConfig
    from replay.surface import Surface
    from review.plan import ReviewPlan
    from rig.config import RigConfig


def approach_plan(
    plan: ReviewPlan, surface: Surface, rig: RigConfig, config: ReplayConfig
) -> dict[str, Any]:
    """The plan of ``plan``'s enabled sites as JSON for the page (``ok`` false with the error)."""
    chosen = plan.enabled
    version = plan.version
    if not chosen:
        return {"ok": False, "version": version, "error": "no site is enabled", "sites": {}}
    sites = [
        (
            SiteTarget(
                name=s.name,
                position=np.array(s.position, dtype=np.float64),
                normal=np.array(s.normal, dtype=np.float64),
                approach=-np.array(s.normal, dtype=np.float64),
                uncertainty_m=s.original.uncertainty_95_m,
            ),
            s.force_n,
        )
        for s in chosen
    ]
    try:
        result = build_plan(
            PlanInputs(
                sites=sites,
                surface=surface,
                limits=rig.safety,
                T_tool0_stethoscope=rig.calibration.T_tool0_stethoscope,
                T_tool0_camera=rig.calibration.T_tool0_camera,
                start_q=HOME_Q_REFERENCE,
                config=config,
            )
        )
    except (PlanError, ReplayError) as err:
        return {"ok": False, "version": version, "error": str(err), "sites": {}}
    out = {}
    for s in result.sites:
        moves = s.moves
        standoff = float(np.linalg.norm(s.T_base_approach[:3, 3] - s.contact_point))
        out[s.name] = {
            "standoff_mm": 1e3 * standoff,
            "descent_mm": 1e3 * s.descent.length_m,
            "min_clearance_mm": 1e3 * min(m.body_clearance_m for m in moves),
            "moves": len(moves),
            "duration_s": result.site_duration_s(s),
            "force_n": s.force_n,
        }
    return {
        "ok": True,
        "version": version,
        "error": "",
        "sites": out,
        "total_s": result.duration_s,
        "transit_z_mm": 1e3 * result.transit_z_m,
    }
