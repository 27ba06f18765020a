"""The JSON the page draws: the same document for the live page and the static report.

All geometry is done here, in Python, with the same projections the processing overlays use
(:meth:`review.inputs.ColourView.project`): per view the pixel positions of the
landmarks, the nipple line and midline, and every site with its uncertainty circle and normal;
in 3D (millimetres, ``base``) a thinned surface cloud, and per site its normal and uncertainty
circle in the tangent plane. The page's script only draws what it is given, so what the browser
shows and what the tests check are the same numbers.

Sites are listed with the ones that need a look first (flags, then moved, then the rest, each in
map order); so are the session-level reasons.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Final

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable

    from formats.geometry import Vector
    from review.inputs import ColourView, ReviewInputs
    from review.plan import ReviewPlan, SiteState

NORMAL_LENGTH_M: Final = 0.03
"""Length of the drawn normals (a stethoscope head's height: long enough to see the tilt)."""
CIRCLE_POINTS: Final = 33
SURFACE_VOXEL_M: Final = 0.005
"""The 3D view's cloud is thinned to one point per 5 mm cell (about 20 000 points for a chest
and its surroundings: smooth to rotate in a browser, dense enough to read the shape)."""
BEHIND_CHEST_M: Final = 0.12
"""Cloud points this far behind the nipple plane (the table the patient lies on) are left out of
the 3D view; sites and landmarks are never behind it. The whole cloud is used for everything
else."""
MIDLINE_ABOVE_M: Final = 0.08
"""The midline is drawn from the navel to this far above the nipple midpoint (as the overlays)."""


def _mm(v: Vector) -> list[float]:
    return [round(1e3 * float(x), 2) for x in np.asarray(v, dtype=np.float64)]


def _finite(uv: np.ndarray, view: ColourView) -> bool:
    w, h = view.size
    return bool(np.all(np.isfinite(uv)) and -w <= uv[0] <= 2 * w and -h <= uv[1] <= 2 * h)


def _circle(centre: Vector, normal: Vector, radius: float) -> np.ndarray:
    """Points (CIRCLE_POINTS, 3) of a circle of ``radius`` around ``centre`` facing ``normal``."""
    n = np.asarray(normal, dtype=np.float64)
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a = np.cross(n, helper)
    a /= float(np.linalg.norm(a))
    b = np.cross(n, a)
    t = np.linspace(0.0, 2.0 * math.pi, CIRCLE_POINTS)
    circle: np.ndarray = np.asarray(centre) + radius * (
        np.outer(np.cos(t), a) + np.outer(np.sin(t), b)
    )
    return circle


def _order(s: SiteState) -> int:
    if s.review_reasons():
        return 0
    return 1 if s.moved else 2


def _references(inputs: ReviewInputs) -> dict[str, str]:
    sites = inputs.targets.site_map.get("sites", [])
    out = {}
    if isinstance(sites, list):
        for s in sites:
            if isinstance(s, dict) and isinstance(s.get("name"), str):
                out[s["name"]] = str(s.get("reference", ""))
    return out


def site_json(
    s: SiteState, reference: str, problem: str | None, approach: dict[str, Any] | None
) -> dict[str, Any]:
    """One site card's data."""
    o = s.original
    reasons = s.review_reasons()
    return {
        "name": s.name,
        "reference": reference,
        "groups": list(o.groups),
        "enabled": s.enabled,
        "force_n": s.force_n,
        "position_mm": _mm(s.position),
        "normal": [round(float(x), 4) for x in s.normal],
        "up_mm": round(s.up_mm, 1),
        "across_mm": round(s.across_mm, 1),
        "tilt_deg": round(s.tilt_deg, 1),
        "uncertainty_mm": round(1e3 * o.uncertainty_95_m, 1),
        "uncertainty_components_mm": {
            k: round(1e3 * v, 1) for k, v in o.uncertainty_components_m.items()
        },
        "tolerance_mm": o.tolerance_mm,
        "moved": s.moved,
        "moved_mm": round(s.moved_mm, 1),
        "moved_by": s.moved_by,
        "original": {
            "position_mm": _mm(o.position),
            "up_mm": o.up_mm,
            "across_mm": o.across_mm,
            "tilt_deg": round(o.normal_tilt_deg, 1),
        },
        "needs_review": bool(reasons),
        "review_reasons": [r.as_dict() for r in reasons],
        "acknowledged": s.acknowledged,
        "reason": s.reason,
        "problem": problem,
        "method": o.method,
        "approach": approach,
    }


def view_json(view: ColourView, inputs: ReviewInputs, plan: ReviewPlan) -> dict[str, Any]:
    """What to draw over one colour view (pixels)."""
    w, h = view.size
    landmarks = []
    for name, lm in inputs.targets.landmarks.items():
        uv = view.project(np.reshape(lm.position, (1, 3)))[0]
        if _finite(uv, view):
            landmarks.append({"name": name, "u": float(uv[0]), "v": float(uv[1])})
    lines = []
    lms, frame = inputs.targets.landmarks, inputs.targets.body_frame
    if frame is not None and {"nipple_left", "nipple_right", "navel"} <= set(lms):
        top = frame["origin"] + MIDLINE_ABOVE_M * frame["up"]
        pairs = (
            ("nipple line", lms["nipple_left"].position, lms["nipple_right"].position),
            ("midline", lms["navel"].position, top),
        )
        for label, a, b in pairs:
            uv = view.project(np.stack([a, b]))
            if _finite(uv[0], view) and _finite(uv[1], view):
                lines.append({"label": label, "points": [[float(x) for x in p] for p in uv]})
    sites = []
    for s in plan.sites.values():
        uv = view.project(np.stack([s.position, s.position + NORMAL_LENGTH_M * s.normal]))
        if not (_finite(uv[0], view) and 0 <= uv[0][0] < w and 0 <= uv[0][1] < h):
            continue
        entry: dict[str, Any] = {
            "name": s.name,
            "u": float(uv[0][0]),
            "v": float(uv[0][1]),
            "r_px": float(s.original.uncertainty_95_m * view.pixel_scale(s.position)),
            "normal_uv": [float(x) for x in uv[1]] if _finite(uv[1], view) else None,
            "enabled": s.enabled,
            "needs_review": bool(s.review_reasons()),
            "original_uv": None,
        }
        if s.moved:
            ouv = view.project(np.reshape(s.original.position, (1, 3)))[0]
            entry["original_uv"] = [float(x) for x in ouv] if _finite(ouv, view) else None
        sites.append(entry)
    return {
        "index": view.index,
        "label": view.label,
        "width": w,
        "height": h,
        "has_overlay": view.overlay is not None,
        "landmarks": landmarks,
        "lines": lines,
        "sites": sites,
    }


def surface_json(inputs: ReviewInputs) -> dict[str, Any]:
    """The thinned surface cloud for the 3D view (mm, colours as ``#rrggbb``)."""
    P = inputs.surface_points
    cells = np.floor(P / SURFACE_VOXEL_M).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)
    keep = np.sort(first)
    frame = inputs.targets.body_frame
    if frame is not None:
        depth = (P[keep] - frame["origin"]) @ frame["anterior"]
        keep = keep[depth > -BEHIND_CHEST_M]
    Q = np.round(1e3 * P[keep], 1)
    if inputs.surface_colours is not None:
        rgb = np.clip(np.round(255 * inputs.surface_colours[keep]), 0, 255).astype(int)
        colours = [f"#{r:02x}{g:02x}{b:02x}" for r, g, b in rgb]
    else:
        colours = []
    return {"x": Q[:, 0].tolist(), "y": Q[:, 1].tolist(), "z": Q[:, 2].tolist(), "colors": colours}


def scene_json(inputs: ReviewInputs, plan: ReviewPlan) -> dict[str, Any]:
    """Sites, normals, uncertainty circles and landmarks in 3D (mm)."""
    sites = []
    for s in plan.sites.values():
        circle = _circle(s.position, s.normal, s.original.uncertainty_95_m)
        sites.append(
            {
                "name": s.name,
                "position": _mm(s.position),
                "normal_tip": _mm(s.position + NORMAL_LENGTH_M * s.normal),
                "circle": [[round(1e3 * float(c), 2) for c in circle[:, k]] for k in range(3)],
                "enabled": s.enabled,
                "needs_review": bool(s.review_reasons()),
                "original": _mm(s.original.position) if s.moved else None,
            }
        )
    landmarks = [
        {"name": n, "position": _mm(lm.position), "uncertainty_mm": 1e3 * lm.uncertainty_95_m}
        for n, lm in inputs.targets.landmarks.items()
    ]
    frame = inputs.targets.body_frame
    axes = (
        {}
        if frame is None
        else {k: [round(float(x), 4) for x in frame[k]] for k in ("up", "anterior", "across")}
    )
    return {"sites": sites, "landmarks": landmarks, **axes}


def _default_view(views: list[dict[str, Any]]) -> int | None:
    """The view shown large first: the one that sees most sites (the middle one of equals)."""
    if not views:
        return None
    most = max(len(v["sites"]) for v in views)
    best = [v["index"] for v in views if len(v["sites"]) == most]
    return int(best[len(best) // 2])


def page_json(
    inputs: ReviewInputs,
    plan: ReviewPlan,
    *,
    off_surface: Callable[[Vector], str | None],
    extra: dict[str, Any],
    approach: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The whole page document (``extra``: registration, health, limits, decision state)."""
    references = _references(inputs)
    approach_sites = approach.get("sites", {}) if approach else {}
    current = approach is not None and approach.get("version") == plan.version
    ordered = sorted(plan.sites.values(), key=_order)
    doc = inputs.targets
    views = [view_json(v, inputs, plan) for v in inputs.views]
    return {
        "session": {
            "folder": inputs.session_dir.name,
            **inputs.session_record,
            "sha256": inputs.session_sha256,
        },
        "targets": {
            "path": inputs.targets_path,
            "sha256": inputs.targets_sha256,
            "created_utc": doc.created_utc,
            "needs_review": doc.needs_review,
            "review_reasons": [
                {**r.as_dict(), "index": i, "acknowledged": i in plan.acknowledged_session}
                for i, r in enumerate(doc.review_reasons)
            ],
            "unplaced": [{"name": u.name, **u.reason.as_dict()} for u in doc.unplaced],
            "site_map": doc.site_map.get("name", ""),
        },
        "plan": {
            "version": plan.version,
            "default_force_n": plan.default_force_n,
            "max_force_n": plan.max_force_n,
            "problems": plan.problems(off_surface),
            "approach": None if approach is None else {**approach, "current": current},
        },
        "sites": [
            site_json(
                s,
                references.get(s.name, ""),
                off_surface(s.position) if s.moved else None,
                approach_sites.get(s.name) if current else None,
            )
            for s in ordered
        ],
        "views": views,
        "default_view": _default_view(views),
        "scene": scene_json(inputs, plan),
        **extra,
    }
