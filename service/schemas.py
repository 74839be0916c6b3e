"""Response models of the HTTP API (request models are the solver's, in :mod:`solver.schema`)."""

from __future__ import annotations

from collections import Counter
from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from worker import constants as c
from worker.storage import ChunkRecord, Snapshot

Status = Literal["queued", "running", "finished", "failed", "canceled"]


class Links(BaseModel):
    """Where to find a synthesis and its parts."""

    model_config = ConfigDict(populate_by_name=True)

    self_: str = Field(alias="self", description="This synthesis.")
    trace: str = Field(description="Convergence traces of its starts.")
    events: str = Field(description="Server-sent progress events.")

    @classmethod
    def for_id(cls, synthesis_id: str) -> Links:
        """Links of one synthesis."""
        base = f"/v1/syntheses/{synthesis_id}"
        return cls.model_validate(
            {"self": base, "trace": f"{base}/trace", "events": f"{base}/events"}
        )


class Progress(BaseModel):
    """Starts done out of the total."""

    done: int = Field(ge=0)
    total: int = Field(ge=0)


class Best(BaseModel):
    """The best design found so far (or the final best once finished)."""

    objective: float = Field(description="Sum of squared image-space distances, f(r).")
    design: dict[str, Any]
    start: int | None = Field(default=None, description="Index of the start it came from.")


class ChunkSummary(BaseModel):
    """How the synthesis was farmed out."""

    total: int
    finished: int
    failed: int
    running: int
    workers: int = Field(
        description="How many distinct workers finished its chunks (names are the "
        "operator's business, not the client's: they carry host names)."
    )

    @classmethod
    def from_records(cls, records: list[ChunkRecord]) -> ChunkSummary:
        """Count chunk records by state and by worker."""
        states = Counter(r.state for r in records)
        workers = {r.worker for r in records if r.state == c.CHUNK_FINISHED and r.worker}
        return cls(
            total=len(records),
            finished=states[c.CHUNK_FINISHED],
            failed=states[c.CHUNK_FAILED],
            running=states[c.CHUNK_RUNNING],
            workers=len(workers),
        )


class SynthesisCreated(BaseModel):
    """Answer of ``POST /v1/syntheses`` (202)."""

    id: str
    status: Status
    links: Links


class SynthesisView(BaseModel):
    """State of one synthesis."""

    id: str
    status: Status
    progress: Progress
    best: Best | None = Field(description="Best so far; null until a start finished.")
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    error: str | None = Field(description="Why it failed, when it failed.")
    chunks: ChunkSummary
    links: Links
    result: dict[str, Any] | None = Field(
        default=None,
        description="When finished: the result, the same JSON as `motionsynth solve`.",
    )

    @classmethod
    def from_snapshot(cls, snapshot: Snapshot) -> SynthesisView:
        """Build the view from a storage snapshot."""
        meta = snapshot.meta
        return cls(
            id=meta.id,
            status=meta.status,  # type: ignore[arg-type]
            progress=Progress(done=snapshot.done, total=meta.total),
            best=Best(**snapshot.best) if snapshot.best else None,
            created_at=datetime.fromisoformat(meta.created_at),
            started_at=datetime.fromisoformat(meta.started_at) if meta.started_at else None,
            finished_at=datetime.fromisoformat(meta.finished_at) if meta.finished_at else None,
            error=meta.error,
            chunks=ChunkSummary.from_records(snapshot.chunks),
            links=Links.for_id(meta.id),
            result=snapshot.result,
        )


class StartTrace(BaseModel):
    """Convergence of one start."""

    index: int
    objective: float | None = Field(description="Final objective; null if the start failed.")
    iterations: int
    converged: bool
    trace: list[float | None] = Field(
        description="Objective at the start and after each outer iteration (null: not finite)."
    )
    error: str | None = Field(default=None, description="Why the start failed, if it did.")


class TraceView(BaseModel):
    """Answer of ``GET /v1/syntheses/{id}/trace``: the starts recorded so far."""

    id: str
    status: Status
    starts: list[StartTrace]


class ErrorItem(BaseModel):
    """One validation error."""

    loc: list[str | int] = Field(description="Path of the offending field, from 'body'.")
    msg: str
    type: str


class ValidationErrorBody(BaseModel):
    """A 422 answer."""

    detail: list[ErrorItem]


class Message(BaseModel):
    """Any other error answer (404, 409, 413, 503)."""

    detail: str


class Health(BaseModel):
    """Answer of the health probes."""

    status: Literal["ok", "ready", "unavailable"]
    redis: str | None = None


BAD_BODY_RESPONSES: dict[int | str, dict[str, Any]] = {
    413: {"model": Message, "description": "Body too large."},
    415: {"model": Message, "description": "The body is not sent as JSON."},
    422: {"model": ValidationErrorBody, "description": "Invalid request."},
}
"""The OpenAPI answers of every route that reads a request body."""
