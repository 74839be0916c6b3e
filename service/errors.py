"""Validation errors as the API answers them: ``{"loc", "msg", "type"}`` with the field path."""

from __future__ import annotations

from typing import Any

from solver.chains import CHAINS
from solver.synthesis.schema import bound_error, chain_error, field_path, metric_error


def error_item(error: Any) -> dict[str, Any]:
    """One validation error as ``{"loc", "msg", "type"}``, with the client's field path."""
    # The offending "input" is dropped on purpose: it may be NaN or Infinity, which JSON
    # cannot carry (FastAPI's default handler then fails with a 500), and echoing a large
    # body back helps nobody. "ctx" can hold exception objects, so it goes too.
    loc = field_path([part if isinstance(part, (int, str)) else str(part) for part in error["loc"]])
    kind = str(error.get("type", "value_error"))
    # Requests are unions tagged by "chain": pydantic puts the tag into the path
    # (body.planar_rr.locations.3.x); the client's field is body.locations.3.x.
    chain = None
    if len(loc) > 1 and loc[1] in CHAINS:
        chain = loc.pop(1)
    message = chain_error(kind, error.get("ctx"))
    if message is not None:
        loc.append("chain")
    message = message or bound_error(chain, loc[1:], kind) or metric_error(chain, loc[1:], kind)
    return {"loc": loc, "msg": message or str(error["msg"]), "type": kind}
