"""The station over HTTPS: sign in, the session list, review and approve with one's own key."""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import pytest
from station_support import (
    LiveStation,
    json_headers,
    page_csrf,
    sign_in,
    start_station,
)

from replay.approval_check import verify_approval
from station import audit

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path


@pytest.fixture
def live(processed_sample: Path, tmp_path: Path) -> Iterator[LiveStation]:
    station = start_station(processed_sample, tmp_path)
    try:
        yield station
    finally:
        station.server.stop()


def test_a_clinician_signs_in_reviews_and_approves_with_their_own_key(live: LiveStation) -> None:
    sato = live.add("Dr Sato")
    client = sign_in(live, sato)
    cookie = client.cookies.jar
    (session_cookie,) = [c for c in cookie if c.name == "__Host-auscult_session"]
    assert session_cookie.secure
    listing = client.get("/")
    assert listing.status_code == 200
    assert live.session_name in listing.text
    assert "Signed in as Dr Sato" in listing.text
    assert "not processed yet" in listing.text
    sid = live.session_id()
    assert live.session_name not in sid  # the URL names no session
    csrf = page_csrf(client, sid)
    state = client.get(f"/sessions/{sid}/api/state").json()
    assert state["clinician"] == {"name": "Dr Sato", "fixed": True}
    assert state["signing"]["key_id"] == sato.created.account.key_id
    image = client.get(f"/sessions/{sid}/api/views/0/image")
    assert image.status_code == 200
    assert image.headers["content-type"].startswith("image/")

    _, review = live.server.station.catalog.review(sid)
    # The clinician lowers one site's contact force (always an edit, whatever was flagged) ...
    first = review.plan.enabled[0]
    r = client.post(
        f"/sessions/{sid}/api/sites/{first.name}/update",
        content=json.dumps({"force_n": 4.5}),
        headers=json_headers(live, csrf),
    )
    assert r.status_code == 200, r.text
    # ... and acknowledges every flagged one.
    for site in review.plan.enabled:
        if site.review_reasons():
            r = client.post(
                f"/sessions/{sid}/api/sites/{site.name}/update",
                content=json.dumps({"acknowledged": True}),
                headers=json_headers(live, csrf),
            )
            assert r.status_code == 200, r.text
    for index in range(len(review.inputs.targets.review_reasons)):
        r = client.post(
            f"/sessions/{sid}/api/session-reasons/{index}",
            content=json.dumps({"acknowledged": True}),
            headers=json_headers(live, csrf),
        )
        assert r.status_code == 200, r.text
    state = client.get(f"/sessions/{sid}/api/state").json()
    decision = {
        "decision": "approved",
        "clinician": "Dr Sato",
        "note": "from the station",
        "plan_version": state["plan"]["version"],
        "session_sha256": state["session"]["sha256"],
        "targets_sha256": state["targets"]["sha256"],
    }
    # A decision under another name is refused: it carries the signed-in account's.
    other = client.post(
        f"/sessions/{sid}/api/decision",
        content=json.dumps({**decision, "clinician": "Dr Mori"}),
        headers=json_headers(live, csrf),
    )
    assert other.status_code == 422
    r = client.post(
        f"/sessions/{sid}/api/decision",
        content=json.dumps(decision),
        headers=json_headers(live, csrf),
    )
    assert r.status_code == 200, r.text

    folder = live.sessions_dir / live.session_name
    verified = verify_approval(
        folder,
        trusted={sato.created.account.key_id: sato.created.account.public_key},
        max_site_force_n=20.0,
    )
    assert verified.signature.key_id == sato.created.account.key_id
    assert verified.approval.clinician == "Dr Sato"

    report = client.get(f"/sessions/{sid}/report")
    assert report.status_code == 200
    assert report.headers["content-disposition"].startswith("attachment")

    db = live.server.station.db
    assert audit.verify_chain(db) > 0
    actions = [(e.actor, e.action) for e in audit.events(db)]
    for expected in ["login", "view", "view.image", "edit.update", "approve", "report"]:
        assert ("Dr Sato", expected) in actions, actions
    approve = next(e for e in audit.events(db) if e.action == "approve")
    assert approve.target == live.session_name
    assert approve.peer == "127.0.0.1"
    assert json.loads(approve.detail)["key_id"] == sato.created.account.key_id


def test_after_a_restart_the_session_reads_but_cannot_sign(live: LiveStation) -> None:
    client = sign_in(live, live.add("Dr Sato"))
    live.server.station._keys.clear()  # what a restart of the server process forgets
    sid = live.session_id()
    state = client.get(f"/sessions/{sid}/api/state").json()
    assert state["signing"] is None
    assert "sign out and in again" in state["read_only_hint"]
