"""Response models of the HTTP API (request models are the solver's, in :mod:`solver.synthesis.schema`)."""

from __future__ import annotations

from collections import Counter
from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from worker import constants as c
from worker import reasons
from worker.storage import ChunkRecord, Snapshot, SynthesisMeta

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
    chain: str | None = Field(default=None, description="A group's (planar_four_bar): the chain of the design.")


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
            status=meta.status,
            progress=Progress(done=snapshot.done, total=meta.total),
            best=Best(**snapshot.best) if snapshot.best else None,
            created_at=datetime.fromisoformat(meta.created_at),
            started_at=datetime.fromisoformat(meta.started_at) if meta.started_at else None,
            finished_at=datetime.fromisoformat(meta.finished_at) if meta.finished_at else None,
            error=reasons.public(meta.error),
            chunks=ChunkSummary.from_records(snapshot.chunks),
            links=Links.for_id(meta.id),
            result=snapshot.result,
        )


class ErrorItem(BaseModel):
    """One validation error."""

    loc: list[str | int] = Field(description="Path of the offending field, from 'body'.")
    msg: str
    type: str


class SynthesisSummary(BaseModel):
    """One synthesis in a listing: what it is and where it stands, without its progress."""

    id: str
    status: Status
    chain: str
    starts: int = Field(description="Starts in total.")
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    error: str | None
    links: Links

    @classmethod
    def from_meta(cls, meta: SynthesisMeta) -> SynthesisSummary:
        """Build the summary from stored metadata."""
        return cls(
            id=meta.id,
            status=meta.status,
            chain=meta.chain,
            starts=meta.total,
            created_at=datetime.fromisoformat(meta.created_at),
            started_at=datetime.fromisoformat(meta.started_at) if meta.started_at else None,
            finished_at=datetime.fromisoformat(meta.finished_at) if meta.finished_at else None,
            error=reasons.public(meta.error),
            links=Links.for_id(meta.id),
        )


class SynthesisList(BaseModel):
    """Answer of ``GET /v1/syntheses``: a page, newest first."""

    items: list[SynthesisSummary]
    next_cursor: str | None = Field(description="Pass as `cursor` for the next page; null at the end.")


class BatchRequest(BaseModel):
    """Body of ``POST /v1/syntheses:batch``."""

    requests: list[Any] = Field(
        min_length=1, description="Request bodies, each the one `POST /v1/syntheses` takes."
    )


class BatchItem(BaseModel):
    """The answer to one request of a batch: a synthesis (202) or its errors (422)."""

    index: int = Field(description="Position of the request in `requests`.")
    status_code: Literal[202, 422]
    id: str | None = None
    status: Status | None = None
    links: Links | None = None
    detail: list[ErrorItem] | None = Field(default=None, description="The 422 errors.")


class BatchResult(BaseModel):
    """Answer of ``POST /v1/syntheses:batch``, one item per request, in order."""

    items: list[BatchItem]


class StartTrace(BaseModel):
    """Convergence of one start."""

    index: int
    objective: float | None = Field(description="Final objective; null if the start failed.")
    iterations: int
    converged: bool
    trace: list[float | None] = Field(
        description="Objective at the start and after each outer iteration (null: not finite); "
        "of a start of more than 99 iterations, 100 values: the first, the last and evenly "
        "spaced ones between."
    )
    error: str | None = Field(default=None, description="Why the start failed, if it did.")


class TraceView(BaseModel):
    """Answer of ``GET /v1/syntheses/{id}/trace``: the starts recorded so far."""

    id: str
    status: Status
    starts: list[StartTrace]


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

FINISHED_RESPONSES: dict[int | str, dict[str, Any]] = {
    404: {"model": Message, "description": "No synthesis with this id."},
    409: {"model": Message, "description": "The synthesis has not finished."},
    422: {"model": ValidationErrorBody, "description": "No such solution, or a bad query."},
    503: {"model": Message, "description": "Redis is unavailable."},
}
"""The OpenAPI answers of the routes that read a finished synthesis' result."""

_PAPER_LOCATIONS = [
    {"x": x, "y": y, "theta_deg": t}
    for x, y, t in [(0, 0, 40), (4.5, 4, 20), (8.5, 8, 0), (13, 11.5, -30), (13, 12.5, -35),
                    (9.5, 14, -35), (5, 13.5, -30), (1, 10.5, -15), (-1, 6.5, 0), (-1.5, 3, 20)]
]

EVALUATE_EXAMPLES: dict[str, dict[str, Any]] = {
    "planar_rr": {
        "summary": "The best planar RR dyad of the paper's task",
        "value": {"chain": "planar_rr", "locations": _PAPER_LOCATIONS,
                  "design": {"u": [15.28, -12.30], "v": [-10.05, -6.46], "a": 26.40}},
    },
}
"""Examples of the bodies that ``/v1/evaluate``, ``/v1/plot`` and ``/v1/motion`` take."""


class MotionSample(BaseModel):
    """One sample of a motion."""

    joints: dict[str, float] = Field(
        description="Joint values by name (`_deg`: degrees; slides in the task's units).")
    pose: dict[str, Any] = Field(
        description="The moving frame's pose, in the request's location format.")
    points: dict[str, list[float]] = Field(
        description="World coordinates of each joint: planar pivots, spherical axis points on "
        "the unit sphere, spatial feet of each link's common normal on its joint lines.")
    directions: dict[str, list[float]] | None = Field(
        default=None, description="Spatial chains: the joint lines' unit directions.")
    branch: int | None = Field(default=None, description="Closed chains: the assembly branch.")


class MotionLocation(BaseModel):
    """Where one desired location falls along the motion."""

    index: int = Field(description="The location's index in the request.")
    sample: int = Field(description="The sample that is the location's nearest point.")
    fraction: float = Field(description="That sample's place along the motion, 0 to 1.")
    distance: float = Field(description="Image-space distance of the location to the motion.")
    achieved: dict[str, Any] = Field(description="The nearest pose, in the location format.")


class MotionView(BaseModel):
    """A fitted mechanism sampled along the circuit it moves on."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "chain": "planar_rr", "circuit": "path",
        "design": {"u": [15.28, -12.3], "v": [-10.05, -6.46], "a": 26.4},
        "links": [["fixed_pivot", "moving_pivot"]],
        "samples": [{"joints": {"theta_deg": 90.6, "phi_deg": 247.5},
                     "pose": {"x": 0.04, "y": 0.02, "theta_deg": 39.9},
                     "points": {"fixed_pivot": [15.28, -12.3], "moving_pivot": [3.58, 11.37]}}],
        "locations": [{"index": 0, "sample": 0, "fraction": 0.0, "distance": 0.0032,
                       "achieved": {"x": 0.04, "y": 0.02, "theta_deg": 39.9}}],
        "characteristic_length": 1.0,
    }]})

    chain: str
    circuit: Literal["full-rotation", "rocking", "line", "path"] = Field(
        description="`full-rotation`: the crank turns fully round on the design's branch; "
        "`rocking`: one arc of crank angles, out on one branch and back on the other; `line`: "
        "a slide input without end (a PRRP with parallel slides), a window of the design's "
        "branch about the locations; `path`: "
        "an open chain's path through the locations' nearest joints, in order.")
    design: dict[str, Any]
    links: list[list[str]] = Field(description="Pairs of joint names joined by a link.")
    samples: list[MotionSample]
    locations: list[MotionLocation]
    characteristic_length: float
