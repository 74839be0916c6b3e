"""Strict reading of JSON request bodies.

FastAPI validates a body in pydantic's lax mode, where ``"starts": "2"`` and
``"starts": true`` pass as the integer 2 and 1, and ``false`` passes as the number 0. A
route that reads a body also depends on :func:`strict_body`, which validates the raw bytes in
strict JSON mode first (a JSON number for a number, an integer for a count; JSON arrays still
fill tuples) and answers 422 naming the field, or 415 for a body not sent as JSON.
"""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import HTTPException, Request
from fastapi.exceptions import RequestValidationError
from pydantic import TypeAdapter, ValidationError

JSON_TYPES = ("application/json",)
"""Media types read as JSON (plus any ``+json`` type); without a Content-Type, 415."""


def _is_json(content_type: str) -> bool:
    media = content_type.split(";", 1)[0].strip().lower()
    return media in JSON_TYPES or media.endswith("+json")


def strict_body(model: Any) -> Callable[[Request], Coroutine[Any, Any, None]]:
    """A route dependency that validates the body against ``model`` in strict mode.

    Parameters
    ----------
    model : type or Annotated union
        The route's body model (the same one its body parameter names, which keeps the
        OpenAPI schema).
    """
    adapter: TypeAdapter[Any] = TypeAdapter(model)

    async def check(request: Request) -> None:
        if not _is_json(request.headers.get("content-type", "")):
            raise HTTPException(
                status_code=415,
                detail="the body must be JSON, sent with Content-Type: application/json",
            )
        try:
            adapter.validate_json(await request.body(), strict=True)
        except ValidationError as exc:
            raise RequestValidationError(
                [{**e, "loc": ("body", *e["loc"])} for e in exc.errors(include_input=False)]
            ) from None

    return check
