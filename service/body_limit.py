"""ASGI middleware that bounds request bodies while they stream in (413 beyond the limit).

A declared Content-Length above the limit is refused before reading anything; a body without
one (chunked) or one that lies about its length is counted chunk by chunk, and reading stops as
soon as the count passes the limit, so an oversized upload never sits in memory whole.
"""

from __future__ import annotations

import json

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.errors import error_body


class RequestBodyTooLarge(Exception):
    """Raised from `receive` once the body passes the limit; turned into a 413 by the middleware."""


class BodySizeLimitMiddleware:
    def __init__(self, app: ASGIApp, max_body_bytes: int) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = _content_length(scope)
        if declared is not None and declared > self.max_body_bytes:
            await self._refuse(send, f"body of {declared} bytes (Content-Length)")
            return

        received = 0
        response_started = False

        async def counting_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.max_body_bytes:
                    raise RequestBodyTooLarge()
            return message

        async def tracking_send(message: Message) -> None:
            nonlocal response_started
            if message["type"] == "http.response.start":
                response_started = True
            await send(message)

        try:
            await self.app(scope, counting_receive, tracking_send)
        except RequestBodyTooLarge:
            if response_started:
                raise
            await self._refuse(send, f"body of more than {self.max_body_bytes} bytes")

    async def _refuse(self, send: Send, problem: str) -> None:
        body = json.dumps(
            error_body(
                "body",
                f"request too large: {problem}",
                f"at most {self.max_body_bytes} bytes (UGP_MAX_REQUEST_BYTES)",
            )
        ).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                # The rest of the upload is not read: tell the client the connection will not be
                # reused.
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", []):
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None
