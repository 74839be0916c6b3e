"""Fan-out of one synthesis into chunk jobs, plus a fan-in job, and their cancellation.

A synthesis of ``total`` starts becomes ``ceil(total / chunk_size)`` chunk jobs, each a
contiguous batch of start indices, and one ``finalize`` job that depends on all of them with
``allow_failure=True``: rq leaves a plain dependent of a failed parent DEFERRED forever, and
the fan-in must run to mark the synthesis failed when a chunk spent its retries.
"""

from __future__ import annotations

import contextlib
import uuid
from dataclasses import dataclass
from typing import Any

from redis import Redis
from rq import Queue, Retry
from rq.exceptions import InvalidJobOperation, NoSuchJobError
from rq.job import Dependency, Job, JobStatus
from rq.serializers import JSONSerializer

from solver.multistart import prepare
from worker import constants as c
from worker.jobs import finalize, run_chunk
from worker.storage import SynthesisMeta, SynthesisStore


@dataclass(frozen=True)
class FarmOptions:
    """How a synthesis is farmed out (built from the service's settings)."""

    queue_name: str = c.DEFAULT_QUEUE_NAME
    chunk_size: int = c.DEFAULT_CHUNK_SIZE
    job_timeout: int = c.DEFAULT_JOB_TIMEOUT
    chunk_retries: int = c.DEFAULT_CHUNK_RETRIES
    result_ttl: int = c.DEFAULT_RESULT_TTL
    lease_ttl: int = c.DEFAULT_LEASE_TTL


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
) -> SynthesisMeta:
    """Store a validated request and enqueue its chunks and fan-in.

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

    Returns
    -------
    SynthesisMeta
        The stored synthesis, in status ``queued``.
    """
    task = prepare(request)
    chunks = plan_chunks(int(task.total_starts), options.chunk_size)
    synthesis_id = uuid.uuid4().hex
    store = SynthesisStore(connection)
    meta = store.create(
        synthesis_id,
        body,
        chunks,
        ttl=options.result_ttl,
        lease_ttl=options.lease_ttl,
        chunk_size=options.chunk_size,
    )
    queue = make_queue(connection, options.queue_name)
    common: dict[str, Any] = {
        "timeout": options.job_timeout,
        "result_ttl": options.result_ttl,
        "failure_ttl": options.result_ttl,
        "retry": Retry(max=options.chunk_retries) if options.chunk_retries > 0 else None,
    }
    try:
        queue.enqueue_many(
            [
                Queue.prepare_data(
                    run_chunk,
                    args=(synthesis_id, k, indices),
                    job_id=chunk_job_id(synthesis_id, k),
                    description=f"synthesis {synthesis_id} chunk {k} ({len(indices)} starts)",
                    **common,
                )
                for k, indices in enumerate(chunks)
            ]
        )
        queue.enqueue_call(
            finalize,
            args=(synthesis_id,),
            job_id=finalize_job_id(synthesis_id),
            description=f"synthesis {synthesis_id} fan-in",
            depends_on=Dependency(
                jobs=[chunk_job_id(synthesis_id, k) for k in range(len(chunks))],
                allow_failure=True,
            ),
            **common,
        )
    except Exception:
        # Without its jobs the synthesis would wait forever; say why, best effort (Redis is
        # most likely gone, and the caller reports the original error).
        with contextlib.suppress(Exception):
            store.fail(synthesis_id, "could not enqueue the synthesis' jobs")
        raise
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
    job_ids = [chunk_job_id(synthesis_id, k) for k in range(meta.n_chunks)]
    job_ids.append(finalize_job_id(synthesis_id))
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
