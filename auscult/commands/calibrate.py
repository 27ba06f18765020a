"""``auscult calibrate hand-eye SESSION``: measure ``T_tool0_camera``, store it in the rig config.

Thin: load the calibration session's board views (``processing.calibration_views``), solve
(``processing.hand_eye``), print methods, result, residuals and uncertainty, write
``SESSION/processed/hand_eye.json``; with ``--rig rig.toml --write`` put the result into the rig
config's ``[calibration]`` table, which ``auscult record`` writes into new sessions and
``auscult process --rig`` applies to old ones.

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
from pathlib import Path  # noqa: TC003 - typer reads the annotations at run time
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer
from rich.markup import escape
from rich.table import Table

from auscult import __version__
from auscult.commands.process import _progress
from auscult.console import console, err_console
from formats.geometry import matrix_to_pose_vector
from formats.session_folder import HAND_EYE_FILE
from processing.calibration_views import load_calibration_session
from processing.errors import ProcessingError
from processing.hand_eye import calibrate_hand_eye, rotvec_deg
from processing.hand_eye_record import difference, hand_eye_document
from processing.stage_registration import processed_dir
from processing.staged_files import StagedFiles

if TYPE_CHECKING:
    from formats.geometry import Matrix
    from formats.metadata import Calibration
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


def _print(result: HandEyeResult, recorded: Matrix, poses: int) -> None:
    methods = Table(title="closed-form methods (cv2.calibrateHandEye)", title_justify="left")
    for col in ("method", "reprojection px", "from refined mm", "deg"):
        methods.add_column(col, justify="left" if col == "method" else "right")
    for m in result.methods:
        start = " (start)" if m.name == result.initial_method else ""
        methods.add_row(
            m.name + start,
            f"{m.reprojection_rms_px:.3f}",
            f"{m.translation_from_final_mm:.3f}",
            f"{m.rotation_from_final_deg:.4f}",
        )
    console.print(methods)
    views = Table(title="views", title_justify="left")
    for col in ("view", "label", "corners", "own PnP px", "refined px"):
        views.add_column(col, justify="left" if col == "label" else "right")
    for v in result.views:
        views.add_row(
            str(v.index),
            escape(v.label),
            str(v.corners),
            f"{v.pnp_rms_px:.3f}",
            f"{v.refined_rms_px:.3f}",
        )
    console.print(views)
    p = matrix_to_pose_vector(result.T_tool0_camera)
    rv = rotvec_deg(result.T_tool0_camera)
    d_mm, d_deg = difference(recorded, result.T_tool0_camera)
    console.print(
        f"[bold]T_tool0_camera[/] (depth optical frame in tool0) from {len(result.views)} of "
        f"{poses} poses:\n"
        f"  position {np.round(p[:3] * 1000.0, 3).tolist()} mm, rotation vector "
        f"{np.round(rv, 4).tolist()} deg\n"
        f"  reprojection RMS {result.rms_px:.3f} px\n"
        f"  1-sigma: Jacobian {np.round(result.sigma_translation_mm, 3).tolist()} mm, "
        f"{np.round(result.sigma_rotation_deg, 4).tolist()} deg; bootstrap over views "
        f"{result.bootstrap_translation_mm:.3f} mm, {result.bootstrap_rotation_deg:.4f} deg\n"
        f"  differs from the session's calibration by {d_mm:.2f} mm, {d_deg:.3f} deg",
        highlight=False,
    )
    for d in result.dropped:
        err_console.print(f"[yellow]warning:[/] dropped {escape(d)}", highlight=False)


def register(calibrate: typer.Typer) -> None:
    """Add ``hand-eye`` to the ``calibrate`` group."""
    calibrate.command("hand-eye")(hand_eye_command)


def hand_eye_command(
    session: Annotated[
        Path,
        typer.Argument(help="A calibration session folder (ChArUco board).", show_default=False),
    ],
    rig: Annotated[
        Path | None,
        typer.Option(help="The rig config to update with --write.", dir_okay=False),
    ] = None,
    write: Annotated[
        bool, typer.Option("--write", help="Write the result into --rig's [calibration].")
    ] = False,
    bootstrap: Annotated[
        int, typer.Option(help="Bootstrap resamples for the uncertainty (0: skip).", min=0)
    ] = 30,
) -> None:
    """Estimate T_tool0_camera from a ChArUco board seen from many robot poses.

    Prints the OpenCV methods compared, the refined result with its residuals and uncertainty;
    writes SESSION/processed/hand_eye.json. Example:
    auscult calibrate hand-eye sessions/calib-01 --rig rig.toml --write
    """
    if write and rig is None:
        raise ProcessingError("--write needs --rig rig.toml: the file to write the result into")
    if rig is not None and not rig.is_file():
        raise ProcessingError(f"the rig config {rig} does not exist")
    with _progress("board detection") as bar:
        cal_session = load_calibration_session(session, progress=bar)
    for w in cal_session.warnings:
        err_console.print(f"[yellow]warning:[/] {escape(w)}", highlight=False, soft_wrap=True)
    with _progress("calibration") as bar:
        result = calibrate_hand_eye(
            cal_session.views,
            cal_session.target,
            cal_session.camera,
            bootstrap=bootstrap,
            progress=bar,
        )
    _print(result, cal_session.calibration.T_tool0_camera, cal_session.poses_total)
    out = processed_dir(cal_session.path)
    with StagedFiles(out) as staged:
        staged.write_json(
            HAND_EYE_FILE, hand_eye_document(result, cal_session, software_version=__version__)
        )
        staged.commit()
    console.print(f"wrote {out / HAND_EYE_FILE}", highlight=False)
    if write and rig is not None:
        sigma = result.bootstrap_translation_mm
        notes = (
            f"auscult calibrate hand-eye {cal_session.info.session_id} "
            f"(sha256 {cal_session.sha256[:12]}): {len(result.views)} views, "
            f"{result.rms_px:.2f} px RMS, 1-sigma "
            f"{sigma if math.isfinite(sigma) else float('nan'):.2f} mm / "
            f"{result.bootstrap_rotation_deg:.3f} deg"
        )
        write_rig_calibration(rig, result, notes=notes, fallback=cal_session.calibration)
        console.print(
            f"updated \\[calibration] in {escape(str(rig))} (previous version: {rig.name}.bak)",
            highlight=False,
        )
