"""rq job functions: a chunk of starts, and the fan-in that finalises a synthesis.

Both take only JSON-able arguments (ids and start indices) because the queue uses rq's JSON
serializer; everything else is read from :mod:`worker.storage`. Both are idempotent: a retry
after a crash or an abandoned run repeats no recorded start and cannot undo a cancel.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from datetime import datetime, timezone
from types import FrameType
from typing import Any

from pydantic import ValidationError
from redis import RedisError
from redis.client import PubSub
from rq import Queue, get_current_job
from rq.job import Job
from rq.timeouts import JobTimeoutException

from solver.chains import chain_or_group
from solver.errors import Cancelled, SolverError
from solver.synthesis import starts
from solver.synthesis.multistart import prepare, run_start, summarize
from solver.synthesis.report import Appraisal, appraise, representatives
from solver.synthesis.schema import parse_synthesis
from solver.synthesis.task import Task
from worker import constants as c
from worker import reasons, scheduler, stats
from worker.exceptions import NoSuchSynthesis
from worker.recorder import Recorder
from worker.storage import ChunkRecord, SynthesisStore, utc_now

log = logging.getLogger(__name__)

HAND_BACK = threading.Event()
"""Set when the worker is stopping gracefully (by ``SIGUSR1`` in a horse, by the worker
itself for a chunk in its thread): the running chunk finishes its current start, then gives
its remaining starts back to the scheduler."""


class Overtime:
    """rq's job timeout for a chunk run in a worker's thread, kept by the chunk itself.

    The timer of :class:`worker.main.OvertimePenalty` sets it; the chunk's cancel probe, which
    the solver polls every outer iteration and the chunk before every start, raises rq's
    ``JobTimeoutException`` there. rq's own ``TimerDeathPenalty`` raises it asynchronously
    wherever the thread is: inside numba's dispatcher it surfaced as ``SystemError ...
    returned a result with an exception set`` (3 of 6 runs of
    ``tests/worker/test_worker_process.py -k past_its_job_timeout``), not a timeout.
    """

    def __init__(self) -> None:
        self._message: str | None = None

    def start(self, message: str) -> None:
        """The job ran past its time: raise ``message`` at the next check."""
        self._message = message

    def clear(self) -> None:
        """A new job, or none: nothing to raise."""
        self._message = None

    def check(self) -> None:
        """Raise ``JobTimeoutException`` if the job ran past its time."""
        if self._message is not None:
            raise JobTimeoutException(self._message)


OVERTIME = Overtime()
"""The running chunk's :class:`Overtime` (a worker runs one job at a time)."""


DETERMINISTIC_ERRORS: tuple[type[BaseException], ...] = (
    MemoryError,  # under the worker's address-space limit: the request is too big for it
    SolverError,
    ValidationError,
    ValueError,  # numpy's LinAlgError among them
    ArithmeticError,
    TypeError,
    KeyError,
    IndexError,
)
"""Errors that the same request raises again on any retry: the synthesis fails at once with
the reason, rather than after every retry. Anything else (a lost Redis, a timeout, a killed
horse) is a crash, and rq retries the job."""


DEQUEUED_AT: float | None = None
"""``time.time()`` when the worker took the running job (set by
:meth:`worker.main.SynthesisWorker.execute_job` before it forks, so a horse inherits it, or
starts the chunk's thread):
the chunk's ``pickup`` phase runs from the synthesis' creation to there, and its ``fork``
phase from there to the job function."""


def request_hand_back(signum: int, frame: FrameType | None) -> None:
    """Signal handler (``SIGUSR1``) that sets :data:`HAND_BACK`."""
    HAND_BACK.set()


class CancelProbe:
    """``should_stop`` callable: reads the synthesis' status at most every ``interval`` s.

    The solver polls it every outer iteration (milliseconds apart), so reads are throttled;
    once it saw a final status it answers True without asking again.
    """

    def __init__(
        self,
        store: SynthesisStore,
        synthesis_id: str,
        interval: float,
        deadline: float | None = None,
    ) -> None:
        self._store = store
        self._synthesis_id = synthesis_id
        self._interval = interval
        self._deadline = deadline
        self._next_check = 0.0
        self._stopped = False

    def check_now(self) -> bool:
        """Read the status now; True when the synthesis is canceled, final or expired.

        Past the synthesis' deadline it is failed here, by whichever chunk sees it first.
        """
        if self._deadline is not None and time.time() > self._deadline:
            self._store.fail(
                self._synthesis_id,
                "stopped: it ran past this service's time limit for one synthesis",
            )
        status = self._store.status(self._synthesis_id)
        self._stopped = status is None or status in c.TERMINAL_STATUSES
        self._next_check = time.monotonic() + self._interval
        return self._stopped

    def saw(self, status: str | None) -> bool:
        """Take a status read with a write (:meth:`SynthesisStore.record_start`) as a check
        made now; past the deadline, check again here (the check fails the synthesis)."""
        if self._deadline is not None and time.time() > self._deadline:
            return self.check_now()
        self._stopped = self._stopped or status is None or status in c.TERMINAL_STATUSES
        self._next_check = time.monotonic() + self._interval
        return self._stopped

    def __call__(self) -> bool:
        OVERTIME.check()
        if self._stopped:
            return True
        if time.monotonic() < self._next_check:
            return False
        return self.check_now()


def _current_job() -> Job:
    job = get_current_job()
    if job is None:
        raise RuntimeError("worker.jobs functions run inside an rq job")
    return job


def _worker_name(job: Job) -> str:
    return job.worker_name or socket.gethostname()


def _feed(job: Job) -> None:
    # This chunk just left the queue: top it up, so that idle workers get the next chunks.
    try:
        scheduler.feed(job.connection, job.origin)
    except RedisError as exc:  # the maintenance pass feeds too
        log.warning("feeding the queue failed: %s", exc)


class SplitProbe:
    """Callable: whether an idle worker waits for some of this chunk's starts.

    It asks Redis (:func:`worker.scheduler.serve_hungry`, which takes the idle worker's
    note) at most every ``interval`` seconds; the first call asks at once. A start's record
    counts the idle workers on its way (:meth:`heard`): while the latest count is younger
    than ``interval`` and zero, there is no one to ask for, and a chunk of short starts
    asks only when a worker is idle (each ask is a round trip, 0.3-0.5 ms from a computing
    process: a tenth of a second on a 256-start planar_4r).

    A worker noted hungry also says so on :data:`worker.scheduler.HUNGRY_CHANNEL`, which
    the probe reads without waiting (2 us a look). While it listens, it asks at its first
    look and on each message only: a worker that went idle had waited 40-50 ms for its
    split at the end of a 256-start planar_4r on two workers (the next batch of records to
    count it, then the interval), a share of the tail that only one worker computed. A
    message missed (a subscription that reconnected) is said again by the idle worker's
    next maintenance pass, which notes it again. The counts and the interval are for a
    probe whose subscription failed.
    """

    def __init__(self, connection: Any, worker: str, queue_name: str, interval: float) -> None:
        self._connection = connection
        self._worker = worker
        self._queue_name = queue_name
        self._interval = interval
        self._next_ask = 0.0
        self._asked = False
        self._idle = 0
        self._heard_at = -math.inf
        self._bell = _hunger_bell(connection)
        self._rung()  # notes made before this chunk began: its first ask covers them

    def heard(self, idle: int, at: float) -> None:
        """Take a count of idle workers made at ``time.monotonic()`` ``at``."""
        if at >= self._heard_at:
            self._idle, self._heard_at = idle, at

    def _rung(self) -> bool:
        """Whether a worker was noted hungry since the last look (its name was published)."""
        global _BELL
        if self._bell is None:
            return False
        rung = False
        try:
            while self._bell.get_message(timeout=0.0) is not None:
                rung = True
        except (RedisError, OSError):  # the counts in the records still tell
            _BELL, self._bell = None, None
        return rung

    def __call__(self) -> bool:
        now = time.monotonic()
        rung = self._rung()
        if self._bell is not None:  # every note is heard: ask at the first look and on a message
            if self._asked and not rung:
                return False
        elif now < self._next_ask or (self._idle == 0 and now - self._heard_at < self._interval):
            return False
        self._asked, self._next_ask = True, now + self._interval
        return scheduler.serve_hungry(self._connection, self._worker, self._queue_name) is not None


_BELL: tuple[int, PubSub] | None = None
"""This process's subscription to :data:`worker.scheduler.HUNGRY_CHANNEL` and the process
it was made in: the chunks a worker runs in its thread share one, a forked horse makes its
own."""


def _hunger_bell(connection: Any) -> PubSub | None:
    """This process's subscription to the hungry channel (None if Redis refused it)."""
    global _BELL
    if _BELL is not None and _BELL[0] == os.getpid():
        return _BELL[1]
    try:
        bell: PubSub = connection.pubsub(ignore_subscribe_messages=True)
        bell.subscribe(scheduler.HUNGRY_CHANNEL)
    except RedisError as exc:
        log.warning("listening for hungry workers failed: %s", exc)
        return None
    _BELL = (os.getpid(), bell)
    return bell


def _prepared_task(request: dict[str, Any], shared: dict[str, Any] | None) -> Any:
    """The synthesis' solver task, with what its chunks computed for all the starts
    (:meth:`worker.storage.SynthesisStore.chunk_inputs`).

    A horse is a fresh fork, and a worker's thread may have run other syntheses since its
    last chunk of this one: the exact seeds and a closed chain's dyad pool that an earlier
    chunk computed are read back, not computed again (the fan-in's report lists
    the seeds: recomputing them was a quarter of a planar_4r fan-in).
    """
    task = prepare(parse_synthesis(request))
    if shared is not None:
        starts.adopt_shared_state(task, shared)
    return task


def run_chunk(synthesis_id: str, chunk: int, indices: list[int]) -> dict[str, Any]:
    """Run a batch of starts of a synthesis and record each one as it finishes.

    Parameters
    ----------
    synthesis_id : str
        The synthesis.
    chunk : int
        Chunk number, for the chunk record.
    indices : list of int
        Start indices of this chunk.

    Returns
    -------
    dict
        ``{"chunk", "state", "ran", "worker", "given_back"}``: small, it lands in rq's job
        result.
    """
    entered, entered_at = time.perf_counter(), time.time()
    job = _current_job()
    connection = job.connection
    store = SynthesisStore(connection)
    worker = _worker_name(job)
    _feed(job)
    try:
        meta = store.meta(synthesis_id)
    except NoSuchSynthesis:  # expired while it waited in the queue: nothing to settle
        return {"chunk": chunk, "state": c.CHUNK_STOPPED, "ran": 0, "worker": worker}
    probe = CancelProbe(store, synthesis_id, c.CANCEL_POLL_INTERVAL, meta.deadline)
    if probe.saw(meta.status):  # the status just read, a round trip less than asking again
        with contextlib.suppress(NoSuchSynthesis):  # expired: nothing is left to settle
            scheduler.settle(connection, synthesis_id, chunk, job.origin)
        return {"chunk": chunk, "state": c.CHUNK_STOPPED, "ran": 0, "worker": worker}
    record = store.update_chunk(
        synthesis_id, chunk, worker=worker, state=c.CHUNK_RUNNING, started_at=utc_now(), error=None
    )
    if record.starts:  # a split since the job was enqueued gave some starts to another chunk
        mine = set(record.starts)
        indices = [i for i in indices if i in mine]
    if meta.status == c.STATUS_QUEUED:  # the first chunk to start moves it (2 round trips)
        store.mark_running(synthesis_id, meta.ttl)
    claimed = time.perf_counter()
    ran = 0
    state = c.CHUNK_FINISHED
    given_back: list[int] = []
    given_away: list[int] = []  # split off for idle workers while this chunk ran
    hungry = SplitProbe(connection, worker, job.origin, c.SPLIT_POLL_INTERVAL)
    cpu_start = time.process_time()  # with the wall times, shows how much of a core it got
    wall_start = time.perf_counter()
    computing = recording = 0.0
    first_start: float | None = None
    recorder = Recorder(store, synthesis_id, meta.ttl, probe.saw, hungry.heard)
    try:
        request, shared, recorded = store.chunk_inputs(synthesis_id)
        task = _prepared_task(request, shared)
        saved = starts.shared_parts(task)
        # A retry after a crash skips what the previous attempt already recorded: start i
        # depends only on (seed, i), so its record is the same whoever computed it.
        todo = [i for i in indices if i not in recorded]
        position = 0
        hint = chain_or_group(meta.chain).start_seconds  # a start's time until one has run
        while position < len(todo):
            if HAND_BACK.is_set():  # the worker is stopping: the rest goes elsewhere
                given_back = todo[position:]
                break
            if probe():  # the last start's record read the status; an older read is asked again
                state = c.CHUNK_STOPPED
                break
            half = position + (len(todo) - position + 1) // 2
            pace = computing / ran if ran else hint
            if len(todo) - half >= 1 and pace * (len(todo) - half) >= c.SPLIT_MIN_SECONDS and hungry():
                give = todo[half:]
                keep = [i for i in indices if i not in given_away and i not in give]
                if scheduler.split(connection, synthesis_id, chunk, keep, give, job.origin) is not None:
                    given_away += give
                    todo = todo[:half]
            index = todo[position]
            position += 1
            began = time.perf_counter()
            first_start = began if first_start is None else first_start
            try:
                start = run_start(task, index, should_stop=probe)
            except Cancelled:
                state = c.CHUNK_STOPPED
                break
            computed = time.perf_counter()
            recorder.record(start)
            ran += 1
            if starts.shared_parts(task) != saved:  # this start computed seeds or a pool
                saved = starts.shared_parts(task)
                shared = starts.shared_state(task)
                if shared is not None:  # always true here (a part was just computed)
                    recorder.save_shared_state(shared)
            computing += computed - began
            recording += time.perf_counter() - computed
        waited = time.perf_counter()
        recorder.close()
        recording += time.perf_counter() - waited
    except DETERMINISTIC_ERRORS as exc:
        recorder.close(quietly=True)
        reason = reasons.describe(exc)
        if isinstance(exc, MemoryError):
            reason = "it needs more memory than a worker may use (MOTIONSYNTH_WORKER_MEMORY_MB)"
        log.error("synthesis %s chunk %d failed for good: %s", synthesis_id, chunk, reason)
        store.update_chunk(
            synthesis_id, chunk, state=c.CHUNK_FAILED, error=reason, finished_at=utc_now()
        )
        store.fail(synthesis_id, f"the solver cannot run this request: {reason}")
        scheduler.settle(connection, synthesis_id, chunk, job.origin)
        return {"chunk": chunk, "state": c.CHUNK_FAILED, "ran": ran, "worker": worker}
    except Exception as exc:
        recorder.close(quietly=True)
        store.update_chunk(
            synthesis_id,
            chunk,
            state=c.CHUNK_FAILED,
            error=reasons.describe(exc),  # the full exception goes to rq's log
            finished_at=utc_now(),
        )
        if not job.should_retry:  # the last attempt: the fan-in must run to report it
            scheduler.settle(connection, synthesis_id, chunk, job.origin)
        raise
    kept = [i for i in indices if i not in given_back and i not in given_away]
    recorded = store.done_indices(synthesis_id)
    done = len(set(kept) & recorded)
    ahead = 0.0
    if state == c.CHUNK_FINISHED and not given_back and len(recorded) < meta.total:
        ahead_start = time.perf_counter()
        appraise_ahead(store, synthesis_id, chunk, task, worker, meta.ttl, job.origin)
        ahead = time.perf_counter() - ahead_start
    phases = {
        **(_pickup(meta.created_at, DEQUEUED_AT, entered_at) if DEQUEUED_AT is not None else {}),
        "claim": claimed - entered,
        "setup": (first_start or time.perf_counter()) - claimed,
        "starts": computing,
        "records": recording,
        **({"ahead": ahead} if ahead else {}),
    }
    store.update_chunk(
        synthesis_id,
        chunk,
        starts=kept,
        state=state,
        done=done,
        finished_at=utc_now(),
        cpu_s=time.process_time() - cpu_start,
        phases=phases,
    )
    seconds = time.perf_counter() - wall_start
    if ran:
        stats.observe(connection, stats.CHUNKS, meta.chain, seconds, ran)
    if state == c.CHUNK_FINISHED and not given_back and len(recorded) >= meta.total:
        # Every start is recorded: this chunk, the last to end, holds the task, and a fan-in
        # job would fork a horse to do the same (a fifth of a 1-start planar_rr's round trip,
        # 0.1 s of a 32-start planar_4r's). Written before the settle, the result makes that
        # settle enqueue no fan-in; two chunks ending together both merge, and the first
        # result written stands (:meth:`worker.storage.SynthesisStore.finish`). A crash in
        # between leaves a final synthesis, which recovery then leaves alone. Anything amiss
        # (an error in the merge) is left to the fan-in job, which reports it as it would
        # for any synthesis.
        results = store.start_results(synthesis_id)
        if len(results) == meta.total:
            try:
                merge_start = time.perf_counter()
                if _write_result(store, synthesis_id, task, results):
                    stats.observe(connection, stats.FANIN, "all", time.perf_counter() - merge_start)
            except DETERMINISTIC_ERRORS as exc:
                log.warning("synthesis %s: merged by a fan-in job after %s", synthesis_id, exc)
    scheduler.settle(
        connection, synthesis_id, chunk, job.origin, give_back=given_back, seconds=seconds
    )
    return {
        "chunk": chunk,
        "state": state,
        "ran": ran,
        "worker": worker,
        "given_back": len(given_back),
    }


AHEAD_ERRORS: tuple[type[BaseException], ...] = (RedisError, *DETERMINISTIC_ERRORS)
"""What stops :func:`appraise_ahead` and no more: the merge computes what it did not."""


def appraise_ahead(store: SynthesisStore, synthesis_id: str, chunk: int, task: Any, worker: str,
                   ttl: int, queue_name: str) -> int:
    """While other chunks run a synthesis' last starts, appraise its likely solutions for
    the merge; how many this worker appraised.

    A merge is serial and mostly appraisals (:func:`solver.synthesis.report.appraise`: 55
    of the 63 ms of a 256-start planar_4r's), each a function of one start's record. So
    when this chunk ends with none of the synthesis' chunks queued, others still running
    and no job waiting in the queue, its worker appraises the :func:`representatives` of
    the starts recorded so far, the worst first: the merge, which takes them best first,
    meets it in the middle, reading what it finds saved (:func:`_write_result`). It claims
    them all at once (a third chunk ending then leaves them to it, and its worker is free
    for a split), and stops when the synthesis is final or a job waits in the queue (another
    synthesis' chunk must not wait on this one), giving back the claims it did not make. A
    failure here only leaves the merge more to do.

    Only then: the chunks that end while others are queued are followed by one of those,
    so a lone worker never appraises twice.
    """
    if not isinstance(task, Task):  # a group's members number their starts anew
        return 0
    queue_key = Queue.redis_queue_namespace_prefix + queue_name
    count = 0
    try:
        others = [r for r in store.chunks(synthesis_id) if r.chunk != chunk]
        if not any(r.state == c.CHUNK_RUNNING for r in others) or any(
                r.state == c.CHUNK_QUEUED for r in others) or store.appraising(synthesis_id):
            return 0
        chosen = {int(r["index"]): r for r in representatives(task, store.start_results(synthesis_id))}
        mine, status, waiting = store.claim_appraisals(
            synthesis_id, list(reversed(chosen)), worker, ttl, queue_key)
        for position, index in enumerate(mine):
            if status != c.STATUS_RUNNING or waiting or HAND_BACK.is_set():
                store.release_appraisals(synthesis_id, mine[position:])
                break
            status, waiting = store.save_appraisal(
                synthesis_id, index, appraise(task, chosen[index]), ttl, queue_key)
            count += 1
    except AHEAD_ERRORS as exc:
        log.warning("synthesis %s: appraising ahead of the merge stopped: %s", synthesis_id,
                    reasons.describe(exc))
    return count


def _appraised(store: SynthesisStore, synthesis_id: str, task: Any) -> Callable[[dict[str, Any]], Appraisal] | None:
    """The merge's appraisals (``summarize``'s ``appraised``): the saved ones
    (:func:`appraise_ahead`), a missing one read again (it may have been saved since the
    merge began), else computed; None when no worker appraised ahead."""
    saved = store.appraisals(synthesis_id)
    if saved is None or not isinstance(task, Task):
        return None

    def appraised(start: dict[str, Any]) -> Appraisal:
        index = int(start["index"])
        found = saved.get(index)
        if found is None:
            found = store.appraisal(synthesis_id, index)
        if found is None:
            return appraise(task, start)
        rows, report = found
        return rows, report

    return appraised


def _pickup(created_at: str | None, dequeued_at: float, entered_at: float) -> dict[str, float]:
    """The ``pickup`` (creation to dequeue; none for a synthesis without its creation
    time) and ``fork`` (dequeue to the job function) phases, in seconds."""
    fork = {"fork": entered_at - dequeued_at}
    if not created_at:
        return fork
    return {"pickup": dequeued_at - datetime.fromisoformat(created_at).timestamp()} | fork


def _starts_text(starts: list[int]) -> str:
    """``starts 2-3``, ``starts 1, 3``, ``starts 0, 4, ..., 60 (16 starts)``: a chunk's
    starts as a reason names them (a chunk's starts are dealt, :func:`worker.fanout.plan_chunks`)."""
    if not starts:
        return "no starts"
    if len(starts) > 1 and starts == list(range(starts[0], starts[-1] + 1)):
        return f"starts {starts[0]}-{starts[-1]}"
    if len(starts) <= 6:
        return "starts " + ", ".join(map(str, starts))
    return f"starts {starts[0]}, {starts[1]}, ..., {starts[-1]} ({len(starts)} starts)"


def _describe_missing(chunks: list[ChunkRecord], missing: set[int]) -> str:
    parts = []
    for record in chunks:
        lost = missing.intersection(record.starts)
        if not lost:
            continue
        span = _starts_text(record.starts)
        what = record.error or f"abandoned while {record.state}"
        where = f" (last on {record.worker})" if record.worker else ""
        parts.append(
            f"chunk {record.chunk} ({span}) gave up after {record.attempts} attempt(s){where}: "
            f"{what}"
        )
    return "; ".join(parts) or f"{len(missing)} start(s) have no result"


def _lost_starts(chunks: list[ChunkRecord], missing: set[int]) -> list[int]:
    """The missing starts of chunks that did not fail: their records were written, then
    lost (with a Redis master that died before its replica had them)."""
    failed = {i for r in chunks if r.state == c.CHUNK_FAILED for i in r.starts}
    return sorted(missing - failed)


def _elapsed_since(started_at: str | None) -> float:
    if not started_at:
        return 0.0
    return (datetime.now(timezone.utc) - datetime.fromisoformat(started_at)).total_seconds()


def _write_result(store: SynthesisStore, synthesis_id: str, task: Any, results: list[dict[str, Any]]) -> bool:
    """Merge the recorded starts (all of them) into the result and write it, unless the
    synthesis is final by now; whether this call wrote it.

    ``summarize`` sorts by index, so the result does not depend on chunk order. Its
    ``elapsed_s`` is the synthesis' own compute, the sum over its starts (what one process
    would take, as ``motionsynth solve`` reports it); ``wall_s``, beside it, is the time from
    submission to this result, queueing included.
    """
    meta = store.meta(synthesis_id)
    if meta.is_final:  # another chunk, or the fan-in, merged it first
        return False
    compute = sum(float(r.get("elapsed_s") or 0.0) for r in results)
    result = summarize(task, results, compute, _appraised(store, synthesis_id, task))
    result["wall_s"] = _elapsed_since(meta.created_at)
    return store.finish(synthesis_id, result)


def finalize(synthesis_id: str) -> dict[str, Any]:
    """Fan-in: merge every start into the result, or mark the synthesis failed with a reason.

    It runs once all chunks finished or spent their retries (``allow_failure=True``). A
    start missing at this point means its chunk failed for good.
    """
    job = _current_job()
    store = SynthesisStore(job.connection)
    meta = store.meta(synthesis_id)
    if meta.is_final:
        return {"status": meta.status}
    try:
        results = store.start_results(synthesis_id)
        missing = set(range(meta.total)) - {int(r["index"]) for r in results}
        if missing:
            chunks = store.chunks(synthesis_id)
            lost = _lost_starts(chunks, missing)
            if lost and store.count_rerun(synthesis_id) <= c.LOST_START_RERUNS:
                chunk_queue = job.origin.removesuffix(c.FANIN_QUEUE_SUFFIX)
                new_chunk = scheduler.rerun(job.connection, synthesis_id, lost, chunk_queue)
                log.warning("synthesis %s: %d start(s) without records run again as chunk %s",
                            synthesis_id, len(lost), new_chunk)
                return {"status": c.STATUS_RUNNING, "rerun": len(lost)}
            store.fail(synthesis_id, _describe_missing(chunks, missing))
            return {"status": c.STATUS_FAILED, "missing": len(missing)}
        request, shared, _ = store.chunk_inputs(synthesis_id)
        _write_result(store, synthesis_id, _prepared_task(request, shared), results)
        if meta.settled_at:
            stats.observe(job.connection, stats.FANIN, "all", _elapsed_since(meta.settled_at))
    except DETERMINISTIC_ERRORS as exc:
        # It would fail again on retry: say so now, then let rq record it.
        store.fail(synthesis_id, f"fan-in failed: {reasons.describe(exc)}")
        raise
    return {"status": store.status(synthesis_id)}
