"""Fan-out of one synthesis into chunk jobs, plus a fan-in job, and their cancellation.

A synthesis of ``total`` starts becomes ``ceil(total / chunk_size)`` chunk jobs, each a
contiguous batch of start indices, and one ``finalize`` job that depends on all of them with
``allow_failure=True``: rq leaves a plain dependent of a failed parent DEFERRED forever, and
the fan-in must run to mark the synthesis failed when a chunk spent its retries.

The synthesis, its jobs and its place in the owner's quota are written in one MULTI/EXEC
transaction: a Redis failure during a submission leaves either all of it or nothing.
"""

from __future__ import annotations

import contextlib
import uuid
from dataclasses import dataclass
from typing import Any

from redis import Redis, WatchError
from rq import Queue, Retry
from rq.command import send_stop_job_command
from rq.exceptions import InvalidJobOperation, NoSuchJobError
from rq.job import Dependency, Job, JobStatus
from rq.serializers import JSONSerializer

from solver.multistart import prepare
from worker import constants as c
from worker.exceptions import QuotaExceeded
from worker.jobs import finalize, run_chunk
from worker.storage import SynthesisMeta, SynthesisStore, utc_now


@dataclass(frozen=True)
class FarmOptions:
    """How a synthesis is farmed out (built from the service's settings)."""

    queue_name: str = c.DEFAULT_QUEUE_NAME
    chunk_size: int = c.DEFAULT_CHUNK_SIZE
    job_timeout: int = c.DEFAULT_JOB_TIMEOUT
    chunk_retries: int = c.DEFAULT_CHUNK_RETRIES
    result_ttl: int = c.DEFAULT_RESULT_TTL
    max_active_per_owner: int | None = None
    max_seconds: float | None = None


def make_queue(connection: Redis, name: str) -> Queue:
    """Return the rq queue, always with the JSON serializer (nothing is pickled)."""
    return Queue(name, connection=connection, serializer=JSONSerializer)


def plan_chunks(total: int, chunk_size: int) -> list[list[int]]:
    """Split start indices ``0 .. total-1`` into contiguous batches of ``chunk_size``."""
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    return [list(range(lo, min(lo + chunk_size, total))) for lo in range(0, total, chunk_size)]


def chunk_job_id(synthesis_id: str, chunk: int) -> str:
    """rq job id of a chunk: derived from the synthesis, so nothing else needs storing."""
    return f"{synthesis_id}-chunk-{chunk}"


def finalize_job_id(synthesis_id: str) -> str:
    """rq job id of the fan-in job."""
    return f"{synthesis_id}-finalize"


def submit(
    connection: Redis,
    body: dict[str, Any],
    request: Any,
    options: FarmOptions,
    owner: str | None = None,
) -> SynthesisMeta:
    """Store a validated request and enqueue its chunks and fan-in, in one transaction.

    Parameters
    ----------
    connection : redis.Redis
        Client for storage and queue.
    body : dict
        The request body as the client sent it (stored, and re-parsed by every chunk).
    request : solver.schema.SynthesisRequest
        The same body, validated (a union of pydantic models, hence ``Any`` for mypy).
    options : FarmOptions
        Queue, chunking, timeouts, retries, TTLs and the owner's quota.
    owner : str, optional
        Keyed hash of the caller's API key (None in open mode, which has no quota).

    Returns
    -------
    SynthesisMeta
        The stored synthesis, in status ``queued``.

    Raises
    ------
    QuotaExceeded
        When the owner already has ``options.max_active_per_owner`` active syntheses.
    """
    task = prepare(request)
    chunks = plan_chunks(int(task.total_starts), options.chunk_size)
    synthesis_id = uuid.uuid4().hex  # 122 random bits: ids are not guessable
    store = SynthesisStore(connection)
    queue = make_queue(connection, options.queue_name)
    retry = Retry(max=options.chunk_retries) if options.chunk_retries > 0 else None
    common: dict[str, Any] = {
        "timeout": options.job_timeout,
        "result_ttl": options.result_ttl,
        "failure_ttl": options.result_ttl,
        "retry": retry,
    }
    chunk_ids = [chunk_job_id(synthesis_id, k) for k in range(len(chunks))]
    jobs = [
        queue.create_job(
            run_chunk,
            args=(synthesis_id, k, indices),
            job_id=chunk_ids[k],
            description=f"synthesis {synthesis_id} chunk {k} ({len(indices)} starts)",
            **common,
        )
        for k, indices in enumerate(chunks)
    ]
    fan_in = queue.create_job(
        finalize,
        args=(synthesis_id,),
        job_id=finalize_job_id(synthesis_id),
        description=f"synthesis {synthesis_id} fan-in",
        depends_on=Dependency(jobs=chunk_ids, allow_failure=True),
        status=JobStatus.DEFERRED,
        **common,
    )
    limit = options.max_active_per_owner if owner is not None else None
    with connection.pipeline(transaction=True) as pipe:
        while True:
            try:
                if limit is not None:
                    # WATCH the owner's active set: two submissions racing for the last slot
                    # cannot both pass the count.
                    pipe.watch(store.active_key(owner))  # type: ignore[arg-type]
                    if store.count_active(owner, pipeline=pipe) >= limit:  # type: ignore[arg-type]
                        raise QuotaExceeded(limit)
                pipe.multi()
                pipe.sadd(queue.redis_queues_keys, queue.key)
                meta = store.create(
                    synthesis_id,
                    body,
                    chunks,
                    ttl=options.result_ttl,
                    chunk_size=options.chunk_size,
                    owner=owner,
                    max_seconds=options.max_seconds,
                    pipeline=pipe,
                )
                for job in jobs:
                    queue.enqueue_job(job, pipeline=pipe)
                # What rq's own enqueue does for a job with unmet dependencies (its version
                # WATCHes the parents, which a transaction in MULTI mode cannot do).
                fan_in.register_dependency(pipeline=pipe)
                fan_in.save(pipeline=pipe)
                fan_in.cleanup(ttl=fan_in.ttl, pipeline=pipe)
                pipe.execute()
                return meta
            except WatchError:
                continue


def cancel(connection: Redis, synthesis_id: str, queue_name: str) -> bool:
    """Cancel a synthesis: flag it, drop its jobs that have not started, stop the others.

    A running chunk's horse is stopped by rq's stop-job command at once (a stopped job is
    never retried); the flag, which chunks read between solver iterations, is the fallback
    if the command does not arrive.

    Returns
    -------
    bool
        True if this call canceled it, False if it was canceled before. Raises
        :class:`worker.exceptions.NoSuchSynthesis` or :class:`worker.exceptions.AlreadyFinal`.
    """
    store = SynthesisStore(connection)
    meta = store.meta(synthesis_id)
    changed = store.cancel(synthesis_id)
    job_ids = [chunk_job_id(synthesis_id, k) for k in range(meta.n_chunks)]
    job_ids.append(finalize_job_id(synthesis_id))
    droppable = {JobStatus.QUEUED, JobStatus.DEFERRED, JobStatus.SCHEDULED}
    jobs = Job.fetch_many(job_ids, connection=connection, serializer=JSONSerializer)
    for chunk, job in enumerate(jobs):
        if job is None:
            continue
        try:
            status = job.get_status(refresh=False)
            if status in droppable:
                job.cancel()
                # A canceled rq job is kept forever by default; expire it with the synthesis.
                job.cleanup(ttl=meta.ttl, remove_from_queue=False)
            elif status == JobStatus.STARTED:
                send_stop_job_command(connection, job.id, serializer=JSONSerializer)
                if chunk < meta.n_chunks:  # its horse dies and can no longer say so
                    store.update_chunk(
                        synthesis_id, chunk, state=c.CHUNK_STOPPED, finished_at=utc_now()
                    )
        except (InvalidJobOperation, NoSuchJobError):
            # Started, finished or gone in the meantime: a chunk that started will see the flag.
            continue
    return changed
