"""The review server's gate, over real HTTP: loopback, one-time token, CSRF, no path to files."""

from __future__ import annotations

import json
import shutil
import socket
from typing import TYPE_CHECKING

import httpx
import pytest

from review.server import ReviewServer

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator
    from pathlib import Path

    from review.session import ReviewSession


@pytest.fixture
def server(session_dir: Path, make_review: Callable[..., ReviewSession]) -> Iterator[ReviewServer]:
    """A server of its own (for tests that spend the token or change files)."""
    srv = ReviewServer(make_review(session_dir))
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def live(
    processed_sample: Path,
    tmp_path_factory: pytest.TempPathFactory,
    make_review_shared: Callable[..., ReviewSession],
) -> Iterator[tuple[ReviewServer, httpx.Client]]:
    """One server and a signed-in client for the tests that only ask (they undo any change)."""
    folder = tmp_path_factory.mktemp("review-live") / processed_sample.name
    shutil.copytree(processed_sample, folder)
    srv = ReviewServer(make_review_shared(folder))
    srv.start()
    client = _signed_in(srv)
    try:
        yield srv, client
    finally:
        client.close()
        srv.stop()


def _base(server: ReviewServer) -> str:
    return f"http://127.0.0.1:{server.port}"


def _signed_in(server: ReviewServer) -> httpx.Client:
    client = httpx.Client(base_url=_base(server), timeout=30.0)
    r = client.get(server.url.removeprefix(_base(server)), follow_redirects=False)
    assert r.status_code == 303
    assert r.headers["location"] == "/"
    cookie = r.headers["set-cookie"].lower()
    assert "httponly" in cookie
    assert "samesite=strict" in cookie
    assert server.url.split("token=")[1] not in r.headers["location"]
    return client


def _post_headers(server: ReviewServer, **extra: str) -> dict[str, str]:
    return {
        "origin": _base(server),
        "content-type": "application/json",
        "x-review-csrf": server.gate.csrf_token,
        **extra,
    }


def test_the_server_listens_on_loopback_only(live: tuple[ReviewServer, httpx.Client]) -> None:
    server, _ = live
    host, port = server.socket.getsockname()
    assert host == "127.0.0.1"
    assert port == server.port
    assert server.url.startswith(f"http://127.0.0.1:{server.port}/?token=")
    # Another address of this machine does not reach it.
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect(("192.0.2.1", 9))  # TEST-NET: picks the outgoing interface, sends nothing
        own = probe.getsockname()[0]
    except OSError:
        own = "127.0.0.1"
    finally:
        probe.close()
    if own.startswith("127."):
        pytest.skip("this machine has no non-loopback address to try")
    with pytest.raises(httpx.ConnectError):
        httpx.get(f"http://{own}:{server.port}/", timeout=5.0)


@pytest.mark.parametrize(
    "path", ["/", "/api/state", "/api/surface", "/assets/review.js", "/api/views/0/image"]
)
def test_requests_without_the_session_cookie_are_refused(
    live: tuple[ReviewServer, httpx.Client], path: str
) -> None:
    server, _ = live
    r = httpx.get(_base(server) + path, timeout=30.0)
    assert r.status_code == 403
    assert "open the link" in r.json()["error"]


def test_the_token_works_once_and_only_when_right(server: ReviewServer) -> None:
    wrong = httpx.get(f"{_base(server)}/?token=not-the-token", timeout=30.0)
    assert wrong.status_code == 403
    client = _signed_in(server)
    assert client.get("/api/state").status_code == 200
    page = client.get("/")
    assert page.status_code == 200
    assert server.gate.csrf_token in page.text
    again = httpx.get(server.url, timeout=30.0, follow_redirects=False)
    assert again.status_code == 403
    assert "already used" in again.json()["error"]
    # A forged cookie does not get in either.
    forged = httpx.get(
        _base(server) + "/api/state",
        cookies={server.gate.cookie_name: "guess"},
        timeout=30.0,
    )
    assert forged.status_code == 403


def test_every_answer_forbids_framing_caching_and_foreign_resources(
    live: tuple[ReviewServer, httpx.Client],
) -> None:
    server, client = live
    for r in (client.get("/"), client.get("/api/state"), httpx.get(_base(server) + "/")):
        csp = r.headers["content-security-policy"]
        assert "frame-ancestors 'none'" in csp
        assert "default-src 'none'" in csp
        assert "script-src 'self'" in csp
        assert r.headers["x-frame-options"] == "DENY"
        assert r.headers["cache-control"] == "no-store"
        assert r.headers["referrer-policy"] == "no-referrer"


def test_a_foreign_host_header_is_refused(live: tuple[ReviewServer, httpx.Client]) -> None:
    server, client = live
    r = client.get("/api/state", headers={"host": f"attacker.example:{server.port}"})
    assert r.status_code == 403
    assert "Host" in r.json()["error"]
    assert client.get("/api/state", headers={"host": f"localhost:{server.port}"}).status_code == 200


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"origin": None}, "cross-origin"),
        ({"origin": "http://attacker.example"}, "cross-origin"),
        ({"origin": "http://127.0.0.1:1"}, "cross-origin"),
        ({"content-type": "application/x-www-form-urlencoded"}, "only JSON"),
        ({"content-type": "text/plain"}, "only JSON"),
        ({"x-review-csrf": None}, "token"),
        ({"x-review-csrf": "wrong"}, "token"),
        ({"sec-fetch-site": "cross-site"}, "cross-site"),
    ],
)
def test_cross_origin_and_non_json_posts_are_refused(
    live: tuple[ReviewServer, httpx.Client], change: dict[str, str | None], message: str
) -> None:
    server, client = live
    version = client.get("/api/state").json()["plan"]["version"]
    headers = _post_headers(server)
    for key, value in change.items():
        if value is None:
            headers.pop(key, None)
        else:
            headers[key] = value
    name = client.get("/api/state").json()["sites"][0]["name"]
    r = client.post(
        f"/api/sites/{name}/update", content=json.dumps({"enabled": False}), headers=headers
    )
    assert r.status_code == 403
    assert message in r.json()["error"]
    state = client.get("/api/state").json()
    assert state["plan"]["version"] == version
    assert all(s["enabled"] for s in state["sites"])
    # The same request from the page itself goes through.
    ok = client.post(
        f"/api/sites/{name}/update",
        content=json.dumps({"enabled": False}),
        headers=_post_headers(server),
    )
    assert ok.status_code == 200
    assert not next(s for s in ok.json()["sites"] if s["name"] == name)["enabled"]
    undo = client.post(f"/api/sites/{name}/reset", content="{}", headers=_post_headers(server))
    assert undo.status_code == 200


@pytest.mark.parametrize(
    "path",
    [
        "/session.mcap",
        "/processed/targets.json",
        "/assets/../../pyproject.toml",
        "/assets/..%2F..%2F..%2Fpyproject.toml",
        "/assets/%2e%2e/%2e%2e/session.mcap",
        "/assets/..%5c..%5csession.mcap",
        "/assets/index.html",
        "/assets/%2Fetc%2Fpasswd",
        "/api/views/0/../../../session.mcap",
        "/api/views/..%2F..%2Fsession.mcap/image",
        "/api/views/99/image",
        "/api/views/0/overlay/../../../../etc/passwd",
        "/static/plotly.min.js",
    ],
)
def test_no_path_from_the_browser_reaches_a_file(
    live: tuple[ReviewServer, httpx.Client], path: str
) -> None:
    _, client = live
    r = client.get(path)
    assert r.status_code in {400, 403, 404, 405, 422}, (path, r.status_code)
    assert b"[project]" not in r.content
    assert b"root:" not in r.content
    assert b"auscult-targets" not in r.content
    assert not r.content.startswith(b"\x89MCAP")


def test_the_served_files_are_the_packaged_ones(live: tuple[ReviewServer, httpx.Client]) -> None:
    _, client = live
    js = client.get("/assets/review.js")
    assert js.status_code == 200
    assert js.headers["content-type"].startswith("text/javascript")
    assert "X-Review-CSRF" in js.text
    plotly = client.get("/assets/plotly.min.js")
    assert plotly.status_code == 200
    assert len(plotly.content) > 1_000_000  # the full bundle, served from the plotly package
    image = client.get("/api/views/0/image")
    assert image.status_code == 200
    assert image.content[:2] == b"\xff\xd8"  # the recorded JPEG


def test_forces_above_the_limit_and_stale_pages_are_refused_over_http(
    server: ReviewServer, session_dir: Path
) -> None:
    client = _signed_in(server)
    state = client.get("/api/state").json()
    name = state["sites"][0]["name"]
    limit = state["plan"]["max_force_n"]
    r = client.post(
        f"/api/sites/{name}/update",
        content=json.dumps({"force_n": limit + 0.5}),
        headers=_post_headers(server),
    )
    assert r.status_code == 422
    assert "outside the rig's limit" in r.json()["error"]
    assert (
        client.get("/api/state").json()["sites"][0]["force_n"] == state["plan"]["default_force_n"]
    )
    # Unknown keys and wrong types are refused, not ignored.
    for body in ({"force_n": "20"}, {"forc_n": 3.0}):
        bad = client.post(
            f"/api/sites/{name}/update", content=json.dumps(body), headers=_post_headers(server)
        )
        assert bad.status_code == 422
    targets = session_dir / "processed" / "targets.json"
    targets.write_bytes(targets.read_bytes() + b" ")
    state = client.get("/api/state").json()
    decision = {
        "decision": "rejected",
        "clinician": "Dr Test",
        "note": "",
        "plan_version": state["plan"]["version"],
        "session_sha256": state["session"]["sha256"],
        "targets_sha256": state["targets"]["sha256"],
    }
    r = client.post("/api/decision", content=json.dumps(decision), headers=_post_headers(server))
    assert r.status_code == 409
    assert "reload the page" in r.json()["error"]
    assert not (session_dir / "approval.json").exists()
    # Reloading the page reads the files again; the decision then goes through.
    assert client.get("/").status_code == 200
    state = client.get("/api/state").json()
    decision.update(
        plan_version=state["plan"]["version"], targets_sha256=state["targets"]["sha256"]
    )
    r = client.post("/api/decision", content=json.dumps(decision), headers=_post_headers(server))
    assert r.status_code == 200, r.text
    assert json.loads((session_dir / "approval.json").read_text())["decision"] == "rejected"
