"""``processed/registration.json``: the registration stage's output document, written and read.

Schema ``auscult-registration`` 1.0 (``docs/processing.md`` lists every key). Transforms are
4x4 row-major nested lists in metres, ``T_a_b`` mapping points in ``b`` to ``a``. Readers refuse
a newer major version and ignore unknown keys of a newer minor one. The landing stage and
``auscult evaluate`` read the poses back with :func:`read_registration`.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from formats.documents import REGISTRATION
from formats.errors import AuscultError
from formats.geometry import Matrix, check_transform
from formats.session_folder import PROCESSED_DIR, REGISTRATION_FILE
from processing.errors import ProcessingError

if TYPE_CHECKING:
    from pathlib import Path

    from processing.registration.register import RegistrationResult


def _mat(T: Any) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T, dtype=np.float64)]


def _num(x: float) -> float | None:
    """JSON has no NaN: an undefined figure (no correspondences) is written as null."""
    return float(x) if math.isfinite(x) else None


def registration_document(
    result: RegistrationResult,
    *,
    session: dict[str, Any],
    calibration: dict[str, Any],
    surface: dict[str, Any] | None,
    software_version: str = "",
) -> dict[str, Any]:
    """The JSON document of ``result`` (``session``/``calibration``/``surface``: facts to add)."""
    views = [
        {
            "index": v.index,
            "label": v.label,
            "stamp_ns": v.stamp_ns,
            "frames_used": v.frames_used,
            "frames_total": v.frames_total,
            "points": v.points,
            "T_base_tool0": _mat(v.T_base_tool0),
            "T_base_camera_kinematic": _mat(v.T_base_camera_kinematic),
            "T_base_camera": _mat(v.T_base_camera),
            "disagreement": {
                "camera_mm": _num(v.disagreement_mm),
                "camera_deg": _num(v.disagreement_deg),
                "surface_mm": _num(v.surface_disagreement_mm),
            },
        }
        for v in result.views
    ]
    edges = [
        {
            "source": e.source,
            "target": e.target,
            "method": e.method,
            "overlap": _num(e.overlap),
            "fitness": _num(e.fitness),
            "inlier_rmse_mm": _num(e.inlier_rmse_mm),
            "correspondences": e.correspondences,
            "confidence": _num(e.confidence),
            "pruned": e.pruned,
            "final_fitness": _num(e.final_fitness),
            "final_rmse_mm": _num(e.final_rmse_mm),
            "residual_mm": _num(e.residual_mm),
            "residual_deg": _num(e.residual_deg),
        }
        for e in result.edges
    ]
    used = [e for e in result.edges if not e.pruned and math.isfinite(e.final_rmse_mm)]
    return {
        **REGISTRATION.header(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "software_version": software_version,
        "session": session,
        "mode": str(result.mode),
        "calibration": {**calibration, "T_tool0_camera": _mat(result.T_tool0_camera)},
        "parameters": result.params.as_dict(),
        "views": views,
        "edges": edges,
        "residuals": {
            "final_rmse_mm_mean": _num(float(np.mean([e.final_rmse_mm for e in used])))
            if used
            else None,
            "edge_residual_mm_max": _num(max((e.residual_mm for e in used), default=0.0)),
            "edge_residual_deg_max": _num(max((e.residual_deg for e in used), default=0.0)),
            "surface_disagreement_mm_max": _num(
                max((v.surface_disagreement_mm for v in result.views), default=0.0)
            ),
        },
        "hand_eye_suspect": result.hand_eye_suspect,
        "dropped_views": list(result.dropped_views),
        "warnings": list(result.warnings),
        "surface": surface,
        "timings_s": {k: round(v, 4) for k, v in result.timings_s.items()},
    }


@dataclass(frozen=True, kw_only=True, eq=False)
class RegisteredView:
    """One view's poses as ``registration.json`` stores them."""

    index: int
    label: str
    stamp_ns: int
    T_base_tool0: Matrix
    T_base_camera_kinematic: Matrix
    T_base_camera: Matrix


@dataclass(frozen=True, kw_only=True, eq=False)
class RegistrationRecord:
    """What a later stage needs of ``registration.json``."""

    mode: str
    session_sha256: str
    T_tool0_camera: Matrix
    views: tuple[RegisteredView, ...]
    surface_file: str | None
    document: dict[str, Any]

    def view(self, index: int) -> RegisteredView:
        """The view of scan pose ``index``."""
        for v in self.views:
            if v.index == index:
                return v
        raise ProcessingError(f"registration.json has no view {index}")


def read_registration(path: Path) -> RegistrationRecord:
    """Read and check ``registration.json`` (the file, or the session or processed folder)."""
    p = path
    if p.is_dir():
        p = (
            p / REGISTRATION_FILE
            if (p / REGISTRATION_FILE).is_file()
            else p / PROCESSED_DIR / REGISTRATION_FILE
        )
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ProcessingError(
            f"no registration at {p}: run auscult process SESSION --stage registration first"
        ) from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ProcessingError(f"cannot read {p}: {err}; run the registration again") from err
    if not isinstance(doc, dict):
        raise ProcessingError(f"{p} does not hold a JSON object; run the registration again")
    REGISTRATION.check(doc, where=str(p), error=ProcessingError)
    try:
        views = tuple(
            RegisteredView(
                index=int(v["index"]),
                label=str(v.get("label", "")),
                stamp_ns=int(v["stamp_ns"]),
                T_base_tool0=check_transform(v["T_base_tool0"], name="T_base_tool0"),
                T_base_camera_kinematic=check_transform(
                    v["T_base_camera_kinematic"], name="T_base_camera_kinematic"
                ),
                T_base_camera=check_transform(v["T_base_camera"], name="T_base_camera"),
            )
            for v in doc["views"]
        )
        surface = doc.get("surface")
        return RegistrationRecord(
            mode=str(doc["mode"]),
            session_sha256=str(doc["session"]["sha256"]),
            T_tool0_camera=check_transform(
                doc["calibration"]["T_tool0_camera"], name="T_tool0_camera"
            ),
            views=views,
            surface_file=str(surface["file"]) if isinstance(surface, dict) else None,
            document=doc,
        )
    except (KeyError, TypeError, ValueError, AuscultError) as err:
        raise ProcessingError(f"{p} is malformed ({err}); run the registration again") from err
