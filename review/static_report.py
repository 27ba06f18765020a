"""``auscult review SESSION --static OUT.html``: the review as one read-only file.

The same page document the live page draws (:meth:`review.session.ReviewSession.state`)
with the colour frames and processing's overlays embedded as ``data:`` URIs and the thinned
surface cloud inline, so the report shows the same views, needs nothing else and fetches
nothing (:func:`review.page_html.static_page`). It shows the plan as it stands in the
files - the targets reviewed and any decision on file - and has no controls.
"""

from __future__ import annotations

import base64
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

from review.page_html import static_page

if TYPE_CHECKING:
    from review.session import ReviewSession


def _data_uri(data: bytes, media_type: str) -> str:
    return f"data:{media_type};base64,{base64.b64encode(data).decode('ascii')}"


def report_html(review: ReviewSession) -> str:
    """The self-contained HTML of ``review``."""
    state = review.state()
    for view in state["views"]:
        source = review.inputs.view(int(view["index"]))
        view["image_data"] = _data_uri(source.image, source.media_type)
        if source.overlay is not None:
            view["overlay_data"] = _data_uri(
                review.overlay_file(source.index).read_bytes(), "image/png"
            )
    return static_page({"state": state, "surface": review.surface_cloud()})


def write_report(review: ReviewSession, out: Path) -> Path:
    """Write the report to ``out`` atomically (a temporary file beside it, then a rename)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(report_html(review))
        Path(tmp).chmod(0o644)  # a report is for sharing (mkstemp makes it private)
        Path(tmp).replace(out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out
