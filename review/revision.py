"""Edited targets as a new revision: ``processed/targets-r<N>.json``, never an overwrite.

The processed output (``targets.json``) and every earlier revision stay as they were: an
approval names, by path and SHA-256, exactly the file it approves, so an old approval keeps
matching its own file and a new file is only ever replayed through an approval that names it.
Numbering continues after the highest revision present (``targets.json`` counts as r1); the file
is created exclusively (a hard link of a complete temporary file), so two decisions at once
cannot write the same name.

The revision is an ordinary ``auscult-targets`` document (:mod:`formats.targets`): the moved
sites carry their new position, normal, approach (``-normal``), offsets, tilt and review flags,
their ``method`` says who moved them how; ``inputs.revision_of`` names the file it was made from
with its SHA-256, and ``method.review`` the clinician and time. Uncertainty radii are kept as
processing estimated them: the registration and surface parts still apply where the clinician
put the site, and replay widens its stand-off and descent by them.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import os
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from formats.session_folder import SessionFolder, claim_next
from formats.targets import targets_json
from review.errors import ReviewError

if TYPE_CHECKING:
    from formats.targets import TargetsDocument
    from review.plan import ReviewPlan


def revised_document(
    plan: ReviewPlan, *, base_path: str, base_sha256: str, clinician: str, now: dt.datetime
) -> TargetsDocument:
    """The targets of ``plan`` with its moved sites (see the module docstring)."""
    base = plan.targets
    sites = []
    for original in base.sites:
        s = plan.sites[original.name]
        if not s.moved:
            sites.append(original)
            continue
        normal = np.array(s.normal, dtype=np.float64)
        reasons = s.review_reasons()
        sites.append(
            replace(
                original,
                position=np.array(s.position, dtype=np.float64),
                normal=normal,
                approach=-normal,
                up_mm=round(s.up_mm, 3),
                across_mm=round(s.across_mm, 3),
                normal_tilt_deg=s.tilt_deg,
                review_reasons=reasons,
                needs_review=bool(reasons),
                method=(
                    f"{original.method}; moved {s.moved_mm:.1f} mm by {clinician} on the review "
                    f"page ({s.moved_by}), projected with formats.sitemap on the reconstruction"
                ),
            )
        )
    needs_review = bool(base.review_reasons or base.unplaced) or any(x.needs_review for x in sites)
    return replace(
        base,
        sites=tuple(sites),
        needs_review=needs_review,
        inputs={**base.inputs, "revision_of": {"file": base_path, "sha256": base_sha256}},
        method={
            **base.method,
            "review": {
                "clinician": clinician,
                "moved": [s.name for s in plan.moved],
                "created_utc": now.isoformat(timespec="seconds"),
            },
        },
        created_utc=now.isoformat(timespec="seconds"),
    )


def write_revision(
    session_dir: Path,
    plan: ReviewPlan,
    *,
    base_path: str,
    base_sha256: str,
    clinician: str,
    now: dt.datetime | None = None,
) -> tuple[str, str]:
    """Write the next revision; returns its path relative to the session folder and SHA-256."""
    folder = SessionFolder(session_dir)
    processed = folder.processed
    doc = revised_document(
        plan,
        base_path=base_path,
        base_sha256=base_sha256,
        clinician=clinician,
        now=now or dt.datetime.now(dt.UTC),
    )
    data = targets_json(doc).encode("utf-8")
    fd, tmp = tempfile.mkstemp(prefix=".targets-revision.", suffix=".tmp", dir=processed)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())

        def link(path: Path) -> Path:
            os.link(tmp, path)  # refuses an existing name: a revision is never overwritten
            return path

        path = claim_next(lambda: folder.revision(folder.next_revision_number()), link)
        if path is not None:
            return path.relative_to(session_dir).as_posix(), hashlib.sha256(data).hexdigest()
    finally:
        Path(tmp).unlink(missing_ok=True)
    raise ReviewError(f"could not find a free revision name in {processed}; tidy the folder")
