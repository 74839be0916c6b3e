"""Requeue jobs whose worker died, as soon as their lease lapsed.

rq notices a SIGKILLed worker only when its started-registry entry expires, at least 60 s
after the last heartbeat, and only on a maintenance pass. Every job of ours holds a lease
(:class:`worker.jobs.Lease`) renewed every few seconds; a job still in the started registry
without a lease, and started longer than a lease ago, is abandoned. The reaper marks its
registry entry as expired and lets rq's own cleanup handle it, so rq's rules apply unchanged:
retry while retries are left, else fail and release the dependents (the fan-in).
"""

from __future__ import annotations

import logging
from datetime import datetime, timezone

from rq import Queue
from rq.job import Job

from worker.storage import SynthesisStore

log = logging.getLogger(__name__)

# Only jobs of this package hold leases; anything else on the queue is left to rq.
_OUR_FUNCTIONS = ("worker.jobs.run_chunk", "worker.jobs.finalize")


def find_abandoned(queue: Queue, store: SynthesisStore, grace: float) -> list[tuple[str, str]]:
    """Return ``(job id, execution id)`` of started jobs without a lease.

    Parameters
    ----------
    queue : rq.Queue
        The queue whose started registry is scanned.
    store : SynthesisStore
        For the leases.
    grace : float
        Seconds a job must have been started before a missing lease counts (the lease is
        written by the horse a moment after rq registers the job as started).
    """
    registry = queue.started_job_registry
    now = datetime.now(timezone.utc)
    abandoned = []
    for job_id, execution_id in registry.get_job_and_execution_ids(cleanup=False):
        if store.has_lease(job_id):
            continue
        job = Job.fetch(job_id, connection=queue.connection, serializer=queue.serializer)
        if job.func_name not in _OUR_FUNCTIONS or job.started_at is None:
            continue
        started = job.started_at.replace(tzinfo=job.started_at.tzinfo or timezone.utc)
        if (now - started).total_seconds() >= grace:
            abandoned.append((job_id, execution_id))
    return abandoned


def _settle_failed_chunks(queue: Queue, job_ids: list[str]) -> None:
    # A chunk abandoned on its last attempt is failed by rq's cleanup; settling it lets the
    # fan-in run and report the lost starts.
    from worker import scheduler

    for job in Job.fetch_many(job_ids, connection=queue.connection, serializer=queue.serializer):
        if job is not None and job.func_name == _OUR_FUNCTIONS[0] and job.is_failed:
            synthesis_id, chunk = job.args[0], int(job.args[1])
            scheduler.settle(queue.connection, synthesis_id, chunk, queue.name)


def reap(queue: Queue, store: SynthesisStore, grace: float, owner: str) -> list[str]:
    """Hand abandoned jobs to rq's cleanup (retry or fail); return their ids.

    One worker at a time does it (a lock), so a job is never retried twice for one death.
    """
    if not store.acquire_reaper_lock(owner):
        return []
    try:
        abandoned = find_abandoned(queue, store, grace)
        if not abandoned:
            return []
        registry = queue.started_job_registry
        # A score in the past makes the entry "expired" to rq: cleanup() then retries the job
        # if it has retries left, else moves it to failed and enqueues its dependents.
        queue.connection.zadd(
            registry.key, {f"{job_id}:{execution}": 1 for job_id, execution in abandoned}, xx=True
        )
        registry.cleanup()
        ids = [job_id for job_id, _ in abandoned]
        _settle_failed_chunks(queue, ids)
        log.warning("requeued or failed abandoned jobs (lease lapsed): %s", ", ".join(ids))
        return ids
    finally:
        store.release_reaper_lock()
