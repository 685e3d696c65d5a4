"""The inspector's REST API (FastAPI; OpenAPI at /openapi.json, docs at /docs).

Every route goes through `InspectorService`, so a correction posted here reaches open browser
tabs through the service's events. Errors are JSON `{"error": ..., "message": ...}`; writes
need `Authorization: Bearer <token>` (or `X-Token`) when the server was given a token.
"""

from __future__ import annotations

import secrets
import traceback
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import Depends, FastAPI, Header, HTTPException, Request
from fastapi import Path as FastApiPath
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.server.service import (
    BadRequestError,
    EditError,
    InspectorService,
    NotFoundError,
    validate_demo_id,
)
from core.data.conventions import DEMO_ID_PATTERN

# Largest request body accepted: a correction of a few thousand skeleton nodes is ~1 MB.
MAX_BODY_BYTES = 8 * 1024 * 1024
Position = Annotated[list[float], Field(min_length=3, max_length=3)]
Index = Annotated[int, Field(ge=0, le=1_000_000)]


class _Edit(BaseModel):
    model_config = ConfigDict(extra="allow")  # extra keys are stored with the revision


class FlipEdit(_Edit):
    op: Literal["flip"]
    crossing: Index


class RepairEdit(_Edit):
    op: Literal["repair"]
    crossing: Index


class MoveEdit(_Edit):
    op: Literal["move"]
    node: Index
    position: Position


class InsertEdit(_Edit):
    op: Literal["insert"]
    segment: Index
    position: Position | None = None


class DeleteEdit(_Edit):
    op: Literal["delete"]
    node: Index


Edit = Annotated[
    FlipEdit | RepairEdit | MoveEdit | InsertEdit | DeleteEdit, Field(discriminator="op")
]


class CorrectionsBody(BaseModel):
    """A set of skeleton edits on top of revision `base` (null when the demo has none yet)."""

    base: int | None = Field(description="revision the edits were made on; 409 if not latest")
    author: str = Field(default="anonymous", max_length=200)
    edits: list[Edit] = Field(
        min_length=1, max_length=1000, description="edit objects, see core.annotate.edit"
    )


class ReviewBody(BaseModel):
    state: str = Field(  # checked by the service (400 naming the allowed states)
        description="unreviewed | reviewed | rejected",
        json_schema_extra={"enum": ["unreviewed", "reviewed", "rejected"]},
    )
    by: str = Field(default="anonymous", max_length=200)


class RestoreBody(BaseModel):
    revision: int
    base: int | None
    author: str = Field(default="anonymous", max_length=200)


class ExportBody(BaseModel):
    format: str = Field(  # checked by the service (400 naming the formats)
        default="npz",
        description="lerobot | act-hdf5 | npz",
        json_schema_extra={"enum": ["lerobot", "act-hdf5", "npz"]},
    )
    out: str = Field(
        min_length=1,
        max_length=200,
        pattern=r"^[^\x00]+$",
        description="output folder (in the export root)",
    )
    splits: list[str] | None = None
    reviewed_only: bool = False


def _inside_root(out: str, root: str | Path) -> str:
    """`out` taken relative to `root`; ApiError 400 when it resolves outside `root`."""
    base = Path(root).expanduser().resolve()
    if not out or "\x00" in out:
        raise ApiError(400, "bad_path", "'out' must name a folder inside the export root")
    if any(len(part.encode()) > 200 for part in Path(out).parts):  # + the temp-folder suffix
        raise ApiError(400, "bad_path", "'out' has a folder name longer than 200 bytes")
    try:
        target = (base / out).resolve()  # an absolute `out` replaces base; symlinks followed
    except (OSError, RuntimeError) as exc:  # a symlink loop, a name too long
        raise ApiError(400, "bad_path", f"'out' cannot be resolved: {exc}") from None
    if target == base or not target.is_relative_to(base):
        raise ApiError(
            400, "bad_path", f"'out' must be a folder inside the export root {base}, got {out!r}"
        )
    return str(target)


class ErrorBody(BaseModel):
    """Every error answer: a short machine-readable code and a message for people."""

    error: str
    message: str


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorBody, "description": text}
    for code, text in {
        400: "bad request (invalid id, path outside the export root, export failed)",
        401: "write without the server's token",
        404: "no such demo, revision or run",
        409: "stale base revision / the edit does not fit the current skeleton / export exists",
        422: "malformed request or malformed data in the dataset",
        500: "unexpected server error",
        503: "the dataset folder cannot be written (read-only, permissions, a file in the way)",
        507: "the disk is full",
    }.items()
}


class BodySizeLimit:
    """ASGI wrapper: 413 once a request body passes `limit` bytes (declared or streamed)."""

    def __init__(self, app: Any, limit: int = MAX_BODY_BYTES) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            await self._too_large(send)
            return
        seen = 0

        async def counted() -> dict:
            nonlocal seen
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise _BodyTooLarge(self.limit)
            return message

        try:
            await self.app(scope, counted, send)
        except _BodyTooLarge:
            await self._too_large(send)

    async def _too_large(self, send: Any) -> None:
        await JSONResponse(
            status_code=413,
            content={
                "error": "too_large",
                "message": f"request body over the {self.limit} byte limit",
            },
        )({"type": "http"}, None, send)


class _BodyTooLarge(HTTPException):
    """From the counted receive; an HTTPException, so FastAPI's body parsing re-raises it."""

    def __init__(self, limit: int) -> None:
        super().__init__(413, f"request body over the {limit} byte limit")


class ApiError(Exception):
    def __init__(self, status: int, error: str, message: str) -> None:
        self.status, self.error, self.message = status, error, message


def create_api(
    service: InspectorService, token: str | None = None, export_root: str | Path | None = None
) -> FastAPI:
    """Build the FastAPI app over one service; `token` (if set) guards every write.

    `export_root` (if set) is the only folder POST /api/export may write into: `out` is taken
    relative to it, and anything resolving outside it (`..`, absolute paths, symlinks) is a 400.
    """
    import errno

    from core.data.errors import DemoFormatError
    from core.data.revisions import StaleRevisionError
    from core.export.exporter import ExportError

    api = FastAPI(
        title="ropetwin inspector",
        version="1",
        description="Demos, skeleton corrections (append-only revisions), review and export.",
        responses=ERROR_RESPONSES,
    )
    api.add_middleware(BodySizeLimit)

    def require_token(
        authorization: str | None = Header(default=None), x_token: str | None = Header(default=None)
    ) -> None:
        if token is None:
            return
        given = x_token
        if authorization and authorization.lower().startswith("bearer "):
            given = authorization[7:].strip()
        if not given or not secrets.compare_digest(given, token):
            raise ApiError(401, "unauthorized", "this server needs a token for writes")

    def err(status: int, error: str, message: str) -> JSONResponse:
        return JSONResponse(status_code=status, content={"error": error, "message": message})

    @api.exception_handler(ApiError)
    async def _api_error(_: Request, exc: ApiError) -> JSONResponse:
        return err(exc.status, exc.error, exc.message)

    @api.exception_handler(StarletteHTTPException)
    async def _http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        resp = err(exc.status_code, "http", str(exc.detail))
        resp.headers.update(getattr(exc, "headers", None) or {})  # e.g. Allow on a 405
        return resp

    @api.exception_handler(RequestValidationError)
    async def _validation(_: Request, exc: RequestValidationError) -> JSONResponse:
        parts = [f"{'.'.join(str(x) for x in e['loc'])}: {e['msg']}" for e in exc.errors()]
        return err(422, "invalid_request", "; ".join(parts))

    def _mapped(status: int, error: str):
        async def handler(_: Request, exc: Exception) -> JSONResponse:
            return err(status, error, str(exc))

        return handler

    # Specific classes go through Starlette's ExceptionMiddleware (answered, not re-raised).
    api.add_exception_handler(StaleRevisionError, _mapped(409, "stale_revision"))
    api.add_exception_handler(NotFoundError, _mapped(404, "not_found"))
    api.add_exception_handler(BadRequestError, _mapped(400, "bad_request"))
    # An edit that passed the schema but does not fit this skeleton (index past the end,
    # deleting below 3 nodes) conflicts with the current state of the demo: 409.
    api.add_exception_handler(EditError, _mapped(409, "bad_edit"))
    api.add_exception_handler(DemoFormatError, _mapped(422, "bad_data"))
    api.add_exception_handler(ExportError, _mapped(400, "export_failed"))

    @api.exception_handler(OSError)
    async def _storage(_: Request, exc: OSError) -> JSONResponse:
        # Disk full / read-only / permission: the request's data was not saved, nothing else
        # changed, and the same request can be sent again once the disk is fixed.
        where = f" ({exc.filename})" if exc.filename else ""
        storage = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM)
        in_the_way = (errno.ENOTDIR, errno.EISDIR, errno.EEXIST)  # a file where a folder goes
        if exc.errno in storage + in_the_way:
            full = exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
            return err(
                507 if full else 503,
                "storage_full" if full else "storage_error",
                f"could not save: {exc.strerror or exc}{where}; nothing was changed, retry later",
            )
        traceback.print_exc()
        return err(500, "internal", f"{type(exc).__name__}: {exc.strerror or exc}{where}")

    @api.exception_handler(Exception)
    async def _any(_: Request, exc: Exception) -> JSONResponse:
        traceback.print_exc()
        return err(500, "internal", f"{type(exc).__name__}: {exc}")

    def demo_id_param(
        # the pattern is documented; the check (400 with the rule) is validate_demo_id's
        demo_id: str = FastApiPath(
            json_schema_extra={"pattern": DEMO_ID_PATTERN.pattern}, examples=["demo_000"]
        ),
    ) -> str:
        try:
            return validate_demo_id(demo_id)
        except BadRequestError as exc:
            raise ApiError(400, "bad_id", str(exc)) from None

    @api.get("/api/health")
    def health() -> dict[str, Any]:
        """Liveness plus which dataset is open."""
        return {
            "status": "ok",
            "dataset": str(service.path),
            "code_version": service.code_version(),
        }

    @api.get("/api/demos")
    def list_demos() -> list[dict[str, Any]]:
        """Demos (id, rope, split, review state, revision, warnings), warnings first."""
        return service.list_demos()

    @api.get("/api/demos/{demo_id}")
    def get_demo(demo_id: str = Depends(demo_id_param)) -> dict[str, Any]:
        return service.demo_detail(demo_id)

    @api.get("/api/demos/{demo_id}/skeleton")
    def get_skeleton(
        demo_id: str = Depends(demo_id_param), revision: int | None = None
    ) -> dict[str, Any]:
        """Skeleton nodes, crossings and particles of the latest (or a given) revision."""
        return service.skeleton(demo_id, revision).to_dict()

    @api.get("/api/demos/{demo_id}/revisions")
    def get_revisions(demo_id: str = Depends(demo_id_param)) -> list[dict[str, Any]]:
        return service.revisions(demo_id)

    @api.post("/api/demos/{demo_id}/corrections", dependencies=[Depends(require_token)])
    def post_corrections(
        body: CorrectionsBody, demo_id: str = Depends(demo_id_param)
    ) -> dict[str, Any]:
        """Save edits as a new revision; 409 when `base` is not the latest revision."""
        edits = [e.model_dump(exclude_unset=True) for e in body.edits]
        return service.submit_corrections(demo_id, body.base, body.author, edits)

    @api.post("/api/demos/{demo_id}/restore", dependencies=[Depends(require_token)])
    def post_restore(body: RestoreBody, demo_id: str = Depends(demo_id_param)) -> dict[str, Any]:
        """Append a copy of an old revision (history is never rewritten)."""
        return service.restore_revision(demo_id, body.revision, body.base, body.author)

    @api.post("/api/demos/{demo_id}/review", dependencies=[Depends(require_token)])
    def post_review(body: ReviewBody, demo_id: str = Depends(demo_id_param)) -> dict[str, Any]:
        return service.set_review(demo_id, body.state, body.by)

    @api.post("/api/export", dependencies=[Depends(require_token)])
    def post_export(body: ExportBody) -> dict[str, Any]:
        """Export the latest revision of each selected demo (same as `ropetwin export`)."""
        out = body.out if export_root is None else _inside_root(body.out, export_root)
        unknown = sorted(set(body.splits or []) - set(service.dataset.splits))
        if unknown:  # a split the dataset does not have: nothing by that name to export
            raise ApiError(
                404,
                "not_found",
                f"unknown split(s) {unknown}; the dataset has {sorted(service.dataset.splits)}",
            )
        if Path(out).exists():
            raise ApiError(409, "export_exists", f"{out}: already exists; choose another folder")
        return service.export(body.format, out, body.splits, body.reviewed_only)

    return api
