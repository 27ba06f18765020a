"""The review web app (FastAPI, served by uvicorn on 127.0.0.1 only).

Routes (every one behind :class:`review.security.Gate`):

=========================================  ===================================================
``GET /?token=...``                         spend the one-time token, set the cookie, redirect
``GET /``                                   the page (reloads the inputs if the files changed)
``GET /assets/{name}``                      the page's script and style, plotly.js - a fixed
                                            list of packaged files, never a path from the URL
``GET /api/state``                          the page document (:mod:`review.page_data`)
``GET /api/surface``                        the thinned surface cloud for the 3D view
``GET /api/views/{i}/image``, ``/overlay``  a view's colour frame, processing's overlay image
``POST /api/sites/{name}/move``             drag ``{view, u, v}`` or nudge ``{up_mm, across_mm}``
``POST /api/sites/{name}/update``           ``{enabled, force_n, reason, acknowledged}``
``POST /api/sites/{name}/reset``            undo the site's changes
``POST /api/session-reasons/{i}``           ``{acknowledged}``
``POST /api/approach``                      compute the approach plan
``POST /api/decision``                      approve or reject (:mod:`review.decision`)
=========================================  ===================================================

Request bodies are validated by strict models that forbid unknown keys; refusals come back as
``{"error": message}`` with the status of the :class:`~review.errors.ReviewError`.
Images are served from memory (the colour frames) or from the file list the review made itself
(the overlays), so nothing a browser sends becomes a file path.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from typing import TYPE_CHECKING, Annotated, Any, Final, Literal

import uvicorn
from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse, Response
from pydantic import BaseModel, ConfigDict, Field

from formats.errors import AuscultError
from replay.approval import Decision
from review.decision import PageStamp
from review.errors import ReviewError
from review.page_html import ASSETS, PLOTLY_JS, live_page
from review.security import SECURITY_HEADERS, Gate

if TYPE_CHECKING:
    from collections.abc import Awaitable, Callable

    from review.session import ReviewSession

logger = logging.getLogger(__name__)

ASSET_FILES: Final = {
    "review.js": (ASSETS / "review.js", "text/javascript"),
    "review.css": (ASSETS / "review.css", "text/css"),
    "plotly.min.js": (PLOTLY_JS, "text/javascript"),
}
"""The only files the server sends besides images (the plotly.js bundle the package ships)."""
HOST: Final = "127.0.0.1"


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class MoveBody(_Body):
    """A drag (``view``, ``u``, ``v`` in pixels) or a nudge (``up_mm``, ``across_mm``)."""

    view: int | None = None
    u: float | None = None
    v: float | None = None
    up_mm: float | None = None
    across_mm: float | None = None


class UpdateBody(_Body):
    """Fields of a site to change (absent: unchanged)."""

    enabled: bool | None = None
    force_n: float | None = None
    reason: Annotated[str, Field(max_length=500)] | None = None
    acknowledged: bool | None = None


class AcknowledgeBody(_Body):
    """Acknowledge a session-level review reason."""

    acknowledged: bool


class EmptyBody(_Body):
    """No content."""


class DecisionBody(_Body):
    """The clinician's decision with what the page showed."""

    decision: Literal["approved", "rejected"]
    clinician: Annotated[str, Field(max_length=200)]
    note: Annotated[str, Field(max_length=4000)] = ""
    plan_version: int
    session_sha256: str
    targets_sha256: str


def _refused(message: str, status: int) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


def _gate_answer(gate: Gate, request: Request) -> Response | None:
    """The gate's own answer to ``request`` (a refusal, or the token exchange), else ``None``."""
    peer = request.client.host if request.client is not None else None
    why = gate.refuse_peer(peer, request.headers.get("host"))
    if why is not None:
        return _refused(why, 403)
    if request.url.path == "/" and "token" in request.query_params:
        if not gate.redeem(request.query_params["token"]):
            return _refused(
                "this review link was already used or is wrong; restart `auscult review` for a "
                "new one",
                403,
            )
        response = RedirectResponse("/", status_code=303)
        response.set_cookie(
            gate.cookie_name, gate.session_secret, httponly=True, samesite="strict", path="/"
        )
        return response
    if not gate.has_session(request.cookies):
        return _refused("not signed in to this review: open the link `auscult review` printed", 403)
    why = gate.refuse_write(request.method, request.headers)
    return None if why is None else _refused(why, 403)


def _add_pages(app: FastAPI, review: ReviewSession, gate: Gate) -> None:
    @app.get("/")
    def page() -> Response:
        review.refresh_if_changed()
        return Response(live_page(gate.csrf_token), media_type="text/html; charset=utf-8")

    @app.get("/assets/{name}")
    def asset(name: str) -> Response:
        entry = ASSET_FILES.get(name)
        if entry is None:
            return _refused(f"no asset {name!r}", 404)
        path, media = entry
        return FileResponse(path, media_type=media)

    @app.get("/api/state")
    def state() -> dict[str, Any]:
        return review.state()

    @app.get("/api/surface")
    def surface() -> dict[str, Any]:
        return review.surface_cloud()

    @app.get("/api/views/{index}/image")
    def view_image(index: int) -> Response:
        view = review.inputs.view(index)
        return Response(view.image, media_type=view.media_type)

    @app.get("/api/views/{index}/overlay")
    def view_overlay(index: int) -> Response:
        return FileResponse(review.overlay_file(index), media_type="image/png")


def _move(review: ReviewSession, name: str, body: MoveBody) -> None:
    view, u, v = body.view, body.u, body.v
    nudge = body.up_mm is not None or body.across_mm is not None
    if view is not None and u is not None and v is not None and not nudge:
        review.move_to_pixel(name, view, u, v)
    elif view is None and u is None and v is None and nudge:
        review.nudge(name, body.up_mm or 0.0, body.across_mm or 0.0)
    else:
        raise ReviewError("a move is a drag (view, u and v) or a nudge (up_mm, across_mm)")


def _add_edits(app: FastAPI, review: ReviewSession) -> None:
    @app.post("/api/sites/{name}/move")
    def move(name: str, body: MoveBody) -> dict[str, Any]:
        _move(review, name, body)
        return review.state()

    @app.post("/api/sites/{name}/update")
    def update(name: str, body: UpdateBody) -> dict[str, Any]:
        review.update(
            name,
            enabled=body.enabled,
            force_n=body.force_n,
            reason=body.reason,
            acknowledged=body.acknowledged,
        )
        return review.state()

    @app.post("/api/sites/{name}/reset")
    def reset(name: str, _body: EmptyBody) -> dict[str, Any]:
        review.reset(name)
        return review.state()

    @app.post("/api/session-reasons/{index}")
    def acknowledge(index: int, body: AcknowledgeBody) -> dict[str, Any]:
        review.acknowledge_session(index, body.acknowledged)
        return review.state()

    @app.post("/api/approach")
    def approach(_body: EmptyBody) -> dict[str, Any]:
        review.compute_approach()
        return review.state()

    @app.post("/api/decision")
    def decision(body: DecisionBody) -> dict[str, Any]:
        result = review.decide(
            decision=Decision(body.decision),
            clinician=body.clinician,
            note=body.note,
            stamp=PageStamp(
                plan_version=body.plan_version,
                session_sha256=body.session_sha256,
                targets_sha256=body.targets_sha256,
            ),
        )
        logger.info("%s written to %s", result.decision, result.approval_path)
        return review.state()


def create_app(review: ReviewSession, gate: Gate) -> FastAPI:
    """The app for ``review`` behind ``gate``."""
    app = FastAPI(docs_url=None, redoc_url=None, openapi_url=None)

    @app.middleware("http")
    async def guard(
        request: Request, call_next: Callable[[Request], Awaitable[Response]]
    ) -> Response:
        response = _gate_answer(gate, request)
        if response is None:
            response = await call_next(request)
        for key, value in SECURITY_HEADERS.items():
            response.headers[key] = value
        return response

    @app.exception_handler(AuscultError)
    async def auscult_error(_request: Request, err: AuscultError) -> JSONResponse:
        return _refused(str(err), err.status if isinstance(err, ReviewError) else 400)

    _add_pages(app, review, gate)
    _add_edits(app, review)
    return app


def loopback_socket(port: int = 0) -> socket.socket:
    """A listening socket on 127.0.0.1 (``port`` 0: any free port)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((HOST, port))
    except OSError as err:
        sock.close()
        raise ReviewError(f"cannot listen on {HOST}:{port} ({err}); choose another --port") from err
    sock.listen(16)
    return sock


class ReviewServer:
    """``review`` served on loopback: :meth:`run` blocks, :meth:`start` runs it in a thread."""

    def __init__(self, review: ReviewSession, *, port: int = 0) -> None:
        self.review = review
        self.socket = loopback_socket(port)
        self.port = int(self.socket.getsockname()[1])
        self.gate = Gate(self.port)
        config = uvicorn.Config(
            create_app(review, self.gate),
            log_level="warning",
            access_log=False,
            server_header=False,
            lifespan="off",
        )
        self._server = uvicorn.Server(config)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """The one-time URL."""
        return self.gate.url

    def run(self) -> None:
        """Serve until interrupted (Ctrl-C)."""
        self._server.run(sockets=[self.socket])

    def start(self, timeout_s: float = 10.0) -> None:
        """Serve in a background thread; returns once the server accepts connections."""
        self._thread = threading.Thread(target=self.run, name="review-server", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if time.monotonic() > deadline or not self._thread.is_alive():
                raise ReviewError("the review server did not start")
            time.sleep(0.02)

    def stop(self) -> None:
        """Stop a server started with :meth:`start`."""
        self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self.socket.close()
