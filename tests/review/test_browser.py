"""The review page in a real browser: Debian's Chromium, headless, driven by Playwright.

A clinician's whole path (load, look, drag a site, change a force, approve) and the refusals a
page must make visible, checked in the browser and then on disk: ``approval.json`` (content,
signature, hashes) and replay's acceptance (``auscult replay --dry-run --plan-only``). Also the
static report, opened from a file with no server.

Set ``AUSCULT_REVIEW_SCREENSHOTS=DIR`` to keep the two screenshots the docs show
(``review-overview.png``, ``review-site-edit.png``).
"""

from __future__ import annotations

import json
import os
import shutil
import threading
from dataclasses import replace
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import pytest
from chromium import LOAD_TIMEOUT_MS, chromium_context, needs_chromium
from review_support import table_pixel
from typer.testing import CliRunner

from auscult.cli import app
from formats.targets import ReviewCode, ReviewReason, load_targets, sha256_file, write_targets
from replay.approval_check import verify_approval
from replay.keys import load_trusted_keys
from review.server import ReviewServer
from review.static_report import write_report

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    from playwright.sync_api import BrowserContext, Page

    from replay.keys import SigningKey
    from review.inputs import ColourView
    from review.session import ReviewSession

pytestmark = needs_chromium


@pytest.fixture(scope="module")
def browser(tmp_path_factory: pytest.TempPathFactory) -> Iterator[BrowserContext]:
    yield from chromium_context(tmp_path_factory.mktemp("chromium-profile"))


@pytest.fixture
def flagged_session(session_dir: Path) -> Path:
    """The session with at least one site flagged by processing (one is flagged if none was)."""
    path = session_dir / "processed" / "targets.json"
    doc = load_targets(path)
    if not any(s.needs_review for s in doc.sites):
        name = doc.sites[len(doc.sites) // 2].name
        reason = ReviewReason(
            code=ReviewCode.SITE_UNMEASURED, subject=name, message=f"{name}: flagged for the test"
        )
        sites = tuple(
            replace(s, needs_review=True, review_reasons=(reason,)) if s.name == name else s
            for s in doc.sites
        )
        write_targets(replace(doc, sites=sites, needs_review=True), path)
    return session_dir


@pytest.fixture
def serve(make_review: Callable[..., ReviewSession]) -> Iterator[Callable[[Path], ReviewServer]]:
    servers: list[ReviewServer] = []

    def start(folder: Path) -> ReviewServer:
        server = ReviewServer(make_review(folder))
        server.start()
        servers.append(server)
        return server

    yield start
    for server in servers:
        server.stop()


def _open(browser: BrowserContext, url: str) -> tuple[Page, list[str]]:
    page = browser.new_page()
    problems: list[str] = []
    page.on("pageerror", lambda err: problems.append(f"page error: {err}"))
    page.on(
        "console",
        lambda msg: (
            problems.append(f"console: {msg.text}")
            if msg.type == "error" or "Content Security Policy" in msg.text
            else None
        ),
    )
    page.goto(url)
    page.wait_for_selector("body[data-ready]", timeout=LOAD_TIMEOUT_MS)
    page.wait_for_selector("#scene3d[data-rendered]", timeout=LOAD_TIMEOUT_MS)
    return page, problems


def _image(png: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None
    return img


def _not_blank(png: bytes, *, min_colours: int) -> np.ndarray:
    img = _image(png)
    assert float(img.std()) > 10.0
    colours = np.unique((img // 8).reshape(-1, 3), axis=0)
    assert len(colours) >= min_colours
    return img


def _has_colour(img: np.ndarray, rgb: tuple[int, int, int], tolerance: int = 40) -> bool:
    bgr = np.array(rgb[::-1], dtype=np.int32)
    return bool((np.abs(img.astype(np.int32) - bgr).max(axis=2) < tolerance).any())


def _screenshots_dir() -> Path | None:
    value = os.environ.get("AUSCULT_REVIEW_SCREENSHOTS")
    return Path(value) if value else None


def _main_dot(page: Page, name: str) -> tuple[float, float]:
    page.locator(".main-view").evaluate("e => e.scrollIntoView({block: 'start'})")
    box = page.locator(f'.main-view g.site[data-site="{name}"] circle.dot').bounding_box()
    assert box is not None
    return box["x"] + box["width"] / 2, box["y"] + box["height"] / 2


def _on_top(page: Page, name: str) -> bool:
    """Whether the pointer at ``name``'s dot on the main view would grab that site."""
    x, y = _main_dot(page, name)
    grabbed = page.evaluate(
        "([x, y]) => document.elementFromPoint(x, y)?.closest('g.site')?.dataset.site ?? null",
        [x, y],
    )
    return bool(grabbed == name)


def _wait_version(page: Page, version: int) -> None:
    """Until the page has drawn a plan newer than ``version``.

    Waits on selectors, not on evaluated JavaScript: the page's Content-Security-Policy forbids
    ``eval``, which Playwright's string predicates use.
    """
    page.wait_for_selector(f'body:not([data-version="{version}"])', timeout=LOAD_TIMEOUT_MS)


def _wait_message(page: Page, text: str) -> str:
    page.wait_for_selector(f'#message:has-text("{text}")', timeout=LOAD_TIMEOUT_MS)
    return page.locator("#message").inner_text()


def _check_overview(page: Page, review: ReviewSession) -> tuple[dict[str, Any], list[str]]:
    """Overlays and the 3D view drawn, sites listed with the flagged first; returns the main
    view's drawing and the flagged site names."""
    state = review.state()
    main = next(v for v in state["views"] if v["index"] == state["default_view"])
    assert len(main["sites"]) == max(len(v["sites"]) for v in state["views"])
    # The main view and one thumbnail per view, each with landmarks, lines and sites.
    assert page.locator(".main-view g.site").count() == len(main["sites"]) > 0
    assert page.locator(".main-view g.landmark").count() == len(main["landmarks"]) > 0
    assert page.locator(".main-view line.guide").count() == len(main["lines"]) == 2
    assert page.locator(".thumbs figure").count() == len(state["views"])
    assert page.locator(".thumbs g.site").count() == sum(len(v["sites"]) for v in state["views"])
    view_img = _not_blank(page.locator(".main-view svg").screenshot(), min_colours=200)
    assert _has_colour(view_img, (0x2F, 0xBF, 0x4F))  # a planned site's green
    assert _has_colour(view_img, (0xFF, 0xD6, 0x0A))  # a landmark's yellow
    scene_img = _not_blank(page.locator("#scene3d").screenshot(), min_colours=30)
    assert _has_colour(scene_img, (0x15, 0x65, 0xC0))  # the normals' blue
    cards = page.locator("#sites article.card")
    names = [cards.nth(i).get_attribute("data-site") for i in range(cards.count())]
    flagged = [s["name"] for s in state["sites"] if s["needs_review"]]
    assert flagged
    assert sorted(names) == sorted(review.inputs.targets.names)  # type: ignore[type-var]
    assert names[: len(flagged)] == flagged
    for name in flagged:
        assert page.locator(f'#attention-list a[href="#card-{name}"]').count() == 1
    assert page.locator("#approve").is_disabled()  # flags not yet acknowledged
    return main, flagged


def _drag(page: Page, review: ReviewSession, name: str, dx: float, dy: float) -> None:
    """Drag ``name`` on the main view by ``(dx, dy)`` screen pixels."""
    x, y = _main_dot(page, name)
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + dx / 2, y + dy / 2, steps=4)
    page.mouse.move(x + dx, y + dy, steps=4)
    page.mouse.up()


def _edit(page: Page, review: ReviewSession, selector: str, value: str) -> None:
    """Type ``value`` into the input ``selector`` and leave it; wait for the new plan."""
    version = review.plan.version
    page.locator(selector).fill(value)
    page.locator(selector).press("Tab")
    _wait_version(page, version)


def _approve_in_page(page: Page, name: str, shots: Path | None) -> None:
    page.locator("#clinician").fill("Dr Playwright")
    page.locator("#note").fill("approved in the browser test")
    page.locator("#approve").click()
    confirm = page.locator("#confirm")
    confirm.wait_for(state="visible")
    assert f"{name}: 7.5 N, moved" in confirm.inner_text()
    if shots is not None:
        page.evaluate(
            "() => window.scrollTo(0, window.scrollY - 70 +"
            " document.querySelector('.main-view').getBoundingClientRect().top)"
        )
        page.screenshot(path=str(shots / "review-site-edit.png"))
    page.locator("#confirm-yes").click()
    page.wait_for_selector("#status-banner.approved", timeout=LOAD_TIMEOUT_MS)
    assert "Dr Playwright" in page.locator("#status-banner").inner_text()


def _check_approval_on_disk(
    session: Path,
    name: str,
    *,
    before: np.ndarray,
    moved: np.ndarray,
    flagged: list[str],
    keys: tuple[SigningKey, Path],
) -> None:
    """approval.json names the new revision and the session by hash, signed by the key."""
    key, trusted_dir = keys
    doc = json.loads((session / "approval.json").read_text())
    revision = session / "processed" / "targets-r2.json"
    assert doc["decision"] == "approved"
    assert doc["clinician"] == "Dr Playwright"
    assert doc["note"] == "approved in the browser test"
    assert doc["targets"] == {"path": "processed/targets-r2.json", "sha256": sha256_file(revision)}
    assert doc["session"]["sha256"] == sha256_file(session / "session.mcap")
    assert doc["signature"]["key_id"] == key.key_id
    approved = {s["name"]: s for s in doc["sites"]}
    assert approved[name]["force_n"] == 7.5
    assert np.array_equal(approved[name]["position"], moved)
    edits = {(e["site"], e["field"]): e for e in doc["edits"]}
    assert edits[name, "position"]["original"] == [float(v) for v in before]
    assert edits[name, "position"]["reason"] == "apex palpated more laterally"
    assert edits[name, "force_n"]["new"] == 7.5
    for flagged_name in flagged:
        assert edits[flagged_name, "needs_review"]["new"] is False
    verified = verify_approval(
        session, trusted=load_trusted_keys(trusted_dir), max_site_force_n=15.0
    )
    assert verified.targets.sha256 == sha256_file(revision)


def test_a_clinician_moves_a_site_changes_a_force_and_approves(
    browser: BrowserContext,
    flagged_session: Path,
    serve: Callable[[Path], ReviewServer],
    keys: tuple[SigningKey, Path],
    tmp_path: Path,
) -> None:
    server = serve(flagged_session)
    review = server.review
    page, problems = _open(browser, server.url)
    main, flagged = _check_overview(page, review)
    shots = _screenshots_dir()
    if shots is not None:
        shots.mkdir(parents=True, exist_ok=True)
        page.evaluate("window.scrollTo(0, 0)")
        page.screenshot(path=str(shots / "review-overview.png"))

    # Drag a site about 45 px (screen) towards the middle of the main view: onto the chest.
    names = [s["name"] for s in main["sites"] if _on_top(page, s["name"])]
    name = "mitral" if "mitral" in names else names[0]
    before = review.plan.site(name).position.copy()
    x, y = _main_dot(page, name)
    box = page.locator(".main-view svg").bounding_box()
    assert box is not None
    towards = np.array([box["x"] + box["width"] / 2 - x, box["y"] + box["height"] / 2 - y])
    dx, dy = 30.0 * towards / np.linalg.norm(towards)
    version = review.plan.version
    _drag(page, review, name, dx, dy)
    _wait_version(page, version)
    moved = review.plan.site(name)
    assert moved.moved
    assert moved.moved_by == f"dragged in view {main['index']}"
    # It is drawn where it was dropped: the surface point seen there (within a few pixels).
    nx, ny = _main_dot(page, name)
    assert abs(nx - (x + dx)) < 4
    assert abs(ny - (y + dy)) < 4
    assert 1e3 * np.linalg.norm(moved.position - before) > 5.0
    assert "moved" in page.locator(f"#card-{name} .chip.moved").inner_text()

    # Reason and force on its card; acknowledge every flag; approve.
    _edit(page, review, f"#card-{name} input.reason", "apex palpated more laterally")
    _edit(page, review, f"#card-{name} input.force-input", "7.5")
    assert review.plan.site(name).force_n == 7.5
    for flagged_name in flagged:
        version = review.plan.version
        page.locator(f"#card-{flagged_name} input.ack").check()
        _wait_version(page, version)
    assert review.plan.problems(review.off_surface) == []
    _approve_in_page(page, name, shots)
    assert problems == []
    page.close()
    _check_approval_on_disk(
        flagged_session, name, before=before, moved=moved.position, flagged=flagged, keys=keys
    )

    # Replay accepts it: plan only, on the virtual rig's config, with the trusted key.
    result = CliRunner().invoke(
        app,
        [
            "replay", str(flagged_session), "--rig", "sim", "--dry-run", "--plan-only",
            "--trusted-keys", str(keys[1]), "--plot", str(tmp_path / "plan.png"),
        ],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "not approved" not in result.output
    assert name in result.output
    assert "7.5" in result.output


class _Attacker(BaseHTTPRequestHandler):
    """A page of another origin on this machine that tries to change the plan."""

    target = ""

    def do_GET(self) -> None:
        body = f"""<!doctype html><html><body>
<form id="f" method="POST" enctype="text/plain" action="{self.target}/update">
<input name='{{"enabled": false, "x": "' value='"}}'></form>
<script>
fetch("{self.target}/update", {{method: "POST", credentials: "include",
  headers: {{"Content-Type": "application/json"}}, body: JSON.stringify({{enabled: false}})}})
  .then(() => {{ document.title = "fetch answered"; }})
  .catch(() => {{ document.title = "fetch blocked"; }})
  .finally(() => document.getElementById("f").submit());
</script></body></html>""".encode()
        self.send_response(200)
        self.send_header("content-type", "text/html")
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args: object) -> None:
        del args


def _table_view(review: ReviewSession, name: str) -> tuple[ColourView, float, float]:
    """A view showing ``name`` and the table beside the patient (the main one if it can), and
    a table pixel in it: with the image's long side along the body, the middle views may see
    no table beside the chest."""
    state = review.state()
    order = sorted(state["views"], key=lambda v: v["index"] != state["default_view"])
    for entry in order:
        if name not in {s["name"] for s in entry["sites"]}:
            continue
        view = review.inputs.view(entry["index"])
        try:
            u, v = table_pixel(review, view)
        except AssertionError:
            continue
        return view, u, v
    msg = f"no view shows {name} and the table"
    raise AssertionError(msg)


def _refuse_table_drag(page: Page, review: ReviewSession, name: str) -> None:
    """A drag onto the table beside the patient: refused, shown, and the site stays."""
    main, u, v = _table_view(review, name)
    if main.index != review.state()["default_view"]:
        page.locator(f'.thumbs figure[data-thumb="{main.index}"]').click()
    w, h = main.size
    before = review.plan.site(name).position.copy()
    x, y = _main_dot(page, name)
    box = page.locator(".main-view svg").bounding_box()
    assert box is not None
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(box["x"] + u * box["width"] / w, box["y"] + v * box["height"] / h, steps=6)
    page.mouse.up()
    text = _wait_message(page, "not connected to the patient")
    assert name in text
    assert np.array_equal(review.plan.site(name).position, before)


def _refuse_other_origin(browser: BrowserContext, server: ReviewServer, name: str) -> None:
    """Another origin on this machine (cookies are shared between ports) cannot change the plan."""
    review = server.review
    version = review.plan.version
    _Attacker.target = f"http://127.0.0.1:{server.port}/api/sites/{name}"
    attacker = ThreadingHTTPServer(("127.0.0.1", 0), _Attacker)
    threading.Thread(target=attacker.serve_forever, daemon=True).start()
    try:
        evil = browser.new_page()
        evil.goto(f"http://127.0.0.1:{attacker.server_address[1]}/")
        evil.wait_for_load_state("networkidle")
        evil.close()
    finally:
        attacker.shutdown()
    assert review.plan.version == version
    assert review.plan.site(name).enabled


def test_the_page_refuses_what_it_must(
    browser: BrowserContext,
    flagged_session: Path,
    serve: Callable[[Path], ReviewServer],
) -> None:
    server = serve(flagged_session)
    review = server.review
    page, _ = _open(browser, server.url)
    state = review.state()
    drawn = next(v for v in state["views"] if v["index"] == state["default_view"])
    name = drawn["sites"][0]["name"]
    card = page.locator(f"#card-{name}")

    # A force above the rig's limit: refused, shown, and the force stays.
    card.locator("input.force-input").fill("40")
    card.locator("input.force-input").press("Tab")
    _wait_message(page, "outside the rig's limit")
    assert "error" in (page.locator("#message").get_attribute("class") or "")
    assert review.plan.site(name).force_n == 5.0
    assert card.locator("input.force-input").input_value() == "5"
    _refuse_table_drag(page, review, name)
    _refuse_other_origin(browser, server, name)

    # Files changed on disk after the page loaded: approval refused with a reload message.
    for s in review.plan.enabled:
        if s.review_reasons():
            review.update(s.name, acknowledged=True)
    page.reload()
    page.wait_for_selector("body[data-ready]", timeout=LOAD_TIMEOUT_MS)
    targets = flagged_session / "processed" / "targets.json"
    targets.write_bytes(targets.read_bytes() + b"\n")
    page.locator("#clinician").fill("Dr Playwright")
    page.locator("#approve").click()
    page.locator("#confirm-yes").click()
    _wait_message(page, "reload the page")
    assert not (flagged_session / "approval.json").exists()
    page.close()


def test_the_static_report_shows_the_same_views_without_a_server(
    browser: BrowserContext,
    flagged_session: Path,
    make_review: Callable[..., ReviewSession],
    tmp_path: Path,
) -> None:
    review = make_review(flagged_session, key=None)
    out = write_report(review, tmp_path / "share" / "report.html")
    shutil.rmtree(flagged_session)  # the report needs nothing else
    page = browser.new_page()
    requests: list[str] = []
    page.on("request", lambda r: requests.append(r.url))
    page.goto(out.as_uri())
    page.wait_for_selector("body[data-ready]", timeout=LOAD_TIMEOUT_MS)
    page.wait_for_selector("#scene3d[data-rendered]", timeout=LOAD_TIMEOUT_MS)
    assert [r for r in requests if not r.startswith("data:")] == [out.as_uri()]
    state = review.state()
    cards = page.locator("#sites article.card")
    assert cards.count() == len(state["sites"])
    assert page.locator(".thumbs figure").count() == len(state["views"])
    assert not page.locator("#approve").is_visible()
    assert page.locator(".controls").count() == 0
    assert page.locator(".main-view g.site.draggable").count() == 0
    _not_blank(page.locator(".main-view svg").screenshot(), min_colours=200)
    _not_blank(page.locator("#scene3d").screenshot(), min_colours=30)
    page.close()
