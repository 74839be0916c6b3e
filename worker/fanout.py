"""Fan-out of one synthesis into chunk jobs, their fair feeding, and their cancellation.

A synthesis of ``total`` starts becomes ``ceil(total / chunk_size)`` chunks, each a
contiguous batch of start indices. Submission stores the synthesis and enters it in the
round-robin of :mod:`worker.scheduler` in one transaction, then tops the chunk queue up;
workers keep topping it up as they take chunks, and whoever settles the last chunk enqueues
the fan-in (``finalize``) on the fan-in queue, which workers take first.
"""

from __future__ import annotations

import contextlib
import uuid
from dataclasses import dataclass
from typing import Any

from redis import Redis, RedisError
from rq.exceptions import InvalidJobOperation, NoSuchJobError
from rq.job import Job, JobStatus
from rq.serializers import JSONSerializer

from worker import constants as c
from worker import scheduler
from worker.scheduler import chunk_job_id, finalize_job_id, make_queue
from worker.storage import Command, SynthesisMeta, SynthesisStore, run_sync

__all__ = [
    "FarmOptions",
    "cancel",
    "chunk_job_id",
    "finalize_job_id",
    "make_queue",
    "plan_chunks",
    "start_count",
    "submission",
    "submit",
]


@dataclass(frozen=True)
class FarmOptions:
    """How a synthesis is farmed out (built from the service's settings)."""

    queue_name: str = c.DEFAULT_QUEUE_NAME
    chunk_size: int = c.DEFAULT_CHUNK_SIZE
    job_timeout: int = c.DEFAULT_JOB_TIMEOUT
    chunk_retries: int = c.DEFAULT_CHUNK_RETRIES
    result_ttl: int = c.DEFAULT_RESULT_TTL
    lease_ttl: int = c.DEFAULT_LEASE_TTL


def plan_chunks(total: int, chunk_size: int) -> list[list[int]]:
    """Split start indices ``0 .. total-1`` into contiguous batches of ``chunk_size``."""
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    return [list(range(lo, min(lo + chunk_size, total))) for lo in range(0, total, chunk_size)]


def start_count(request: Any) -> int:
    """Starts of a validated request: its initial guesses, then its random starts.

    Counted from the request itself, so that submission needs no solver set-up (the order
    is :func:`solver.multistart.prepare`'s).
    """
    return len(request.initial_guesses) + int(request.starts)


def submission(
    body: dict[str, Any], request: Any, options: FarmOptions, owner: str | None = None
) -> tuple[list[Command], SynthesisMeta]:
    """The one transaction that stores a synthesis and enters it in the round-robin."""
    chunks = plan_chunks(start_count(request), options.chunk_size)
    synthesis_id = uuid.uuid4().hex
    commands, meta = SynthesisStore.create_commands(
        synthesis_id,
        body,
        chunks,
        ttl=options.result_ttl,
        lease_ttl=options.lease_ttl,
        chunk_size=options.chunk_size,
        owner=owner,
        job_timeout=options.job_timeout,
        chunk_retries=options.chunk_retries,
    )
    return commands + scheduler.enlist_commands(owner, synthesis_id), meta


def submit(
    connection: Redis,
    body: dict[str, Any],
    request: Any,
    options: FarmOptions,
    owner: str | None = None,
) -> SynthesisMeta:
    """Store a validated request and top the chunk queue up.

    Parameters
    ----------
    connection : redis.Redis
        Client for storage and queue.
    body : dict
        The request body as the client sent it (stored, and re-parsed by every chunk).
    request : solver.schema.SynthesisRequest
        The same body, validated (a union of pydantic models, hence ``Any`` for mypy).
    options : FarmOptions
        Queue, chunking, timeouts, retries and TTLs.
    owner : str, optional
        Who submitted it (None in open mode): the round-robin shares per owner first.

    Returns
    -------
    SynthesisMeta
        The stored synthesis, in status ``queued``. Once stored it cannot be lost: should
        the enqueue below fail, a worker's maintenance pass feeds it.
    """
    commands, meta = submission(body, request, options, owner)
    run_sync(connection, commands)
    with contextlib.suppress(RedisError):
        # Best effort: stored is accepted; scheduler.recover()/feed() on any worker catch up.
        scheduler.feed(connection, options.queue_name)
    return meta


def cancel(connection: Redis, synthesis_id: str, queue_name: str) -> bool:
    """Cancel a synthesis: flag it, then drop its jobs that have not started.

    Running chunks see the flag between starts and inside a start (``should_stop``).

    Returns
    -------
    bool
        True if this call canceled it, False if it was canceled before. Raises
        :class:`worker.exceptions.NoSuchSynthesis` or :class:`worker.exceptions.AlreadyFinal`.
    """
    store = SynthesisStore(connection)
    meta = store.meta(synthesis_id)
    changed = store.cancel(synthesis_id)
    # Only fed chunks have jobs; the scheduler never feeds a canceled synthesis again.
    job_ids = [chunk_job_id(synthesis_id, k) for k in range(meta.fed)]
    droppable = {JobStatus.QUEUED, JobStatus.DEFERRED, JobStatus.SCHEDULED}
    for job in Job.fetch_many(job_ids, connection=connection, serializer=JSONSerializer):
        if job is None:
            continue
        try:
            if job.get_status(refresh=False) in droppable:
                job.cancel()
                # A canceled rq job is kept forever by default; expire it with the synthesis.
                job.cleanup(ttl=meta.ttl, remove_from_queue=False)
        except (InvalidJobOperation, NoSuchJobError):
            # Started, finished or gone in the meantime: a chunk that started will see the flag.
            continue
    return changed
