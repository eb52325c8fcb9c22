"""HTTP routes of the labelling page (FastAPI); the logic they call lives in :mod:`.queue`.

Every route but the static files needs the server's token (``?token=`` on the first visit, then
an HttpOnly cookie, or an ``X-Token`` header); a request without it gets 401 before its body is
read. Request bodies are typed models; a bad request gets a 4xx JSON ``{"error": message}`` and
never changes the queue.

Example:
    >>> import tempfile, os
    >>> from fastapi.testclient import TestClient
    >>> from pbrl_gym.human.queue import LabelQueue
    >>> folder = tempfile.mkdtemp()
    >>> app = create_app(LabelQueue(os.path.join(folder, "q.sqlite")), folder, token="t0k3n")
    >>> client = TestClient(app)
    >>> client.get("/api/progress").status_code
    401
    >>> client.get("/api/progress", headers={"X-Token": "t0k3n"}).json()["asked_total"]
    0
"""

from __future__ import annotations

import hashlib
import secrets
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import Depends, FastAPI, Query, Request
from fastapi import Path as PathParam
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from pbrl_gym.errors import ConfigError, FeedbackError
from pbrl_gym.human.queue import LabelConflictError, LabelQueue, UnknownPairError

__all__ = ["create_app", "LabelRequest", "UndoRequest", "STATIC_DIR"]

STATIC_DIR = Path(__file__).parent / "static"
TOKEN_COOKIE = "pbrl_token"
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9 _.\-]{0,39}$"
KEY_PATTERN = r"^[0-9a-f]{32}$"
NONCE_PATTERN = r"^[A-Za-z0-9\-]{8,64}$"

Annotator = Annotated[str, Field(pattern=NAME_PATTERN, description="annotator's name")]


class LabelRequest(BaseModel):
    """``POST /api/label``: one answer."""

    model_config = ConfigDict(extra="forbid")
    pair: str = Field(pattern=KEY_PATTERN, description="pair id from /api/next")
    choice: Literal["left", "right", "equal", "skip"]
    annotator: Annotator
    nonce: str = Field(pattern=NONCE_PATTERN, description="unique id of this request")


class UndoRequest(BaseModel):
    """``POST /api/undo``: delete the annotator's latest answer."""

    model_config = ConfigDict(extra="forbid")
    annotator: Annotator
    nonce: str = Field(pattern=NONCE_PATTERN)


def _error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


def create_app(
    queue: LabelQueue,
    clips_dir: str | Path,
    token: str,
    max_body: int = 4096,
    status: dict[str, Any] | None = None,
) -> FastAPI:
    """The labelling app.

    Args:
        queue: Where pairs and answers live.
        clips_dir: Folder of the pairs' clips (``<key>_0.mp4``, ``<key>_1.mp4``).
        token: Secret every API request must carry.
        max_body: Largest accepted request body in bytes (larger: 413).
        status: Shared dict shown to the page as ``training`` (e.g. ``{"waiting": True}``).
    """
    if not isinstance(token, str) or not token:
        raise ConfigError(
            f"create_app: expected a non-empty secret token; got {token!r}. An empty token "
            "would let any request in."
        )
    cookie = f"{TOKEN_COOKIE}_{hashlib.sha256(token.encode()).hexdigest()[:12]}"
    # one cookie name per server: cookies ignore ports, so two pages on one host never clobber
    # each other's token
    clips = Path(clips_dir)
    shared = status if status is not None else {}
    app = FastAPI(title="pbrl-gym labelling", docs_url=None, redoc_url=None, openapi_url=None)
    no_token = "missing or wrong token; open the URL with ?token=... that pbrl-gym printed"

    def has_token(request: Request) -> bool:
        given = request.headers.get("x-token") or request.cookies.get(cookie) or ""
        return secrets.compare_digest(given.encode(), token.encode())

    @app.middleware("http")
    async def limit_body(request: Request, call_next: Any) -> Response:
        # The token first: without it, nothing of the request (its body included) is looked at.
        path = request.url.path
        if path.startswith(("/api/", "/clips/")) and not has_token(request):
            return _error(401, f"{path}: {no_token}")
        if request.method in ("POST", "PUT", "PATCH"):
            length = request.headers.get("content-length")
            if length is None:
                return _error(411, "request needs a Content-Length header (no chunked bodies)")
            if not length.isdigit():
                return _error(400, f"Content-Length {length!r} is not a number of bytes")
            if int(length) > max_body:
                return _error(413, f"request body of {length} bytes; at most {max_body} allowed")
        return await call_next(request)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        parts = []
        for e in exc.errors():
            if e.get("type") == "json_invalid":  # its loc is a character position, not a field
                at = next((x for x in e.get("loc", ()) if isinstance(x, int)), None)
                reason = (e.get("ctx") or {}).get("error")
                parts.append(f"body: invalid JSON{'' if at is None else f' at character {at}'}"
                             f"{f' ({reason})' if reason else ''}")  # fmt: skip
                continue
            where = ".".join(str(x) for x in e.get("loc", ()) if x != "body")
            parts.append(f"{where or 'body'}: {e.get('msg')}")
        return _error(422, f"invalid request to {request.url.path}: " + "; ".join(parts))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        return _error(exc.status_code, f"{request.url.path}: {exc.detail}")

    @app.exception_handler(UnknownPairError)
    async def unknown(request: Request, exc: UnknownPairError) -> JSONResponse:
        return _error(404, str(exc))

    @app.exception_handler(LabelConflictError)
    async def conflict(request: Request, exc: LabelConflictError) -> JSONResponse:
        return _error(409, str(exc))

    @app.exception_handler(FeedbackError)
    async def bad_feedback(request: Request, exc: FeedbackError) -> JSONResponse:
        return _error(400, str(exc))

    def authorised(request: Request) -> None:
        if not has_token(request):
            raise StarletteHTTPException(401, no_token)

    auth = [Depends(authorised)]

    @app.get("/", response_class=HTMLResponse)
    async def index(
        request: Request, token_q: Annotated[str | None, Query(alias="token")] = None
    ) -> Response:
        given = token_q or request.cookies.get(cookie) or ""
        if not secrets.compare_digest(given.encode(), token.encode()):
            return HTMLResponse(
                "<h1>403</h1><p>Open the page with the URL pbrl-gym printed, token included.</p>",
                status_code=403,
            )
        page = HTMLResponse((STATIC_DIR / "index.html").read_text(encoding="utf-8"))
        page.set_cookie(cookie, token, httponly=True, samesite="strict")
        return page

    @app.get("/api/next", dependencies=auth)
    async def next_pair(annotator: Annotated[str, Query(pattern=NAME_PATTERN)]) -> dict:
        pair = queue.next_pair(annotator)
        if pair is not None:
            pair["videos"] = [f"/clips/{pair['key']}/{side}" for side in (0, 1)]
        return {"pair": pair, "progress": queue.progress(annotator), "training": shared}

    @app.post("/api/label", dependencies=auth)
    async def label(body: LabelRequest) -> dict:
        saved = queue.submit(body.pair, body.annotator, body.choice, body.nonce)
        return {"saved": saved, "progress": queue.progress(body.annotator)}

    @app.post("/api/undo", dependencies=auth)
    async def undo(body: UndoRequest) -> dict:
        undone = queue.undo(body.annotator, body.nonce)
        return {"undone": undone, "progress": queue.progress(body.annotator)}

    @app.get("/api/progress", dependencies=auth)
    async def progress(
        annotator: Annotated[str | None, Query(pattern=NAME_PATTERN)] = None,
    ) -> dict:
        return queue.progress(annotator) | {"training": shared}

    @app.get("/clips/{key}/{side}", dependencies=auth)
    async def clip(
        key: Annotated[str, PathParam(pattern=KEY_PATTERN)], side: Literal["0", "1"]
    ) -> Response:
        path = clips / f"{key}_{side}.mp4"
        if not path.is_file():
            raise UnknownPairError(f"/clips/{key}/{side}: no clip for this pair (yet).")
        return FileResponse(path, media_type="video/mp4")

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    return app
