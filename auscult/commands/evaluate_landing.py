"""The ``landing`` section of ``auscult evaluate``: per-site landing error against the truth.

Reads ``processed/targets.json`` and the session's ground truth, prints a table per site (3-D,
tangential and normal error, the up/across components, the 95 % radius and whether it holds the
truth) and the landmark errors, and returns the section for ``evaluation.json``. The error is
to the map's sites on the true landmarks (the pipeline's error); beside it, when the ground
truth has them (schema 1.1), the 3-D error to the acoustic sites, where each sound is truly
heard (the clinical error, map included), in the column "acoustic" and the section's
``acoustic`` key.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from rich.table import Table

from auscult.console import console
from formats.sitemap import BodyFrame
from formats.targets import TARGETS_FILE, TargetsError, load_targets
from processing.errors import ProcessingError
from processing.landing.evaluation import LandingEvaluation, evaluate_landing

if TYPE_CHECKING:
    from auscult.commands.evaluate import EvaluationInput


def _fmt(x: float, digits: int = 1) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def print_landing_evaluation(ev: LandingEvaluation, acoustic: LandingEvaluation | None) -> None:
    """Tables of the site and landmark errors (and the error to the acoustic sites, if known)."""
    table = Table(title="landing error against the truth (mm, at rest)", title_justify="left")
    columns = ["site", "3-D", "tangential", "normal", "up", "across", "95 % radius", "inside"]
    for col in [*columns, "acoustic"] if acoustic else columns:
        table.add_column(col, justify="left" if col == "site" else "right")
    clinical = {s.name: s.error_mm for s in acoustic.sites} if acoustic else {}
    for s in ev.sites:
        row = [
            s.name, _fmt(s.error_mm), _fmt(s.tangential_mm), _fmt(s.normal_mm), _fmt(s.up_mm),
            _fmt(s.across_mm), _fmt(s.uncertainty_95_mm), "yes" if s.covered else "NO",
        ]  # fmt: skip
        table.add_row(*row, *([_fmt(clinical.get(s.name, math.nan))] if acoustic else []))
    for name in ev.unplaced:
        table.add_row(name, "-", "-", "-", "-", "-", "-", "unplaced", *(["-"] if acoustic else []))
    console.print(table)
    lm = Table(title="landmark error (mm, true body frame)", title_justify="left")
    for col in ("landmark", "3-D", "up", "across", "anterior"):
        lm.add_column(col, justify="left" if col == "landmark" else "right")
    for e in ev.landmarks:
        lm.add_row(e.name, _fmt(e.error_mm), _fmt(e.up_mm), _fmt(e.across_mm), _fmt(e.anterior_mm))
    console.print(lm)
    console.print(
        f"mean landing error {_fmt(ev.mean_error_mm)} mm over {len(ev.sites)} sites; "
        f"95 % radius holds the truth for {_fmt(100 * ev.coverage, 0)} % of them"
        + ("; the targets need review" if ev.needs_review else ""),
        highlight=False,
    )
    if acoustic is not None:
        console.print(
            f"to the acoustic sites (clinical error): mean {_fmt(acoustic.mean_error_mm)} mm; "
            f"95 % radius holds them for {_fmt(100 * acoustic.coverage, 0)} %",
            highlight=False,
        )


def landing_section(inp: EvaluationInput) -> dict[str, Any]:
    """Evaluate ``processed/targets.json`` (the ``landing`` section)."""
    try:
        targets = load_targets(inp.processed / TARGETS_FILE)
    except TargetsError as err:
        raise ProcessingError(f"{err}; run auscult process SESSION first") from err
    gt = inp.ground_truth
    frame = gt.body_frame
    true_landmarks = {
        "nipple_left": gt.landmarks.nipple_left,
        "nipple_right": gt.landmarks.nipple_right,
        "navel": gt.landmarks.navel,
    }
    true_frame = BodyFrame(
        origin=frame.origin, across=frame.across, up=frame.up, anterior=frame.anterior
    )
    ev, acoustic = (
        evaluate_landing(
            targets, true_sites=truth, true_landmarks=true_landmarks, true_frame=true_frame
        )
        for truth in (
            {s.name: (s.position, s.normal) for s in gt.sites},
            {a.name: (a.position, a.normal) for a in gt.acoustic_sites},
        )
    )
    known = acoustic if gt.acoustic_sites else None
    print_landing_evaluation(ev, known)
    section = ev.as_dict()
    if known is not None:
        section["acoustic"] = {
            k: v for k, v in known.as_dict().items() if k in ("sites", "mean_error_mm", "coverage")
        }
    return section
