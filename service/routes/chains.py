"""The chain catalogue."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from solver.chains import catalog

router = APIRouter(prefix="/v1", tags=["chains"])


@router.get("/chains")
def list_chains() -> dict[str, Any]:
    """Chain types, the fields of their designs and the formats of their locations."""
    return catalog()
