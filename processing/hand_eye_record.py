"""``processed/hand_eye.json``: a hand-eye calibration's result, as written beside its session."""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from formats.documents import HAND_EYE
from formats.geometry import invert, matrix_to_pose_vector, rotation_angle

if TYPE_CHECKING:
    from formats.geometry import Matrix
    from processing.calibration_views import CalibrationSession
    from processing.hand_eye import HandEyeResult


def _mat(T: Matrix) -> list[list[float]]:
    return [[float(v) for v in row] for row in np.asarray(T)]


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def difference(A: Matrix, B: Matrix) -> tuple[float, float]:
    """Translation (mm) and rotation (deg) of ``inv(A) @ B``."""
    D = invert(A) @ B
    return float(np.linalg.norm(D[:3, 3]) * 1000.0), math.degrees(rotation_angle(D[:3, :3]))


def hand_eye_document(
    result: HandEyeResult, session: CalibrationSession, *, software_version: str = ""
) -> dict[str, Any]:
    """The JSON document of a calibration (schema ``auscult-hand-eye`` 1.0)."""
    d_mm, d_deg = difference(session.calibration.T_tool0_camera, result.T_tool0_camera)
    return {
        **HAND_EYE.header(),
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "software_version": software_version,
        "session": {
            "file": session.path.name,
            "sha256": session.sha256,
            "session_id": session.info.session_id,
        },
        "target": session.target.as_dict(),
        "T_tool0_camera": _mat(result.T_tool0_camera),
        "T_tool0_camera_pose": [float(v) for v in matrix_to_pose_vector(result.T_tool0_camera)],
        "T_tool0_color": _mat(result.T_tool0_color),
        "T_base_board": _mat(result.T_base_board),
        "reprojection_rms_px": result.rms_px,
        "uncertainty": {
            "sigma_translation_mm": [float(v) for v in result.sigma_translation_mm],
            "sigma_rotation_deg": [float(v) for v in result.sigma_rotation_deg],
            "bootstrap_translation_mm": _num(result.bootstrap_translation_mm),
            "bootstrap_rotation_deg": _num(result.bootstrap_rotation_deg),
            "bootstrap_samples": result.bootstrap_samples,
        },
        "initial_method": result.initial_method,
        "methods": [
            {
                "name": m.name,
                "T_tool0_camera": _mat(m.T_tool0_camera),
                "reprojection_rms_px": m.reprojection_rms_px,
                "from_refined_mm": m.translation_from_final_mm,
                "from_refined_deg": m.rotation_from_final_deg,
            }
            for m in result.methods
        ],
        "views": [
            {
                "index": v.index,
                "label": v.label,
                "corners": v.corners,
                "pnp_rms_px": v.pnp_rms_px,
                "refined_rms_px": v.refined_rms_px,
            }
            for v in result.views
        ],
        "poses_total": session.poses_total,
        "dropped": list(result.dropped),
        "warnings": list(session.warnings),
        "change_from_session_calibration": {"translation_mm": d_mm, "rotation_deg": d_deg},
    }
