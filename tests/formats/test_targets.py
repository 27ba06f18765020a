"""The targets document: round trips, atomic writes, and refusal of malformed files."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np
import pytest

from formats.targets import (
    LandmarkSummary,
    ReviewCode,
    ReviewReason,
    TargetsDocument,
    TargetsError,
    TargetSite,
    UnplacedSite,
    load_targets,
    sha256_file,
    targets_json,
    targets_to_dict,
    verify_session,
    write_targets,
)

if TYPE_CHECKING:
    from pathlib import Path

SHA = "ab" * 32


def site(name: str, *, review: bool = False) -> TargetSite:
    n = np.array([0.1, 0.2, 0.97])
    n /= np.linalg.norm(n)
    return TargetSite(
        name=name,
        groups=("cardiac", "valve"),
        up_mm=39.0,
        across_mm=-13.0,
        tolerance_mm=20.0,
        position=np.array([0.01, -0.4, 0.12]),
        normal=n,
        approach=-n,
        uncertainty_95_m=0.0042,
        uncertainty_components_m={"landmarks": 0.003, "registration": 0.002, "surface": 0.001},
        method="blob landmarks",
        needs_review=review,
        review_reasons=(
            (ReviewReason(code=ReviewCode.SITE_STEEP, subject=name, message="steep"),)
            if review
            else ()
        ),
        normal_tilt_deg=12.5,
    )


def document(**kw: Any) -> TargetsDocument:
    base: dict[str, Any] = {
        "session_sha256": SHA,
        "session_id": "S1",
        "sites": (site("aortic"), site("mitral", review=True)),
        "unplaced": (
            UnplacedSite(
                name="lung_lower_left",
                reason=ReviewReason(code=ReviewCode.SITE_MISSED, message="missed"),
            ),
        ),
        "needs_review": True,
        "review_reasons": (ReviewReason(code="a_future_code", message="kept as a string"),),
        "landmarks": {
            "navel": LandmarkSummary(
                name="navel",
                position=np.array([0.0, -0.6, 0.1]),
                normal=np.array([0.0, 0.0, 1.0]),
                uncertainty_95_m=0.003,
                views=(0, 2),
            )
        },
        "body_frame": {
            "origin": np.zeros(3),
            "across": np.array([1.0, 0.0, 0.0]),
            "up": np.array([0.0, 1.0, 0.0]),
            "anterior": np.array([0.0, 0.0, 1.0]),
        },
        "site_map": {"name": "default"},
        "method": {"detector": "blob"},
        "inputs": {"surface": {"file": "processed/surface.ply", "sha256": SHA}},
        "created_utc": "2026-01-01T00:00:00+00:00",
        "software_version": "0.1.0",
    }
    base.update(kw)
    return TargetsDocument(**base)


def test_round_trip(tmp_path: Path) -> None:
    doc = document()
    path = tmp_path / "targets.json"
    write_targets(doc, path)
    back = load_targets(path)
    assert targets_to_dict(back) == targets_to_dict(doc)
    assert back.names == ("aortic", "mitral")
    assert back.site("mitral").review_reasons[0].code == "site_steep"
    assert back.review_reasons[0].code == "a_future_code"
    assert not list(tmp_path.glob(".targets.json.*"))  # no temporary file left behind


def test_empty_sites_when_nothing_was_placed(tmp_path: Path) -> None:
    doc = document(sites=(), landmarks={}, body_frame=None)
    write_targets(doc, tmp_path / "t.json")
    back = load_targets(tmp_path / "t.json")
    assert back.sites == ()
    assert back.body_frame is None
    with pytest.raises(TargetsError, match="no placed site"):
        back.site("aortic")


def test_write_replaces_atomically(tmp_path: Path) -> None:
    path = tmp_path / "targets.json"
    write_targets(document(session_id="old"), path)
    write_targets(document(session_id="new"), path)
    assert load_targets(path).session_id == "new"


def test_verify_session(tmp_path: Path) -> None:
    session = tmp_path / "session.mcap"
    session.write_bytes(b"recording")
    doc = document(session_sha256=sha256_file(session))
    verify_session(doc, session)
    session.write_bytes(b"another recording")
    with pytest.raises(TargetsError, match="re-run `auscult process`"):
        verify_session(doc, session)


def _mutated(mutate: Any) -> dict[str, Any]:
    raw: dict[str, Any] = json.loads(targets_json(document()))
    mutate(raw)
    return raw


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(schema="something-else"), "not an auscult targets.*'auscult-targets'"),
        (lambda d: d.update(schema_version=[2, 0]), "upgrade auscult"),
        (lambda d: d.update(frame="camera"), "frame 'base'"),
        (lambda d: d.update(session_sha256="abc"), "64 lower-case hex"),
        (lambda d: d.pop("needs_review"), "needs_review"),
        (lambda d: d["sites"][0].pop("position"), "missing key 'position'"),
        (lambda d: d["sites"][0].update(normal=[0, 0, 2]), "unit vector"),
        (lambda d: d["sites"][0].update(approach=d["sites"][0]["normal"]), "into the"),
        (lambda d: d["sites"][0].update(uncertainty_95_m=0.5), "outside 0..0.1"),
        (lambda d: d["sites"][0].update(uncertainty_95_m=True), "finite number"),
        (lambda d: d["sites"][1].update(name="aortic"), "repeat"),
        (lambda d: d["review_reasons"].append("text"), "object with code"),
        (lambda d: d["landmarks"].update(elbow={}), "unknown landmark"),
        (lambda d: d["unplaced"][0].pop("reason"), "missing key 'reason'"),
    ],
)
def test_malformed_documents_are_refused(tmp_path: Path, mutate: Any, message: str) -> None:
    path = tmp_path / "targets.json"
    path.write_text(json.dumps(_mutated(mutate)))
    with pytest.raises(TargetsError, match=message):
        load_targets(path)


def test_newer_minor_version_and_unknown_keys_are_read(tmp_path: Path) -> None:
    raw = _mutated(lambda d: d.update(schema_version=[1, 7], future_key={"x": 1}))
    raw["sites"][0]["future_site_key"] = 3
    path = tmp_path / "targets.json"
    path.write_text(json.dumps(raw))
    assert load_targets(path).names == ("aortic", "mitral")


def test_missing_truncated_and_non_json_files(tmp_path: Path) -> None:
    with pytest.raises(TargetsError, match="run `auscult process`"):
        load_targets(tmp_path / "absent.json")
    text = targets_json(document())
    path = tmp_path / "targets.json"
    path.write_text(text[: len(text) // 2])
    with pytest.raises(TargetsError, match="not valid JSON"):
        load_targets(path)
    path.write_text("[1, 2]")
    with pytest.raises(TargetsError, match="JSON object"):
        load_targets(path)
