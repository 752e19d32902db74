"""The HTTP routes of ``oreos serve`` (FastAPI): ``POST /localize``, ``GET /health``, ``GET /map``.

Every error is ``{"error": "<one line>", "status": "<word>"}`` with its HTTP
status (:mod:`oreos.service.errors`): 400 a bad request or a payload that is
no scan (the reader's message, naming the client's file name), 401 a missing
or wrong token, 408 a body not sent whole within ``body_timeout_s``, 413 too
large, 503 busy / loading / stopping (with ``Retry-After``), 504 past the
deadline, 500 a bug (logged with its traceback; the body has one line, the
service goes on). A scan that was read gets 200 and the JSON line of
``oreos localize --json``, also when it was not localized (``success:
false``, its ``status``). A client gone before its body was read is one
line of the log. With a token, ``/openapi.json`` needs it too and the
browser pages ``/docs`` and ``/redoc`` are off (a browser cannot send it).
"""

from __future__ import annotations

import asyncio
import hmac
import logging
import math
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from oreos import __version__
from oreos.errors import OreosError
from oreos.service.engine import LocalizationService
from oreos.service.errors import (
    BadRequest,
    DeadlineExceeded,
    PayloadTooLarge,
    RequestTimeout,
    ServiceError,
    Unauthorized,
    UnsupportedMediaType,
)
from oreos.service.payload import ScanPayload, safe_name

log = logging.getLogger(__name__)

MULTIPART_SLACK_BYTES = 64 * 1024
"""Room for the multipart boundaries and headers around a file of the largest size."""


def error_response(exc: ServiceError) -> JSONResponse:
    headers = {}
    if exc.retry_after_s is not None:
        headers["Retry-After"] = str(max(0, math.ceil(exc.retry_after_s)))
    if isinstance(exc, Unauthorized):
        headers["WWW-Authenticate"] = "Bearer"
    if isinstance(exc, RequestTimeout | PayloadTooLarge):  # answered while the body may still be coming: close
        headers["Connection"] = "close"
    return JSONResponse({"error": str(exc), "status": exc.word}, status_code=exc.http_status, headers=headers)


def as_service_error(exc: BaseException) -> ServiceError:
    """Any exception as the error the client gets: a ServiceError as it is, another OreosError as a 400,
    anything else as a 500 (logged with its traceback: a bug, not the client's fault)."""
    if isinstance(exc, ServiceError):
        return exc
    if isinstance(exc, OreosError):
        return BadRequest(str(exc))
    log.error("internal error", exc_info=exc)
    return ServiceError(f"internal error ({type(exc).__name__}: {exc}); the service goes on, see its log")


def check_token(request: Request, token: str | None) -> None:
    if token is None:
        return
    got = request.headers.get("authorization", "")
    scheme, _, value = got.partition(" ")
    if scheme.lower() != "bearer" or not value.strip():
        raise Unauthorized("this service needs a token: send 'Authorization: Bearer TOKEN'")
    if not hmac.compare_digest(value.strip().encode(), token.encode()):
        raise Unauthorized("wrong token")


def parse_k(raw: str | None) -> int | None:
    if raw is None or raw == "":
        return None
    try:
        return int(raw)
    except ValueError:
        raise BadRequest(f"k must be an integer, got {raw[:40]!r}") from None


async def read_body(request: Request, limit: int, timeout_s: float = math.inf) -> bytes:
    """The request body, refused with 413 as soon as it passes ``limit`` bytes (declared or streamed), and with
    408 if it has not arrived whole ``timeout_s`` after this call (a slow or stalled client)."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise PayloadTooLarge(f"the request holds {int(declared)} bytes, more than the limit of {limit} "
                              "(oreos serve --max-mb)")
    got: list[bytes] = []

    async def collect() -> None:
        size = 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > limit:
                raise PayloadTooLarge(f"the request holds more than the limit of {limit} bytes "
                                      "(oreos serve --max-mb)")
            got.append(chunk)

    try:  # one deadline for the whole body (a task for it, not one a chunk)
        await asyncio.wait_for(collect(), timeout=timeout_s if math.isfinite(timeout_s) else None)
    except asyncio.TimeoutError:
        raise RequestTimeout(f"the request's body did not arrive whole within {timeout_s:g} s "
                             f"({sum(map(len, got))} bytes came): send it at once (ServiceConfig.body_timeout_s)"
                             ) from None
    return b"".join(got)


async def read_payload(request: Request, max_bytes: int, timeout_s: float = math.inf) -> ScanPayload:
    """The scan of a request: its raw body named by ``X-Filename``, or the file of a multipart upload
    (the body within ``timeout_s``)."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    header_name = request.headers.get("x-filename")
    if ctype == "multipart/form-data":
        body = await read_body(request, max_bytes + MULTIPART_SLACK_BYTES, timeout_s)
        return await _multipart_payload(request, body, header_name, max_bytes)
    if ctype.startswith("multipart/"):
        raise UnsupportedMediaType(f"content type {ctype} is not supported: send multipart/form-data or the raw "
                                   "bytes of the scan")
    safe_name(header_name)  # a missing or bad name is refused before the body is read
    body = await read_body(request, max_bytes, timeout_s)
    return ScanPayload(header_name or "", body)


async def _multipart_payload(request: Request, body: bytes, header_name: str | None, max_bytes: int) -> ScanPayload:
    sent = False

    async def replay() -> dict[str, Any]:
        nonlocal sent
        if sent:
            return {"type": "http.disconnect"}
        sent = True
        return {"type": "http.request", "body": body, "more_body": False}

    replayed = Request(request.scope, receive=replay)
    try:
        form = await replayed.form(max_files=1, max_fields=16)
    except StarletteHTTPException as exc:
        raise BadRequest(f"malformed multipart upload: {exc.detail}") from None
    try:
        files = [v for _, v in form.multi_items() if not isinstance(v, str)]
        if not files:
            raise BadRequest("the multipart upload holds no file: send the scan as a file field "
                             "(curl -F scan=@000000.bin)")
        upload = files[0]
        data = await upload.read()
        if len(data) > max_bytes:
            raise PayloadTooLarge(f"the scan holds {len(data)} bytes, more than the limit of {max_bytes} "
                                  "(oreos serve --max-mb)")
        return ScanPayload(header_name or upload.filename or "", data)
    finally:
        await form.close()


class GuardMiddleware:
    """Below Starlette's own error layer, around the routes: a client that disconnected before its request was
    read is one line of the log (not an ASGI traceback); an exception no handler took is a 500 with one JSON
    line (:func:`as_service_error` logs its traceback; none reaches the body)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def send_started(message: Message) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, send_started)
        except ClientDisconnect:
            client = scope.get("client") or ("?", 0)
            log.info("%s %s from %s:%s: the client disconnected before its request was read whole; dropped",
                     scope.get("method"), scope.get("path"), client[0], client[1])
        except Exception as exc:  # noqa: BLE001 - a bug: its 500, the service goes on
            response = error_response(as_service_error(exc))
            if not started:
                await response(scope, receive, send)


def create_app(service: LocalizationService) -> FastAPI:
    """The ASGI app answering for ``service`` (which the caller starts; the app's shutdown closes it)."""
    config = service.config

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        yield
        await asyncio.to_thread(service.close, 1.0)

    token_docs = {"docs_url": None, "redoc_url": None, "openapi_url": None} if config.token is not None else {}
    app = FastAPI(title="oreos", version=__version__, lifespan=lifespan, **token_docs,
                  description="3-DoF global localization of LiDAR scans in a place map (oreos serve).")
    app.add_middleware(GuardMiddleware)
    if config.token is not None:
        _token_schema_route(app, config.token)

    @app.exception_handler(ServiceError)
    async def _service_error(_: Request, exc: ServiceError) -> JSONResponse:
        return error_response(exc)

    @app.exception_handler(OreosError)
    async def _oreos_error(_: Request, exc: OreosError) -> JSONResponse:
        return error_response(as_service_error(exc))

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        word = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        return JSONResponse({"error": str(exc.detail), "status": word}, status_code=exc.status_code,
                            headers=getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def _validation_error(_: Request, exc: RequestValidationError) -> JSONResponse:
        return error_response(BadRequest(f"bad request: {exc.errors()[:1]}"))

    @app.get("/health")
    async def health() -> JSONResponse:
        """200 once the model and the map are loaded, else 503 (state: loading, failed, stopping)."""
        body = service.health()
        if body["ready"]:
            return JSONResponse(body)
        headers = {"Retry-After": str(math.ceil(config.retry_after_s))} if body["state"] == "loading" else {}
        return JSONResponse(body, status_code=503, headers=headers)

    @app.get("/map")
    async def map_info(request: Request) -> JSONResponse:
        """The map: places, sensor, model, index, the service's workers, queue and timeout."""
        check_token(request, config.token)
        return JSONResponse(service.map_info())

    @app.post("/localize")
    async def localize(request: Request) -> Response:
        """Localize one scan: its raw bytes with an X-Filename header, or a multipart file upload.
        Query: ``k`` (candidates verified by ICP). Answer: the JSON line of ``oreos localize --json``."""
        check_token(request, config.token)
        k = parse_k(request.query_params.get("k"))
        service.require_ready().check_room()  # loading, stopping or full: answered before the body is read
        payload = await read_payload(request, config.max_bytes, config.body_timeout_s)
        admitted = time.perf_counter()
        fut = service.submit(payload, k)
        del payload
        try:
            line, started, finished = await asyncio.wait_for(asyncio.wrap_future(fut), timeout=config.timeout_s)
        except asyncio.TimeoutError:
            fut.cancel()  # a request still waiting for a worker is dropped; a running one finishes unheard
            raise DeadlineExceeded(f"no answer within {config.timeout_s:g} s (queue wait included; "
                                   "oreos serve --timeout-s): the service is overloaded or the scan is slow") from None
        except asyncio.CancelledError:
            fut.cancel()
            raise
        except Exception as exc:  # noqa: BLE001 - the job's failure, as its error response
            return error_response(as_service_error(exc))
        timing = f"queue;dur={1e3 * (started - admitted):.2f}, localize;dur={1e3 * (finished - started):.2f}"
        return JSONResponse(line, headers={"Server-Timing": timing})

    return app


def _token_schema_route(app: FastAPI, token: str) -> None:
    """``GET /openapi.json`` behind the token (``/docs`` and ``/redoc`` stay off: a browser cannot send it)."""

    @app.get("/openapi.json", include_in_schema=False)
    async def openapi(request: Request) -> JSONResponse:
        check_token(request, token)
        return JSONResponse(app.openapi())
