"""Per-request limits from settings, reported like any other validation error (422)."""

from __future__ import annotations

from typing import Any

from fastapi.exceptions import RequestValidationError

from service.config import Settings


def check_limits(request: Any, settings: Settings) -> None:
    """Raise a 422 naming the field when a request asks for more than this service allows.

    Parameters
    ----------
    request : SynthesisRequest or EvaluateRequest
        A validated request; ``starts`` is checked when it has one.
    settings : Settings
        ``max_locations`` and ``max_starts``.
    """
    errors: list[dict[str, Any]] = []
    if len(request.locations) > settings.max_locations:
        errors.append(
            {
                "loc": ("body", "locations"),
                "msg": f"at most {settings.max_locations} locations per request on this service, "
                f"got {len(request.locations)}",
                "type": "too_long",
            }
        )
    starts = getattr(request, "starts", None)
    if starts is not None and starts > settings.max_starts:
        errors.append(
            {
                "loc": ("body", "starts"),
                "msg": f"at most {settings.max_starts} starts per request on this service, "
                f"got {starts}",
                "type": "less_than_equal",
            }
        )
    if errors:
        raise RequestValidationError(errors)
