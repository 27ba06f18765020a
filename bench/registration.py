"""``auscult bench registration``: the paper's registration experiment on the virtual rig; speed.

The paper (§II-E, §III-A, Figs. 8-9) scanned its mannequin from five positions at 250, 300 and
350 mm, registered with and without the camera pose feedback, twelve trials each. Here, on the
virtual rig (MakeHuman male by default, L515 noise, breathing), with a camera mounted 2 mm /
0.5 deg away from its CAD pose:

1. **Calibration**: the hand-eye routine (board on the bed, ``--calibration-poses`` views),
   ``processing.hand_eye``; its error against the true mounting.
2. **Accuracy**: heights x ``--seeds`` placements x modes (``kinematic``, ``multiway`` = with
   pose feedback, ``global`` = without) x hand-eye (``nominal`` CAD, ``calibrated``): per-view
   camera pose error, 3-D error at the four surface targets, cloud-to-surface distance.
3. **Speed**, side by side in one run: five 1024x768 views registered by ``multiway`` and by
   Open3D's documented multiway recipe (``bench.baseline_multiway``), same views, same
   kinematic start, same voxel, alternating, ``--speed-runs`` times each: medians, the ratio,
   and both accuracies.

Scans come from ``auscult sim session`` (``--source sessions``, the default: each scan is a
session file loaded as ``auscult process`` loads it, the hand-eye routine a calibration
session; kept under ``--out``/sessions and reused by a rerun) or straight from the virtual
L515's renderer (``--source renderer``: the same scenes without files or device timelines,
several times faster). Prints tables, writes ``registration-bench.json`` and
``registration-bench.png`` (error by height and mode, as the paper's Figs. 8-9) into ``--out``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import math
import os
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from rich.table import Table

from bench import virtual_scans as vs
from bench.baseline_multiway import baseline_multiway
from formats.console import console, progress_bar
from formats.errors import AuscultError
from formats.geometry import invert, rotation_angle
from formats.session_folder import SessionFolder
from processing.charuco import detect
from processing.evaluation import Truth, evaluate_registration
from processing.hand_eye import BoardView, calibrate_hand_eye
from processing.registration.params import Mode, RegistrationParams
from processing.registration.register import register_views
from processing.registration.surface import merge_surface
from simulator.bodies.shipped_meshes import MAKEHUMAN_MALE

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    from formats.geometry import Matrix
    from processing.views import ScanView

MODES = (Mode.KINEMATIC, Mode.MULTIWAY, Mode.GLOBAL)
CALIBRATIONS = ("nominal", "calibrated")


@dataclass(frozen=True, kw_only=True)
class Row:
    """One registration of one scan."""

    height_mm: int
    seed: int
    calibration: str
    mode: str
    pose_mm: float
    pose_deg: float
    target_mm: float
    target_tangential_mm: float
    cloud_mean_mm: float
    cloud_p95_mm: float
    seconds: float
    hand_eye_suspect: bool
    failed: str = ""


def _truth(rig: vs.VirtualRig, captures: Sequence[vs.Capture]) -> Truth:
    gt = vs.ground_truth(rig)
    assert rig.placed is not None
    return Truth(
        camera_poses={c.index: c.T_base_camera_true for c in captures},
        T_tool0_camera=rig.T_tool0_camera_true,
        targets={s.name: s.position for s in gt.sites},
        target_normals={s.name: s.normal for s in gt.sites},
        surface_vertices=rig.placed.body_mesh.vertices,
        surface_triangles=rig.placed.body_mesh.triangles,
        displacement=gt.breathing_field().displacement if gt.breathing is not None else None,
    )


def _pose_error(poses: list[Matrix], views: list[ScanView], truth: Truth) -> tuple[float, float]:
    e = []
    for T, v in zip(poses, views, strict=True):
        T_true = truth.camera_pose(v)
        assert T_true is not None  # every bench scan knows its true hand-eye
        D = invert(T_true) @ T
        e.append(
            (float(np.linalg.norm(D[:3, 3])) * 1000.0, math.degrees(rotation_angle(D[:3, :3])))
        )
    return float(np.mean([a for a, _ in e])), float(np.mean([b for _, b in e]))


def calibrate(
    count: int, seed: int, camera_seed: int, **rig_options: Any
) -> tuple[Matrix, dict[str, Any]]:
    """Run the virtual hand-eye routine; the estimate and a report of its error.

    ``rig_options`` go to :func:`bench.virtual_scans.make_calibration_rig` (the mounting error,
    the resolutions), so a study calibrates the same camera it scans with.
    """
    rig = vs.make_calibration_rig(
        camera_seed=camera_seed, noise_seed=seed, error_seed=seed, **rig_options
    )
    assert rig.board is not None
    caps = vs.calibration_captures(rig, count=count, frames_per_pose=3, seed=seed)
    views = []
    for c in caps:
        d = detect(c.color_bgr, rig.board, rig.session_camera.color)
        if d is not None:
            views.append(
                BoardView(index=c.index, label=c.label, T_base_tool0=c.T_base_tool0, detection=d)
            )
    result = calibrate_hand_eye(views, rig.board, rig.session_camera)
    report = _calibration_report(
        result, rig.T_tool0_camera_true, rig.T_tool0_camera_nominal, poses=len(caps)
    )
    return result.T_tool0_camera, report


@dataclass(frozen=True, kw_only=True, eq=False)
class BenchScan:
    """One scan of the experiment, from whichever source."""

    views: list[ScanView]
    truth: Truth
    X_true: Matrix
    X_nominal: Matrix


def renderer_scan(
    shape: object, *, height_mm: int, seed: int, frames: int, **rig_options: Any
) -> BenchScan:
    """A scan rendered straight from the virtual L515 (``bench.virtual_scans``).

    ``rig_options`` go to :func:`bench.virtual_scans.make_rig` (mounting error, resolutions).
    """
    rig = vs.make_rig(
        body=shape, placement_seed=seed, camera_seed=0, noise_seed=seed, error_seed=0, **rig_options
    )
    caps = vs.scan_captures(
        rig, height_m=height_mm / 1000.0, frames_per_pose=frames, t0_s=7.3 * seed
    )
    return BenchScan(
        views=vs.views_of(caps, rig.session_camera),
        truth=_truth(rig, caps),
        X_true=rig.T_tool0_camera_true,
        X_nominal=rig.T_tool0_camera_nominal,
    )


def _sim_config(body: str, seed: int) -> Any:
    from simulator.config import SimConfig  # noqa: PLC0415 - only the sessions source
    from simulator.sample_session import configure  # noqa: PLC0415

    if body == "makehuman":
        return configure(SimConfig(), body=str(MAKEHUMAN_MALE), seed=seed)
    if body.startswith("generated"):
        sex = body.partition("-")[2] or "male"
        return configure(SimConfig(), body="generated", sex=sex, seed=seed)
    return configure(SimConfig(), body=body, seed=seed)


GENERATOR_PACKAGES = ("simulator", "rig", "recorder", "formats")
"""Whose code makes a session: a change to any of it makes a cached session stale."""


def _generator_digest() -> str:
    """SHA-256 over the source of :data:`GENERATOR_PACKAGES` (path and bytes of every file)."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for package in GENERATOR_PACKAGES:
        for path in sorted((root / package).rglob("*")):
            if path.is_file() and path.suffix in {".py", ".json", ".toml", ".ply", ".npz"}:
                h.update(str(path.relative_to(root)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()


def _cached_session(work: Path, name: str, config: Any, spec: Any) -> Path:
    """``auscult sim session`` of ``config`` and ``spec`` under ``work``, made once.

    The folder is keyed by every input: the whole simulator configuration and session spec
    (their ``repr``, which lists every field) and the generating code's digest, so a rerun
    with other options or after a code change records afresh instead of reusing a stale scan.
    """
    from simulator.sample_session import generate_session  # noqa: PLC0415

    key = hashlib.sha256(
        "\n".join((repr(config), repr(spec), _generator_digest())).encode()
    ).hexdigest()[:16]
    d = work / f"{name}-{key}"
    if not SessionFolder(d).session_file.is_file():
        generate_session(d, config, spec)
    return d


def session_scan(body: str, *, height_mm: int, seed: int, frames: int, work: Path) -> BenchScan:
    """A scan recorded by ``auscult sim session`` and loaded as ``auscult process`` loads it."""
    from processing.session_views import load_scan_session  # noqa: PLC0415
    from simulator.ground_truth import load_ground_truth  # noqa: PLC0415
    from simulator.ground_truth.evaluation_truth import registration_truth  # noqa: PLC0415
    from simulator.sample_session import SessionSpec  # noqa: PLC0415

    spec = SessionSpec(height_m=height_mm / 1000.0, frames_per_pose=frames)
    d = _cached_session(work, f"scan-h{height_mm}-s{seed}", _sim_config(body, seed), spec)
    session = load_scan_session(d)
    gt = load_ground_truth(d)
    if gt.T_tool0_camera is None:
        raise AuscultError(f"{d}: the ground truth has no true T_tool0_camera")
    return BenchScan(
        views=session.views,
        truth=registration_truth(gt, d),
        X_true=gt.T_tool0_camera,
        X_nominal=session.calibration.T_tool0_camera,
    )


def calibrate_sessions(body: str, count: int, work: Path) -> tuple[Matrix, dict[str, Any]]:
    """The hand-eye routine recorded by ``auscult sim session --routine hand-eye``, calibrated."""
    from processing.calibration_views import load_calibration_session  # noqa: PLC0415
    from simulator.ground_truth import load_ground_truth  # noqa: PLC0415
    from simulator.sample_session import Routine, SessionSpec  # noqa: PLC0415

    spec = SessionSpec(routine=Routine.HAND_EYE, hand_eye_poses=count, frames_per_pose=2)
    d = _cached_session(work, "hand-eye", _sim_config(body, 0), spec)
    cal = load_calibration_session(d)
    result = calibrate_hand_eye(cal.views, cal.target, cal.camera)
    gt = load_ground_truth(d)
    assert gt.T_tool0_camera is not None
    return result.T_tool0_camera, _calibration_report(
        result, gt.T_tool0_camera, cal.calibration.T_tool0_camera, poses=cal.poses_total
    )


def _calibration_report(
    result: Any, X_true: Matrix, X_nominal: Matrix, *, poses: int
) -> dict[str, Any]:
    D = invert(X_true) @ result.T_tool0_camera
    N = invert(X_true) @ X_nominal
    return {
        "poses": poses,
        "views_used": len(result.views),
        "rms_px": result.rms_px,
        "error_mm": float(np.linalg.norm(D[:3, 3]) * 1000.0),
        "error_deg": math.degrees(rotation_angle(D[:3, :3])),
        "nominal_error_mm": float(np.linalg.norm(N[:3, 3]) * 1000.0),
        "nominal_error_deg": math.degrees(rotation_angle(N[:3, :3])),
        "bootstrap_mm": result.bootstrap_translation_mm,
        "bootstrap_deg": result.bootstrap_rotation_deg,
        "methods": {
            m.name: [m.translation_from_final_mm, m.rotation_from_final_deg] for m in result.methods
        },
    }


def run_scan(
    views: list[ScanView],
    truth: Truth,
    *,
    height_mm: int,
    seed: int,
    X_used: dict[str, Matrix],
    params: RegistrationParams,
    calibrations: Sequence[str] = CALIBRATIONS,
    modes: Sequence[Mode] = MODES,
) -> list[Row]:
    """Every mode and hand-eye (keys of ``X_used``) on one scan."""
    rows = []
    for cal in calibrations:
        for mode in modes:
            t = time.perf_counter()
            try:
                r = register_views(views, X_used[cal], mode=mode, params=params)
            except AuscultError as err:
                rows.append(
                    Row(
                        height_mm=height_mm,
                        seed=seed,
                        calibration=cal,
                        mode=str(mode),
                        pose_mm=math.nan,
                        pose_deg=math.nan,
                        target_mm=math.nan,
                        target_tangential_mm=math.nan,
                        cloud_mean_mm=math.nan,
                        cloud_p95_mm=math.nan,
                        seconds=math.nan,
                        hand_eye_suspect=False,
                        failed=str(err),
                    )
                )
                continue
            seconds = time.perf_counter() - t
            surface = merge_surface(views, r.poses, voxel_m=params.surface_voxel_m)
            ev = evaluate_registration(views, r.poses, truth, surface_points=surface.points)
            seen = [x for x in ev.targets if x.views > 0]
            cloud = ev.cloud_to_surface
            rows.append(
                Row(
                    height_mm=height_mm,
                    seed=seed,
                    calibration=cal,
                    mode=str(mode),
                    pose_mm=ev.mean_pose_error[0],
                    pose_deg=ev.mean_pose_error[1],
                    target_mm=ev.mean_target_error_mm,
                    target_tangential_mm=float(np.mean([x.tangential_mm for x in seen]))
                    if seen
                    else math.nan,
                    cloud_mean_mm=cloud.mean_mm if cloud else math.nan,
                    cloud_p95_mm=cloud.p95_mm if cloud else math.nan,
                    seconds=seconds,
                    hand_eye_suspect=r.hand_eye_suspect,
                )
            )
    return rows


BASELINE_VOXELS_M = (0.003, 0.004)
"""The Open3D recipe runs at our voxel (3 mm) and at the 4 mm it could be run at to be faster:
a ratio at our voxel alone would flatter neither side if the recipe does better coarser."""


def speed(
    views: list[ScanView], X: Matrix, truth: Truth, runs: int, params: RegistrationParams
) -> dict[str, Any]:
    """Multiway and the Open3D recipe alternately on the same views: medians and accuracies.

    The recipe runs at every voxel of :data:`BASELINE_VOXELS_M`. Wall time and this process's
    CPU time (all threads) are both measured, with the share of the machine's CPU that other
    processes took meanwhile and the load average before and after: on a shared 2-core
    machine wall times stretch with it, CPU times hardly.
    """
    contenders: dict[str, Callable[[], list[Matrix]]] = {
        "multiway": lambda: register_views(views, X, mode=Mode.MULTIWAY, params=params).poses
    }
    for voxel in BASELINE_VOXELS_M:
        contenders[f"baseline_{voxel * 1000:g}mm"] = functools.partial(
            baseline_multiway, views, X, voxel_m=voxel
        )
    wall_s: dict[str, list[float]] = {k: [] for k in contenders}
    cpu_s: dict[str, list[float]] = {k: [] for k in contenders}
    poses: dict[str, list[Matrix]] = {}
    load_before = os.getloadavg()
    load0, wall0, cpu0 = _machine_busy_s(), time.perf_counter(), time.process_time()
    for _ in range(runs):
        for name, run in contenders.items():
            t, c = time.perf_counter(), time.process_time()
            poses[name] = run()
            wall_s[name].append(time.perf_counter() - t)
            cpu_s[name].append(time.process_time() - c)
    wall = time.perf_counter() - wall0
    others = max(0.0, _machine_busy_s() - load0 - (time.process_time() - cpu0))
    cores = os.cpu_count() or 1
    ours = statistics.median(wall_s["multiway"])
    ours_cpu = statistics.median(cpu_s["multiway"])
    out: dict[str, Any] = {
        "views": len(views),
        "resolution": list(views[0].depth_m.shape[::-1]),
        "runs": runs,
        "voxel_mm": params.voxel_m * 1000.0,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "others_share_of_machine": others / (wall * cores) if wall > 0 else math.nan,
    }
    for name in contenders:
        wall_med, cpu_med = statistics.median(wall_s[name]), statistics.median(cpu_s[name])
        out[f"{name}_median_s"] = wall_med
        out[f"{name}_cpu_median_s"] = cpu_med
        out[f"{name}_pose_error"] = list(_pose_error(poses[name], views, truth))
        out[f"{name}_all_s"] = wall_s[name]
        if name != "multiway":
            out[f"{name}_ratio"] = wall_med / ours
            out[f"{name}_cpu_ratio"] = cpu_med / ours_cpu
    return out


def _machine_busy_s() -> float:
    """CPU seconds the whole machine has spent busy since boot (``/proc/stat``; 0 elsewhere)."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return 0.0
    ticks = [int(v) for v in fields]
    idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0)
    return (sum(ticks[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def _json_safe(value: Any) -> Any:
    """NaN (a failed run's figures) as null: JSON has no NaN."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    return value


def _summary(rows: list[Row]) -> list[dict[str, Any]]:
    out = []
    order = [str(m) for m in MODES]
    keys = sorted(
        {(r.calibration, r.mode, r.height_mm) for r in rows},
        key=lambda k: (CALIBRATIONS.index(k[0]), order.index(k[1]), k[2]),
    )
    for cal, mode, h in keys:
        group = [r for r in rows if (r.calibration, r.mode, r.height_mm) == (cal, mode, h)]
        ok = [r for r in group if not r.failed]

        def stat(name: str, rs: list[Row] = ok) -> tuple[float, float]:
            v = [getattr(r, name) for r in rs if math.isfinite(getattr(r, name))]
            return (float(np.mean(v)), float(np.std(v))) if v else (math.nan, math.nan)

        out.append(
            {
                "calibration": cal,
                "mode": mode,
                "height_mm": h,
                "n": len(group),
                "failed": len(group) - len(ok),
                "pose_mm": stat("pose_mm"),
                "pose_deg": stat("pose_deg"),
                "target_mm": stat("target_mm"),
                "tangential_mm": stat("target_tangential_mm"),
                "cloud_mean_mm": stat("cloud_mean_mm"),
                "cloud_p95_mm": stat("cloud_p95_mm"),
                "seconds_median": statistics.median([r.seconds for r in ok]) if ok else math.nan,
                "suspect": sum(r.hand_eye_suspect for r in ok),
            }
        )
    return out


def _print(summary: list[dict[str, Any]], cal: dict[str, Any], spd: dict[str, Any]) -> None:
    console.print(
        f"[bold]hand-eye calibration[/] ({cal['views_used']}/{cal['poses']} views, "
        f"{cal['rms_px']:.3f} px): error {cal['error_mm']:.3f} mm / {cal['error_deg']:.4f} deg "
        f"(target 0.5 mm / 0.1 deg; CAD value was {cal['nominal_error_mm']:.2f} mm / "
        f"{cal['nominal_error_deg']:.2f} deg off); bootstrap 1-sigma {cal['bootstrap_mm']:.3f} mm"
        f" / {cal['bootstrap_deg']:.4f} deg",
        highlight=False,
    )

    def pm(x: tuple[float, float], d: int = 2) -> str:
        return "-" if not math.isfinite(x[0]) else f"{x[0]:.{d}f}+-{x[1]:.{d}f}"

    table = Table(title="registration accuracy (mean +- sd over seeds)", title_justify="left")
    for col in ("hand-eye", "mode", "mm", "n", "pose mm", "pose deg", "target mm", "tangent. mm"):
        table.add_column(col, justify="left" if col in {"hand-eye", "mode"} else "right")
    surf = Table(title="surface and time", title_justify="left")
    for col in (
        "hand-eye",
        "mode",
        "mm",
        "cloud mean mm",
        "cloud p95 mm",
        "median s",
        "suspect",
        "failed",
    ):
        surf.add_column(col, justify="left" if col in {"hand-eye", "mode"} else "right")
    for s in summary:
        key = (s["calibration"], s["mode"], str(s["height_mm"]))
        table.add_row(
            *key,
            str(s["n"]),
            pm(s["pose_mm"]),
            pm(s["pose_deg"], 3),
            pm(s["target_mm"]),
            pm(s["tangential_mm"]),
        )
        surf.add_row(
            *key,
            pm(s["cloud_mean_mm"]),
            pm(s["cloud_p95_mm"]),
            f"{s['seconds_median']:.2f}" if math.isfinite(s["seconds_median"]) else "-",
            str(s["suspect"]),
            str(s["failed"]),
        )
    wide = max(console.width, 110)  # logs are 80 columns: keep the figures whole
    console.print(table, width=wide)
    console.print(surf, width=wide)
    _print_speed(spd)


def _print_speed(spd: dict[str, Any]) -> None:
    table = Table(
        title=(
            f"speed: {spd['views']} views {spd['resolution'][0]}x{spd['resolution'][1]}, "
            f"{spd['runs']} runs each, alternating; load {spd['load_average_before'][0]:.1f} "
            f"before, {spd['load_average_after'][0]:.1f} after; other processes used "
            f"{spd['others_share_of_machine']:.0%} of the machine"
        )
    )
    for column in ("method", "median s", "CPU s", "pose error", "ours faster by", "CPU ratio"):
        table.add_column(column, justify="left" if column == "method" else "right")
    for key, label in (
        ("multiway", f"multiway (ours, {spd['voxel_mm']:g} mm)"),
        *(
            (k[: -len("_median_s")], f"Open3D recipe, {k.split('_')[1]}")
            for k in spd
            if k.startswith("baseline_") and k.endswith("_median_s") and "cpu" not in k
        ),
    ):
        err = spd[f"{key}_pose_error"]
        table.add_row(
            label,
            f"{spd[f'{key}_median_s']:.3f}",
            f"{spd[f'{key}_cpu_median_s']:.3f}",
            f"{err[0]:.2f} mm / {err[1]:.3f} deg",
            "-" if key == "multiway" else f"{spd[f'{key}_ratio']:.1f}x",
            "-" if key == "multiway" else f"{spd[f'{key}_cpu_ratio']:.1f}x",
        )
    console.print(table)
    console.print("target: >= 3x faster than the recipe, well under 1.5 s", highlight=False)


def plot(summary: list[dict[str, Any]], path: Path) -> None:
    """Error by height and mode, one panel per hand-eye, as the paper's Figs. 8-9."""
    import matplotlib as mpl  # noqa: PLC0415 - only the bench draws

    mpl.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for col, cal in enumerate(CALIBRATIONS):
        for row, (key, label) in enumerate(
            (("target_mm", "3-D target error (mm)"), ("pose_mm", "camera pose error (mm)"))
        ):
            ax = axes[row][col]
            for k, mode in enumerate(MODES):
                s = sorted(
                    (x for x in summary if x["calibration"] == cal and x["mode"] == mode),
                    key=lambda x: x["height_mm"],
                )
                h = np.array([x["height_mm"] for x in s], dtype=float)
                m = np.array([x[key][0] for x in s])
                sd = np.array([x[key][1] for x in s])
                low = np.minimum(sd, 0.9 * m)  # a log axis cannot show bars below zero
                ax.bar(h + (k - 1) * 12, m, width=11, yerr=[low, sd], capsize=3, label=str(mode))
            ax.set_yscale("log")  # global mode fails by centimetres, the others err by tenths
            ax.set_title(f"{cal} hand-eye")
            ax.set_ylabel(label)
            ax.set_xticks(sorted({x["height_mm"] for x in summary}))
            ax.grid(axis="y", alpha=0.3)
        axes[1][col].set_xlabel("camera height above the chest (mm)")
    axes[0][0].legend()
    fig.suptitle("Registration on the virtual rig (mean +- sd over placements)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_registration(
    *,
    seeds: int,
    heights_mm: str,
    body: str,
    frames_per_pose: int,
    calibration_poses: int,
    speed_runs: int,
    speed_only: bool,
    source: str,
    out: Path,
) -> None:
    """What ``auscult bench registration`` runs (its options and their help: :mod:`bench.cli`)."""
    logging.getLogger("processing").setLevel(logging.ERROR)
    if source not in {"sessions", "renderer"}:
        raise AuscultError(f"--source {source!r} must be sessions or renderer")
    heights = [int(h) for h in heights_mm.split(",") if h.strip()]
    params = RegistrationParams()
    out.mkdir(parents=True, exist_ok=True)
    work = out / "sessions"
    if speed_only:
        one = (
            session_scan(body, height_mm=300, seed=0, frames=frames_per_pose, work=work)
            if source == "sessions"
            else renderer_scan(vs.load_body(body, 0), height_mm=300, seed=0, frames=frames_per_pose)
        )
        timing = speed(one.views, one.X_true, one.truth, speed_runs, params)
        _print_speed(timing)
        (out / "registration-speed.json").write_text(
            json.dumps(_json_safe(timing), indent=2, allow_nan=False) + "\n"
        )
        return
    console.print("calibrating the virtual rig's hand-eye ...", highlight=False)
    if source == "sessions":
        X_cal, cal_report = calibrate_sessions(body, calibration_poses, work)
    else:
        X_cal, cal_report = calibrate(calibration_poses, seed=0, camera_seed=0)
    shape = vs.load_body(body, 0) if source == "renderer" else None
    rows: list[Row] = []
    spd: dict[str, Any] = {}
    scan: BenchScan | None = None
    with progress_bar("scans", total=len(heights) * seeds) as bar:
        done = 0
        for h in heights:
            for seed in range(seeds):
                if source == "sessions":
                    scan = session_scan(
                        body, height_mm=h, seed=seed, frames=frames_per_pose, work=work
                    )
                else:
                    scan = renderer_scan(shape, height_mm=h, seed=seed, frames=frames_per_pose)
                X_used = {"nominal": scan.X_nominal, "calibrated": X_cal}
                rows += run_scan(
                    scan.views, scan.truth, height_mm=h, seed=seed, X_used=X_used, params=params
                )
                if not spd and h == 300:
                    spd = speed(scan.views, X_cal, scan.truth, speed_runs, params)
                done += 1
                bar(done, len(heights) * seeds)
    if not spd and scan is not None:
        spd = speed(scan.views, X_cal, scan.truth, speed_runs, params)
    summary = _summary(rows)
    _print(summary, cal_report, spd)
    doc = {
        "calibration": cal_report,
        "speed": spd,
        "summary": summary,
        "rows": [asdict(r) for r in rows],
        "params": params.as_dict(),
        "body": body,
        "source": source,
        "frames_per_pose": frames_per_pose,
    }
    text = json.dumps(_json_safe(doc), indent=2, default=str, allow_nan=False)
    (out / "registration-bench.json").write_text(text + "\n")
    plot(summary, out / "registration-bench.png")
    console.print(f"wrote {out / 'registration-bench.json'} and {out / 'registration-bench.png'}")
