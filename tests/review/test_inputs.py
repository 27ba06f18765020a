"""Reading a session for review: what is refused, and the quality and health sections."""

from __future__ import annotations

import json
import shutil
from typing import TYPE_CHECKING

import pytest

from review.errors import ReviewError
from review.inputs import default_targets, inside_session, load_review_inputs
from review.quality import registration_quality, stream_health

if TYPE_CHECKING:
    from pathlib import Path


@pytest.mark.parametrize(
    "relative", ["../targets.json", "/etc/passwd", "processed/../../x.json", "", "a\\..\\b"]
)
def test_paths_leaving_the_session_folder_are_refused(tmp_path: Path, relative: str) -> None:
    with pytest.raises(ReviewError):
        inside_session(tmp_path, relative)


def test_a_symlink_out_of_the_session_folder_is_refused(tmp_path: Path) -> None:
    (tmp_path / "outside.json").write_text("{}")
    session = tmp_path / "s"
    (session / "processed").mkdir(parents=True)
    (session / "processed" / "t.json").symlink_to(tmp_path / "outside.json")
    with pytest.raises(ReviewError, match="outside the session folder"):
        inside_session(session, "processed/t.json")
    assert inside_session(session, "processed/x.json") == session / "processed" / "x.json"


def test_missing_or_foreign_inputs_are_refused_with_what_to_do(
    session_dir: Path, tmp_path: Path
) -> None:
    with pytest.raises(ReviewError, match="a session folder"):
        load_review_inputs(tmp_path)
    processed = session_dir / "processed"
    targets = processed / "targets.json"
    good = targets.read_bytes()
    targets.write_bytes(good[: len(good) // 2])
    with pytest.raises(ReviewError, match="not valid JSON"):
        load_review_inputs(session_dir)
    doc = json.loads(good)
    doc["session_sha256"] = "0" * 64
    targets.write_text(json.dumps(doc))
    with pytest.raises(ReviewError, match="another recording"):
        load_review_inputs(session_dir)
    targets.write_bytes(good)
    with pytest.raises(ReviewError, match="no targets"):
        load_review_inputs(session_dir, "processed/targets-r9.json")
    registration = processed / "registration.json"
    saved = registration.read_bytes()
    registration.write_text('{"views": [{"index": 0}]}')
    with pytest.raises(ReviewError, match="malformed"):
        load_review_inputs(session_dir)
    registration.write_bytes(saved)
    shutil.move(processed / "surface.ply", tmp_path / "surface.ply")
    with pytest.raises(ReviewError, match="no reconstructed surface"):
        load_review_inputs(session_dir)


def test_the_default_targets_follow_the_approval_on_file(session_dir: Path) -> None:
    assert default_targets(session_dir) == "processed/targets.json"
    revision = session_dir / "processed" / "targets-r2.json"
    shutil.copy(session_dir / "processed" / "targets.json", revision)
    approval = session_dir / "approval.json"
    approval.write_text(json.dumps({"targets": {"path": "processed/targets-r2.json"}}))
    assert default_targets(session_dir) == "processed/targets-r2.json"
    approval.write_text(json.dumps({"targets": {"path": "../../elsewhere.json"}}))
    assert default_targets(session_dir) == "processed/targets.json"
    approval.write_text("not json")
    assert default_targets(session_dir) == "processed/targets.json"


def test_stream_health_of_a_clean_and_of_a_cut_off_recording(
    processed_sample: Path, tmp_path: Path
) -> None:
    clean = stream_health(processed_sample / "session.mcap")
    assert clean["finished_cleanly"] is True
    assert not clean["truncated"]
    streams = {s["stream"]: s for s in clean["streams"]}
    assert {"camera", "robot", "netft"} <= set(streams)
    assert all(s["dropped"] == 0 for s in streams.values())
    assert clean["warnings"] == []
    data = (processed_sample / "session.mcap").read_bytes()
    cut = tmp_path / "session.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    health = stream_health(cut)
    assert health["truncated"]
    assert health["finished_cleanly"] is None
    assert any("cut off" in w for w in health["warnings"])


def test_registration_quality_puts_problems_into_words() -> None:
    doc = {
        "mode": "multiway",
        "calibration": {"source": "cad"},
        "hand_eye_suspect": True,
        "dropped_views": [3],
        "warnings": ["from registration"],
        "residuals": {"final_rmse_mm_mean": 1.2},
        "views": [
            {"index": 0, "label": "a", "disagreement": {"surface_mm": 0.4}},
            {"index": 1, "label": "b", "disagreement": {"surface_mm": 4.5}},
        ],
    }
    q = registration_quality(doc)
    assert q["warnings"][0].startswith("the hand-eye calibration looks wrong")
    text = " | ".join(q["warnings"])
    assert "from registration" in text
    assert "CAD nominal" in text
    assert "dropped view(s) [3]" in text
    assert "view 1 was moved 4.5 mm" in text
    assert "view 0" not in text
    assert [v["surface_mm"] for v in q["views"]] == [0.4, 4.5]
