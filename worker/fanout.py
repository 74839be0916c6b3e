"""Fan-out of one synthesis into chunk jobs, their fair feeding, and their cancellation.

A synthesis of ``total`` starts becomes ``ceil(total / chunk_size)`` chunks, its start
indices dealt among them (:func:`plan_chunks`). Submission stores the synthesis and enters it in the
scheduler of :mod:`worker.scheduler` and tops the chunk queue up, in one transaction;
workers keep topping it up as they take chunks, and whoever settles the last chunk enqueues
the fan-in (``finalize``) on the fan-in queue, which workers take first.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from redis import Redis, RedisError, WatchError
from redis.client import Pipeline
from redis.exceptions import ConnectionError as RedisConnectionError
from redis.exceptions import TimeoutError as RedisTimeoutError
from rq.command import send_stop_job_command
from rq.exceptions import InvalidJobOperation, NoSuchJobError
from rq.job import Job, JobStatus
from rq.serializers import JSONSerializer

from solver.synthesis.task import search_cells
from worker import constants as c
from worker import scheduler
from worker.exceptions import AlreadyClaimed, QuotaExceeded
from worker.replication import confirm_replicated, pinned_pipeline, wait_for_replicas
from worker.scheduler import chunk_job_id, finalize_job_id, make_queue
from worker.storage import Command, SynthesisMeta, SynthesisStore, utc_now

__all__ = [
    "FarmOptions",
    "IdempotencyClaim",
    "cancel",
    "chunk_job_id",
    "finalize_job_id",
    "make_queue",
    "plan_chunks",
    "start_count",
    "submission",
    "submit",
    "submit_many",
]


@dataclass(frozen=True)
class FarmOptions:
    """How a synthesis is farmed out (built from the service's settings)."""

    queue_name: str = c.DEFAULT_QUEUE_NAME
    chunk_size: int | None = None
    """Starts per chunk; None: :func:`worker.constants.chunk_size_for` the request's chain."""
    job_timeout: int = c.DEFAULT_JOB_TIMEOUT
    chunk_retries: int = c.DEFAULT_CHUNK_RETRIES
    result_ttl: int = c.DEFAULT_RESULT_TTL
    max_active_per_owner: int | None = None
    max_seconds: float | None = None
    min_replica_acks: int = 0
    """Replicas that must acknowledge a submission before it counts as stored (``WAIT``)."""
    replica_ack_timeout: float = 1.0
    """Seconds a submission waits for those acknowledgements."""


@dataclass(frozen=True)
class IdempotencyClaim:
    """An ``Idempotency-Key`` to store with a submission, in the submission's transaction."""

    key: str
    """Its Redis key (:meth:`worker.storage.SynthesisStore.idempotency_key`)."""
    digest: str
    """A hash of the request body: a retry must send the same body."""
    ttl: int = c.IDEMPOTENCY_TTL
    """Seconds the key is remembered."""


def plan_chunks(total: int, chunk_size: int) -> list[list[int]]:
    """Deal start indices ``0 .. total-1`` into ``ceil(total / chunk_size)`` chunks of at
    most ``chunk_size``, chunk ``k`` taking ``k, k + n, k + 2n, ...``.

    Dealt, not cut into runs: the starts come ranked (the exact seeds best fit first, then
    the random draws), and a later start descends longer, so runs of them made the last
    chunk the slowest; a 32-start planar_4r's second run of 16 took 320 ms to the first's
    230 ms, and its synthesis waited for it."""
    if chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1, got {chunk_size}")
    count = -(-total // chunk_size)
    return [list(range(k, total, count)) for k in range(count)]


def start_count(request: Any) -> int:
    """Starts of a validated request: its initial guesses, then its random starts.

    Counted from the request itself, so that submission needs no solver set-up (the order
    is :func:`solver.synthesis.multistart.prepare`'s).
    """
    return len(request.initial_guesses) + int(request.starts)


def submission(
    body: dict[str, Any], request: Any, options: FarmOptions, owner: str | None = None,
    idle_workers: int = 0,
) -> tuple[list[Command], SynthesisMeta]:
    """The one transaction that stores a synthesis and enters it in the round-robin; its
    chunks are sized for the ``idle_workers`` waiting now (:func:`worker.constants.chunk_size_for`)."""
    total = start_count(request)
    chunk_size = options.chunk_size or c.chunk_size_for(request.chain, total, idle_workers)
    chunks = plan_chunks(total, chunk_size)
    synthesis_id = uuid.uuid4().hex
    commands, meta = SynthesisStore.create_commands(
        synthesis_id,
        body,
        chunks,
        ttl=options.result_ttl,
        chunk_size=chunk_size,
        owner=owner,
        job_timeout=options.job_timeout,
        chunk_retries=options.chunk_retries,
        max_seconds=options.max_seconds,
        cells=search_cells(request),
    )
    return commands + scheduler.enlist_commands(owner, synthesis_id), meta


def submit_many(
    connection: Redis,
    items: Sequence[tuple[dict[str, Any], Any]],
    options: FarmOptions,
    owner: str | None = None,
    claim: IdempotencyClaim | None = None,
) -> list[SynthesisMeta]:
    """Store validated requests and top the chunk queue up, in one transaction.

    Parameters
    ----------
    connection : redis.Redis
        Client for storage and queue.
    items : sequence of (dict, SynthesisRequest)
        Each request body as the client sent it (stored, and re-parsed by every chunk), and
        the same body validated (a union of pydantic models, hence ``Any`` for mypy).
    options : FarmOptions
        Queue, chunking, timeouts, retries, TTLs and the owner's quota.
    owner : str, optional
        Keyed hash of the caller's API key (None in open mode, which has no quota): the
        scheduler shares per owner first.
    claim : IdempotencyClaim, optional
        An idempotency key for a single item: it is stored in the same transaction as the
        synthesis, naming it, so a key never exists without its synthesis (a claim stored
        first could outlive a request that died before storing, and block the key).

    Returns
    -------
    list of SynthesisMeta
        The stored syntheses, in status ``queued``. Once stored they cannot be lost: the
        same transaction picks the chunks that top the queue up, and should their enqueue
        fail, a worker's maintenance pass (:func:`worker.scheduler.recover`) enqueues them.
        A queue that holds its window already needs no pick (the worker that takes the
        queued job feeds the next, from rings that hold these by then), and the pick's
        keys grow with every active synthesis: 1000 queued ones made a submission 40 ms
        (``python bench/service_bench.py --only latency``). So a full queue, read first, is
        read again in the transaction instead; should a worker have emptied it in between,
        the queue is fed after the transaction (:func:`worker.scheduler.feed`).

    Raises
    ------
    QuotaExceeded
        When the owner's active syntheses and these would exceed
        ``options.max_active_per_owner``; then nothing is stored.
    AlreadyClaimed
        When ``claim``'s key already names a synthesis; then nothing is stored.
    """
    if claim is not None and len(items) != 1:
        raise ValueError(f"an idempotency claim is for one request, got {len(items)}")
    queue_key = make_queue(connection, options.queue_name).key
    queued, idle = queue_state(connection, queue_key)
    # Every idle worker gets a chunk now, not only once a running chunk feeds the next.
    window = max(c.QUEUE_WINDOW, idle)
    commands: list[Command] = []
    metas = []
    for body, request in items:
        more, meta = submission(body, request, options, owner, idle)
        commands += more
        metas.append(meta)
    adding = [(owner, meta.id) for meta in metas]
    full = queued >= window
    if full:
        commands.append(("llen", (queue_key,), {}))
    else:
        commands += scheduler.pick_commands(connection, options.queue_name, window, adding)
    limit = options.max_active_per_owner if owner is not None else None
    with pinned_pipeline(connection) as pipe:
        if limit is None and claim is None:
            for name, args, kwargs in commands:
                getattr(pipe, name)(*args, **kwargs)
            *_, picked = pipe.execute()
        else:
            try:
                picked = _run_guarded(
                    connection, pipe, commands, owner, limit, len(items), claim, metas[0].id
                )
            except AlreadyClaimed:
                # A replay is a 202 too: the first request's synthesis must be replicated.
                confirm_replicated(pipe, options.min_replica_acks, options.replica_ack_timeout)
                raise
        wait_for_replicas(pipe, options.min_replica_acks, options.replica_ack_timeout)
    with contextlib.suppress(RedisError):
        # Nothing to enqueue while the workers are busy: the queue holds its window already.
        if not full:
            scheduler.enqueue_picks(connection, options.queue_name, picked)
        elif int(picked) < window:  # emptied since the first read: pick now
            scheduler.feed(connection, options.queue_name, window)
    return metas


def queue_state(connection: Redis, queue_key: str) -> tuple[int, int]:
    """The chunk queue's length and the count of idle workers, in one round trip."""
    with connection.pipeline(transaction=False) as reads:
        reads.llen(queue_key)
        scheduler.count_idle(reads)
        queued, idle = reads.execute()
    return int(queued), int(idle)


def _check_unclaimed(raw: bytes | str | None) -> None:
    """Raise :class:`AlreadyClaimed` when an idempotency key's value names a synthesis."""
    value = raw.decode() if isinstance(raw, bytes) else (raw or "")
    synthesis_id, _, digest = value.partition(":")
    # "pending:<digest>" was stored by versions that claimed a key before storing its
    # synthesis; one left behind names nothing, and this submission takes the key over.
    if synthesis_id and synthesis_id != "pending":
        raise AlreadyClaimed(synthesis_id, digest)


def _run_guarded(
    connection: Redis,
    pipe: Pipeline,
    commands: Sequence[Command],
    owner: str | None,
    limit: int | None,
    adding: int,
    claim: IdempotencyClaim | None,
    synthesis_id: str,
) -> Any:
    """Run the submission's transaction on ``pipe`` under WATCH, if the owner's quota
    (``limit``, None: none) has room and ``claim``'s key names no synthesis yet; return the
    picks' reply.

    Two submissions racing for the last slot of a quota, or for one idempotency key, cannot
    both pass: the one whose watched keys changed retries its checks. A WatchError that a
    lost connection caused is raised as that error (a 503 in the API), not retried here.
    """
    store = SynthesisStore(connection)
    watched = [store.active_key(owner)] if limit is not None and owner is not None else []
    watched += [claim.key] if claim is not None else []
    for attempt in range(c.SUBMIT_ATTEMPTS):
        try:
            pipe.watch(*watched)  # type: ignore[no-untyped-call]  # redis-py leaves watch() unannotated
            if claim is not None:  # first: a replay is answered whatever the quota
                _check_unclaimed(pipe.get(claim.key))
            if limit is not None and owner is not None:
                if store.count_active(owner, pipeline=pipe) + adding > limit:
                    raise QuotaExceeded(limit)
            pipe.multi()
            for name, args, kwargs in commands:
                getattr(pipe, name)(*args, **kwargs)
            if claim is not None:
                pipe.set(claim.key, f"{synthesis_id}:{claim.digest}", ex=claim.ttl)
            return pipe.execute()[len(commands) - 1]
        except WatchError as exc:
            lost = exc.__context__
            if isinstance(lost, (RedisConnectionError, RedisTimeoutError)):
                raise lost from None
            if attempt == c.SUBMIT_ATTEMPTS - 1:
                raise
    raise AssertionError("unreachable: the last attempt returns or raises")


def submit(
    connection: Redis,
    body: dict[str, Any],
    request: Any,
    options: FarmOptions,
    owner: str | None = None,
    claim: IdempotencyClaim | None = None,
) -> SynthesisMeta:
    """Store one validated request and top the chunk queue up (see :func:`submit_many`)."""
    return submit_many(connection, [(body, request)], options, owner, claim)[0]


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
    # Only fed chunks have jobs; the scheduler never feeds a canceled synthesis again.
    job_ids = [chunk_job_id(synthesis_id, k) for k in range(meta.fed)]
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
                # Its horse dies and can no longer say so.
                store.update_chunk(synthesis_id, chunk, state=c.CHUNK_STOPPED, finished_at=utc_now())
        except (InvalidJobOperation, NoSuchJobError, ValueError):
            # Started, finished or gone in the meantime: a chunk that started will see the
            # flag. rq's cancel lists the job's executions, then reads each: one that ended
            # in between is a ValueError ("Execution ... not found in Redis"), which was a
            # 500 on a DELETE of the page's live editing.
            continue
    return changed
