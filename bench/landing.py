"""``auscult bench landing``: the paper's landing experiment on the virtual rig, and speed.

The paper (§III-B, Fig. 10) placed its mannequin in twelve random positions, estimated the four
valve sites from the 300 mm scans and measured the 3-D error against markers at the true sites:
9.3-17.4 mm on average per valve. Here, on the virtual rig:

1. **Calibration** (once, as a rig is calibrated once): the hand-eye routine of
   ``auscult bench registration`` on the board; the scans use its estimate (``--hand-eye
   calibrated``, default), the CAD mounting (``nominal``) or the truth (``true``).
2. **Scans**: ``--seeds`` placements for each body set — ``generated`` (a different ANSUR II
   torso per placement, men and women alternating) and ``makehuman`` (the three MakeHuman
   meshes in turn), bare skin unless ``--markers`` says otherwise, the Fitzpatrick type
   cycling 1-6 over the placements and ``--distractors`` on every other one — five poses at
   ``--height-mm``, ``--frames-per-pose`` frames at ``--fps`` (default 40 at 8 fps: 5 s per
   pose, a whole breath, so the end of expiration is in every view, as a recording of 150
   frames at 30 fps would have it), default L515 noise and breathing; multiway registration;
   the reconstructed surface.
3. **Landing** with each ``--detectors`` (blob: the default; template: the paper's method) on
   the same scans; each site's 3-D error against the ground truth at rest, and whether its 95 %
   radius contains the truth.
4. **Speed**: the whole ``auscult process`` (load, registration, landing, all files) of one
   default sample session (``auscult sim session``), ``--process-runs`` times: the median.

Prints the per-valve table (mean, SD, max), the worst case, the uncertainty calibration
(coverage of the 95 % radius), per body set and detector the detection rate (placements with
sites; a placement that placed nothing counts against it) and the wrong-placement rate (a site
more than :data:`WRONG_SITE_MM` from the truth without ``needs_review``), and the timings;
writes ``landing-bench.json``, the per-site rows as ``landing-bench.parquet`` and the plot
``landing-bench.png`` (per-valve errors as the paper's Fig. 10) into ``--out``.
"""

from __future__ import annotations

import json
import logging
import math
import statistics
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from rich.table import Table

from bench import virtual_scans as vs
from bench.registration import calibrate
from formats.console import console, progress_bar
from formats.errors import AuscultError
from formats.sitemap import BodyFrame, builtin_site_map
from formats.version import software_version
from processing.batch import ProcessOptions, process_session
from processing.landing.evaluation import evaluate_landing
from processing.landing.run import land
from processing.landing.stage import LandingOptions, registration_sigma
from processing.landmarks.detect import LandmarkParams
from processing.landmarks.detector_kind import Detector
from processing.landmarks.model import LandmarkView
from processing.registration.params import Mode, RegistrationParams
from processing.registration.register import register_views
from processing.registration.surface import merge_surface
from processing.targets import build_targets
from simulator.bodies import load_mesh_body, make_body
from simulator.bodies.shipped_meshes import MAKEHUMAN_DIR, MAKEHUMAN_MESHES

if TYPE_CHECKING:
    from formats.geometry import Matrix
    from processing.views import ScanView

VALVES = ("aortic", "pulmonary", "tricuspid", "mitral")
PAPER_MEAN_MM = (9.3, 17.4)
TARGET_MM = 3.0
"""The target for the mean 3-D error of every valve to the map's sites, on every body set (the
world that disagrees: bare skin, six skin types, distractors, an arm with its error)."""
ACOUSTIC_COVERAGE_TARGET = 0.95
"""The 95 % radius must hold where the sound is truly heard in this share of sites."""
MARKER_STYLES = ("dot", "cross", "ring", "none")


@dataclass(frozen=True, kw_only=True)
class SiteRow:
    """One site of one scan with one detector."""

    bodies: str
    seed: int
    body: str
    detector: str
    site: str
    error_mm: float
    tangential_mm: float
    normal_mm: float
    up_mm: float
    across_mm: float
    uncertainty_95_mm: float
    covered: bool
    session_needs_review: bool
    site_needs_review: bool
    landing_s: float
    acoustic_mm: float = math.nan
    """3-D distance to where the sound is truly heard (the ground truth's acoustic site)."""
    acoustic_covered: bool = False
    """Whether the site's 95 % radius holds that acoustic site."""


@dataclass(frozen=True, kw_only=True)
class Failure:
    """A scan or detector run that placed no site (and why)."""

    bodies: str
    seed: int
    body: str
    detector: str
    reason: str


WRONG_SITE_MM = 20.0
"""A site this far from the map's site came from a wrong landmark (a right one is within a few
millimetres; the areola alone is 10-25 mm across)."""


def _body(bodies: str, seed: int, markers: str, distractors: int) -> tuple[object, str]:
    """The body of placement ``seed`` in a body set, and its description.

    The skin's Fitzpatrick type cycles 1-6 over the placements; odd placements carry
    ``distractors``.
    """
    style = markers if markers != "mixed" else MARKER_STYLES[seed % len(MARKER_STYLES)]
    tone = 1 + seed % 6
    spots = distractors if seed % 2 else 0
    look = f"{style}, type {tone}" + (f", {spots} distractors" if spots else "")
    if bodies == "makehuman":
        name = MAKEHUMAN_MESHES[seed % len(MAKEHUMAN_MESHES)]
        mesh = MAKEHUMAN_DIR / name
        sex = "female" if "female" in name else ("male" if "_male" in name else None)
        body = load_mesh_body(
            mesh, markers=style, sex=sex, skin_tone=tone, distractors=spots, seed=seed
        )
        return body, f"{name} ({look})"
    sex = ("male", "female")[seed % 2]
    body = make_body(sex, seed=100 + seed, markers=style, skin_tone=tone, distractors=spots)
    return body, f"{sex} #{100 + seed} ({look})"


def rates(rows: list[SiteRow], failures: list[Failure], *, placements: int) -> list[dict[str, Any]]:
    """Per body set and detector: detection and wrong-placement rates over every placement."""
    out = []
    for bodies, det in sorted({(r.bodies, r.detector) for r in rows} | _failed_keys(failures)):
        placed = {r.seed for r in rows if (r.bodies, r.detector) == (bodies, det)}
        sel = [r for r in rows if (r.bodies, r.detector) == (bodies, det)]
        # Flagged for review is either the site or the whole session: approval is refused until
        # each session-level reason (an ambiguous or scattered landmark) is ticked as seen.
        wrong = {
            r.seed
            for r in sel
            if r.error_mm > WRONG_SITE_MM and not (r.site_needs_review or r.session_needs_review)
        }
        flagged = {r.seed for r in sel if r.session_needs_review}
        out.append(
            {
                "bodies": bodies,
                "detector": det,
                "placements": placements,
                "detection_rate": len(placed) / placements,
                "wrong_placement_rate": len(wrong) / placements,
                "needs_review_rate": len(flagged) / placements,
            }
        )
    return out


def _failed_keys(failures: list[Failure]) -> set[tuple[str, str]]:
    return {(f.bodies, f.detector) for f in failures if f.detector != "-"}


def scan_views(
    rig: vs.VirtualRig, *, height_m: float, frames: int, fps: float, t0_s: float
) -> list[ScanView]:
    """The paper's five poses, each captured for ``frames`` frames at ``fps``, fused."""
    caps = vs.scan_captures(
        rig,
        height_m=height_m,
        frames_per_pose=frames,
        fps=fps,
        t0_s=t0_s,
        pose_period_s=frames / fps + 2.0,
    )
    return vs.views_of(caps, rig.session_camera)


def register_scan(
    views: list[ScanView], X_used: Matrix, *, calibrated: bool
) -> tuple[list[LandmarkView], Any, float]:
    """Multiway registration of a scan: the landing's views, surface points and sigma (m)."""
    params = RegistrationParams()
    reg = register_views(views, X_used, mode=Mode.MULTIWAY, params=params)
    surface = merge_surface(views, reg.poses, voxel_m=params.surface_voxel_m)
    lviews = [
        LandmarkView(
            index=v.index,
            label=v.label,
            color_bgr=v.color_bgr,
            depth_m=v.depth_m,
            camera=v.camera,
            T_base_depth=T,
        )
        for v, T in zip(views, reg.poses, strict=True)
        if v.color_bgr is not None
    ]
    sigma = registration_sigma(
        calibrated=calibrated,
        max_surface_disagreement_mm=max(v.surface_disagreement_mm for v in reg.views),
    )
    return lviews, surface.points, sigma


def run_scan(
    rig: vs.VirtualRig,
    views: list[ScanView],
    *,
    X_used: Matrix,
    calibrated: bool,
    detectors: list[Detector],
    bodies: str,
    seed: int,
    body: str,
) -> tuple[list[SiteRow], list[Failure]]:
    """Register one scan, land it with every detector, compare with the truth."""
    site_map = builtin_site_map()
    lviews, surface_points, sigma = register_scan(views, X_used, calibrated=calibrated)
    gt = vs.ground_truth(rig)
    frame = BodyFrame(
        origin=gt.body_frame.origin,
        across=gt.body_frame.across,
        up=gt.body_frame.up,
        anterior=gt.body_frame.anterior,
    )
    rows: list[SiteRow] = []
    failures: list[Failure] = []
    for det in detectors:
        t = time.perf_counter()
        out = land(
            lviews,
            surface_points,
            site_map,
            registration_sigma_m=sigma,
            rest_phase_known=all(v.rest_phase_known for v in views),
            landmark_params=LandmarkParams(detector=det),
        )
        seconds = time.perf_counter() - t
        doc = build_targets(out, site_map=site_map, session_sha256="0" * 64)
        if not doc.sites:
            reason = "; ".join(r.message for r in doc.review_reasons) or "no site placed"
            failures.append(
                Failure(bodies=bodies, seed=seed, body=body, detector=det.value, reason=reason)
            )
            continue
        ev = evaluate_landing(
            doc,
            true_sites={s.name: (s.position, s.normal) for s in gt.sites},
            true_landmarks={},
            true_frame=frame,
        )
        review = {s.name: s.needs_review for s in doc.sites}
        acoustic = {
            s.name: s
            for s in evaluate_landing(
                doc,
                true_sites={a.name: (a.position, a.normal) for a in gt.acoustic_sites},
                true_landmarks={},
                true_frame=frame,
            ).sites
        }
        rows += [
            SiteRow(
                bodies=bodies,
                seed=seed,
                body=body,
                detector=det.value,
                site=s.name,
                error_mm=s.error_mm,
                tangential_mm=s.tangential_mm,
                normal_mm=s.normal_mm,
                up_mm=s.up_mm,
                across_mm=s.across_mm,
                uncertainty_95_mm=s.uncertainty_95_mm,
                covered=s.covered,
                session_needs_review=doc.needs_review,
                site_needs_review=review[s.name],
                landing_s=seconds,
                acoustic_mm=acoustic[s.name].error_mm if s.name in acoustic else math.nan,
                acoustic_covered=s.name in acoustic and acoustic[s.name].covered,
            )
            for s in ev.sites
        ]
    return rows, failures


def summarise(rows: list[SiteRow]) -> list[dict[str, Any]]:
    """Per body set, detector and site: n, mean, SD, max error, coverage."""
    keys = sorted({(r.bodies, r.detector, r.site) for r in rows})
    out = []
    for bodies, det, site in keys:
        group = [r for r in rows if (r.bodies, r.detector, r.site) == (bodies, det, site)]
        e = [r.error_mm for r in group]
        out.append(
            {
                "bodies": bodies,
                "detector": det,
                "site": site,
                "n": len(group),
                "mean_mm": float(np.mean(e)),
                "sd_mm": float(np.std(e, ddof=1)) if len(e) > 1 else 0.0,
                "max_mm": float(np.max(e)),
                "tangential_mm": float(np.mean([r.tangential_mm for r in group])),
                "radius_mm": float(np.mean([r.uncertainty_95_mm for r in group])),
                "coverage": float(np.mean([r.covered for r in group])),
                "acoustic_mean_mm": float(np.nanmean([r.acoustic_mm for r in group])),
                "acoustic_coverage": float(np.mean([r.acoustic_covered for r in group])),
            }
        )
    return out


def coverage(rows: list[SiteRow]) -> list[dict[str, Any]]:
    """Per body set and detector: how often the 95 % radius holds the truth, and how tight it is.

    ``ratio_p95`` is the 95th percentile of error / radius: 1.0 for a radius that is exactly
    calibrated, below 1 for a conservative one.
    """
    out = []
    for bodies, det in sorted({(r.bodies, r.detector) for r in rows}):
        sel = [r for r in rows if (r.bodies, r.detector) == (bodies, det)]
        ratio = [r.error_mm / r.uncertainty_95_mm for r in sel if r.uncertainty_95_mm > 0]
        out.append(
            {
                "bodies": bodies,
                "detector": det,
                "sites": len(sel),
                "covered": float(np.mean([r.covered for r in sel])),
                "valves_covered": float(np.mean([r.covered for r in sel if r.site in VALVES])),
                "ratio_p95": float(np.quantile(ratio, 0.95)) if ratio else math.nan,
            }
        )
    return out


def _print_rates(table: list[dict[str, Any]]) -> None:
    for r in table:
        console.print(
            f"  {r['bodies']} / {r['detector']}: sites placed for "
            f"{100 * r['detection_rate']:.0f} % of {r['placements']} placements (target >= 98 %), "
            f"wrong placement without review {100 * r['wrong_placement_rate']:.0f} % (target 0), "
            f"needs review {100 * r['needs_review_rate']:.0f} %",
            highlight=False,
        )


def _print(summary: list[dict[str, Any]], rows: list[SiteRow], failures: list[Failure]) -> None:
    for bodies in sorted({s["bodies"] for s in summary}):
        for det in sorted({s["detector"] for s in summary if s["bodies"] == bodies}):
            part = [s for s in summary if s["bodies"] == bodies and s["detector"] == det]
            table = Table(
                title=f"{bodies} bodies, {det} detector: 3-D landing error (mm)",
                title_justify="left",
            )
            for col in ("site", "n", "mean", "SD", "max", "tangential", "95 % radius", "covered"):
                table.add_column(col, justify="left" if col == "site" else "right")
            order = {name: i for i, name in enumerate(builtin_site_map().names)}
            for s in sorted(part, key=lambda x: order.get(x["site"], 99)):
                table.add_row(
                    s["site"],
                    str(s["n"]),
                    f"{s['mean_mm']:.2f}",
                    f"{s['sd_mm']:.2f}",
                    f"{s['max_mm']:.2f}",
                    f"{s['tangential_mm']:.2f}",
                    f"{s['radius_mm']:.2f}",
                    f"{100 * s['coverage']:.0f} %",
                )
            console.print(table)
            sel = [r for r in rows if r.bodies == bodies and r.detector == det]
            valves = [s for s in part if s["site"] in VALVES]
            worst = max(sel, key=lambda r: r.error_mm)
            worst_valve = max((s["mean_mm"] for s in valves), default=math.nan)
            target = TARGET_MM
            verdict = "meets" if worst_valve <= target else "MISSES"
            console.print(
                f"  worst valve mean {worst_valve:.2f} mm ({verdict} the {target:g} mm target; "
                f"paper {PAPER_MEAN_MM[0]}-{PAPER_MEAN_MM[1]} mm); worst case {worst.error_mm:.2f} "
                f"mm ({worst.site}, seed {worst.seed}, {worst.body}); 95 % radius holds the truth "
                f"in {100 * np.mean([r.covered for r in sel]):.1f} % of {len(sel)} sites "
                f"(valves {100 * np.mean([r.covered for r in sel if r.site in VALVES]):.1f} %; "
                f"95th percentile of error/radius "
                f"{np.quantile([r.error_mm / r.uncertainty_95_mm for r in sel], 0.95):.2f}); "
                f"median landing {statistics.median(r.landing_s for r in sel):.2f} s",
                highlight=False,
            )
            acoustic = [s["acoustic_mean_mm"] for s in valves]
            held = float(np.mean([r.acoustic_covered for r in sel]))
            console.print(
                f"  clinical error, to where each valve is truly heard: valve means "
                f"{min(acoustic):.1f}-{max(acoustic):.1f} mm (paper {PAPER_MEAN_MM[0]}-"
                f"{PAPER_MEAN_MM[1]} mm to its map); the 95 % radius holds it in "
                f"{100 * held:.1f} % of sites (target >= {100 * ACOUSTIC_COVERAGE_TARGET:.0f} %: "
                f"{'met' if held >= ACOUSTIC_COVERAGE_TARGET else 'MISSED'})",
                highlight=False,
            )
    for f in failures:
        console.print(
            f"[yellow]no sites[/] {f.bodies} seed {f.seed} ({f.body}, {f.detector}): {f.reason}",
            highlight=False,
        )


def plot(rows: list[SiteRow], path: Path) -> None:
    """Per-valve 3-D errors (points) with their means (bars), per body set and detector."""
    import matplotlib as mpl  # noqa: PLC0415 - only for the figure

    mpl.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    groups = sorted({(r.bodies, r.detector) for r in rows})
    fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 4.0), squeeze=False)
    for ax, (bodies, det) in zip(axes[0], groups, strict=True):
        for i, v in enumerate(VALVES):
            e = [r.error_mm for r in rows if (r.bodies, r.detector, r.site) == (bodies, det, v)]
            if not e:
                continue
            ax.bar(i, float(np.mean(e)), color="#9ecae1", yerr=float(np.std(e)), capsize=4)
            jitter = np.linspace(-0.25, 0.25, len(e))
            ax.plot(i + jitter, e, "o", color="#08519c", markersize=3)
        ax.axhline(TARGET_MM, color="red", linestyle="--", linewidth=1)
        ax.axhspan(*PAPER_MEAN_MM, color="grey", alpha=0.15)
        ax.set_xticks(range(len(VALVES)), VALVES)
        ax.set_title(f"{bodies}, {det}")
        ax.set_ylabel("3-D landing error (mm)")
        ax.set_ylim(0, max(PAPER_MEAN_MM[1] + 1, ax.get_ylim()[1]))
    fig.suptitle("Landing error per valve (red: target; grey: the paper's mean range)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def process_speed(runs: int) -> dict[str, Any]:
    """Median wall (and CPU) time of the whole ``auscult process`` of a default sample session."""
    from simulator.config import SimConfig  # noqa: PLC0415
    from simulator.sample_session import SessionSpec, configure, generate_session  # noqa: PLC0415

    with tempfile.TemporaryDirectory(prefix="bench-landing-") as tmp:
        folder = Path(tmp) / "session"
        generate_session(folder, configure(SimConfig(), body="generated", seed=3), SessionSpec())
        options = ProcessOptions(
            landing=LandingOptions(
                site_map=builtin_site_map(), software_version=software_version()
            ),
            force=True,
            software_version=software_version(),
        )
        wall, cpu, parts = [], [], []
        for _ in range(runs):
            t, c = time.perf_counter(), time.process_time()
            outcome = process_session(folder, options)
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
            parts.append(outcome.timings_s)
    return {
        "runs": runs,
        "median_s": statistics.median(wall),
        "median_cpu_s": statistics.median(cpu),
        "parts_median_s": {k: statistics.median(p[k] for p in parts) for k in parts[0]},
    }


def run_landing(
    *,
    seeds: int,
    bodies: str,
    markers: str,
    distractors: int,
    detectors: str,
    hand_eye: str,
    height_mm: int,
    frames_per_pose: int,
    fps: float,
    process_runs: int,
    out: Path,
) -> None:
    """What ``auscult bench landing`` runs (its options and their help: :mod:`bench.cli`)."""
    logging.getLogger("processing").setLevel(logging.ERROR)
    sets = [b.strip() for b in bodies.split(",") if b.strip()]
    dets = [Detector(d.strip()) for d in detectors.split(",") if d.strip()]
    if hand_eye not in {"calibrated", "nominal", "true"}:
        raise AuscultError(f"--hand-eye {hand_eye!r} must be calibrated, nominal or true")
    out.mkdir(parents=True, exist_ok=True)
    cal_report: dict[str, Any] = {}
    X_cal = None
    if hand_eye == "calibrated":
        # The registration benchmark's routine: the same virtual rig, calibrated the same way.
        console.print("calibrating the virtual rig's hand-eye ...", highlight=False)
        X_cal, cal_report = calibrate(15, seed=0, camera_seed=0)
        console.print(
            f"hand-eye error {cal_report['error_mm']:.2f} mm / {cal_report['error_deg']:.3f} deg "
            f"(CAD: {cal_report['nominal_error_mm']:.2f} mm / "
            f"{cal_report['nominal_error_deg']:.3f} deg)",
            highlight=False,
        )
    rows: list[SiteRow] = []
    failures: list[Failure] = []
    with progress_bar("scans", total=len(sets) * seeds) as bar:
        for k, bset in enumerate(sets):
            for seed in range(seeds):
                shape, desc = _body(bset, seed, markers, distractors)
                rig = vs.make_rig(
                    body=shape, placement_seed=seed, camera_seed=0, noise_seed=seed, error_seed=0
                )
                X_used = {
                    "calibrated": X_cal,
                    "nominal": rig.T_tool0_camera_nominal,
                    "true": rig.T_tool0_camera_true,
                }[hand_eye]
                assert X_used is not None
                views = scan_views(
                    rig,
                    height_m=height_mm / 1000.0,
                    frames=frames_per_pose,
                    fps=fps,
                    t0_s=7.3 * seed,
                )
                try:
                    r, f = run_scan(
                        rig,
                        views,
                        X_used=X_used,
                        calibrated=hand_eye != "nominal",
                        detectors=dets,
                        bodies=bset,
                        seed=seed,
                        body=desc,
                    )
                except AuscultError as err:
                    r, f = (
                        [],
                        [Failure(bodies=bset, seed=seed, body=desc, detector="-", reason=str(err))],
                    )
                rows += r
                failures += f
                bar(k * seeds + seed + 1, len(sets) * seeds)
    summary = summarise(rows)
    _print(summary, rows, failures)
    rate_table = rates(rows, failures, placements=seeds)
    _print_rates(rate_table)
    doc: dict[str, Any] = {
        "calibration": cal_report,
        "hand_eye": hand_eye,
        "height_mm": height_mm,
        "frames_per_pose": frames_per_pose,
        "fps": fps,
        "markers": markers,
        "distractors": distractors,
        "summary": summary,
        "rates": rate_table,
        "coverage": coverage(rows),
        "failures": [asdict(f) for f in failures],
        "speed": {},
    }
    # The accuracy results are written before the (long) timing, which adds to the JSON after.
    (out / "landing-bench.json").write_text(json.dumps(doc, indent=2, default=str) + "\n")
    pq.write_table(pa.Table.from_pylist([asdict(r) for r in rows]), out / "landing-bench.parquet")
    if rows:
        plot(rows, out / "landing-bench.png")
    console.print(f"wrote {out}/landing-bench.json, .parquet and .png", highlight=False)
    if process_runs:
        console.print("timing auscult process on a default sample session ...", highlight=False)
        speed = process_speed(process_runs)
        parts = ", ".join(f"{k} {v:.2f}" for k, v in speed["parts_median_s"].items())
        console.print(
            f"auscult process: median {speed['median_s']:.2f} s wall over {process_runs} runs "
            f"(target <= 5 s; CPU {speed['median_cpu_s']:.2f} s; {parts})",
            highlight=False,
        )
        doc["speed"] = speed
        (out / "landing-bench.json").write_text(json.dumps(doc, indent=2, default=str) + "\n")
