"""Hand-eye calibration of a session, stored in ``processed/hand_eye.json`` and the rig config.

What ``auscult calibrate hand-eye SESSION`` runs: load the calibration session's board views
(:mod:`processing.calibration_views`), solve (:mod:`processing.hand_eye`), write
``SESSION/processed/hand_eye.json`` (:func:`write_hand_eye`); with ``--rig rig.toml --write``
put the result into the rig config's ``[calibration]`` table (:func:`write_rig_calibration`),
which ``auscult record`` writes into new sessions and ``auscult process --rig`` applies to old
ones.

The rig config is edited as text, key by key, so its comments and layout survive: in
``[calibration]`` the keys ``T_tool0_camera`` (a UR pose vector), ``source = "hand-eye"``,
``calibrated_on`` and ``notes`` are replaced (or added); everything else stays as it was. The
result is parsed back with ``tomllib`` and ``rig.config.calibration_from_toml`` before the file
is replaced (atomically, with the previous version kept as ``rig.toml.bak``).
"""

from __future__ import annotations

import datetime as dt
import json
import math
import re
import tomllib
from typing import TYPE_CHECKING

import numpy as np

from formats.geometry import matrix_to_pose_vector
from formats.session_folder import HAND_EYE_FILE
from processing.errors import ProcessingError
from processing.hand_eye_record import hand_eye_document
from processing.registration.stage import processed_dir
from processing.staged_files import StagedFiles

if TYPE_CHECKING:
    from pathlib import Path

    from formats.geometry import Matrix
    from formats.metadata import Calibration
    from processing.calibration_views import CalibrationSession
    from processing.hand_eye import HandEyeResult

_TABLE = re.compile(r"^\s*\[\s*([A-Za-z0-9_.-]+)\s*\]\s*(#.*)?$")


def _value_end(lines: list[str], start: int) -> int:
    """Index after the last line of the value that starts on ``lines[start]`` (arrays may span)."""
    depth = 0
    for k in range(start, len(lines)):
        text = lines[k].split("#", 1)[0] if '"' not in lines[k] else lines[k]
        depth += text.count("[") - text.count("]")
        if depth <= 0:
            return k + 1
    return len(lines)


def _toml_string(text: str) -> str:
    return json.dumps(text)  # a TOML basic string is a JSON string for these characters


def calibration_toml(
    original: str,
    *,
    T_tool0_camera: Matrix,
    calibrated_on: str,
    notes: str,
    fallback: Calibration,
) -> str:
    """``original`` with its ``[calibration]`` camera keys replaced (see the module docstring).

    ``fallback`` supplies ``T_tool0_stethoscope`` when the file has no ``[calibration]`` table
    at all (the table needs it).
    """
    pose = ", ".join(repr(float(v)) for v in matrix_to_pose_vector(T_tool0_camera))
    values = {
        "T_tool0_camera": f"[{pose}]",
        "source": _toml_string("hand-eye"),
        "calibrated_on": _toml_string(calibrated_on),
        "notes": _toml_string(notes),
    }
    lines = original.splitlines()
    header = next(
        (
            k
            for k, line in enumerate(lines)
            if (m := _TABLE.match(line)) and m.group(1) == "calibration"
        ),
        None,
    )
    if header is None:
        steth = ", ".join(
            repr(float(v)) for v in matrix_to_pose_vector(fallback.T_tool0_stethoscope)
        )
        block = ["", "[calibration]", f"T_tool0_stethoscope = [{steth}]"]
        block += [f"{k} = {v}" for k, v in values.items()]
        return "\n".join([*lines, *block]) + "\n"
    end = next((k for k in range(header + 1, len(lines)) if _TABLE.match(lines[k])), len(lines))
    body = lines[header + 1 : end]
    out: list[str] = []
    k = 0
    done = set()
    while k < len(body):
        key = re.match(r"^\s*([A-Za-z0-9_]+)\s*=", body[k])
        if key and key.group(1) in values:
            stop = _value_end(body, k)
            out.append(f"{key.group(1)} = {values[key.group(1)]}")
            done.add(key.group(1))
            k = stop
            continue
        out.append(body[k])
        k += 1
    missing = [f"{name} = {v}" for name, v in values.items() if name not in done]
    return "\n".join([*lines[: header + 1], *missing, *out, *lines[end:]]) + "\n"


def write_rig_calibration(
    rig: Path, result: HandEyeResult, *, notes: str, fallback: Calibration
) -> None:
    """Replace the camera calibration in ``rig`` (validated, atomic, ``.bak`` kept)."""
    from rig.config import calibration_from_toml  # noqa: PLC0415 - rig only for --write

    try:
        original = rig.read_text(encoding="utf-8")
    except OSError as err:
        raise ProcessingError(f"cannot read the rig config {rig}: {err}") from err
    text = calibration_toml(
        original,
        T_tool0_camera=result.T_tool0_camera,
        calibrated_on=dt.datetime.now(dt.UTC).date().isoformat(),
        notes=notes,
        fallback=fallback,
    )
    try:
        cal = calibration_from_toml(tomllib.loads(text)["calibration"])
    except (tomllib.TOMLDecodeError, KeyError) as err:
        raise ProcessingError(
            f"editing {rig} would not give a valid [calibration] table ({err}); fix the file "
            "by hand (see examples/rig.toml) and run again"
        ) from err
    if not np.allclose(cal.T_tool0_camera, result.T_tool0_camera, atol=1e-9):
        raise ProcessingError(f"{rig}: the written T_tool0_camera does not read back; not saved")
    tmp = rig.with_name(f".{rig.name}.partial")
    tmp.write_text(text, encoding="utf-8")
    rig.with_name(rig.name + ".bak").write_text(original, encoding="utf-8")
    tmp.replace(rig)


def calibration_notes(result: HandEyeResult, cal_session: CalibrationSession) -> str:
    """The ``notes`` written into the rig config: where the calibration came from, how good."""
    sigma = result.bootstrap_translation_mm
    return (
        f"auscult calibrate hand-eye {cal_session.info.session_id} "
        f"(sha256 {cal_session.sha256[:12]}): {len(result.views)} views, "
        f"{result.rms_px:.2f} px RMS, 1-sigma "
        f"{sigma if math.isfinite(sigma) else float('nan'):.2f} mm / "
        f"{result.bootstrap_rotation_deg:.3f} deg"
    )


def write_hand_eye(
    result: HandEyeResult, cal_session: CalibrationSession, *, software_version: str
) -> Path:
    """Write ``processed/hand_eye.json`` (all-or-nothing); the path written."""
    out = processed_dir(cal_session.path)
    with StagedFiles(out) as staged:
        staged.write_json(
            HAND_EYE_FILE,
            hand_eye_document(result, cal_session, software_version=software_version),
        )
        staged.commit()
    return out / HAND_EYE_FILE
