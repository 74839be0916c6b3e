"""Constants of the worker layer, one per line with what it is (rq's ``defaults.py`` style)."""

from __future__ import annotations

import math

KEY_PREFIX = "motionsynth"
"""Prefix of every Redis key this package writes (rq's own keys start with ``rq:``)."""

STATUS_QUEUED = "queued"
"""A synthesis whose chunks are enqueued and none has started yet."""

STATUS_RUNNING = "running"
"""A synthesis with at least one chunk started and no final state yet."""

STATUS_FINISHED = "finished"
"""A synthesis whose result was merged and written."""

STATUS_FAILED = "failed"
"""A synthesis that cannot finish: a chunk spent its retries, or the fan-in raised."""

STATUS_CANCELED = "canceled"
"""A synthesis canceled by a client; it stays canceled whatever its chunks do afterwards."""

STATUSES = (STATUS_QUEUED, STATUS_RUNNING, STATUS_FINISHED, STATUS_FAILED, STATUS_CANCELED)
"""Every status a synthesis can have, in lifecycle order."""

ACTIVE_STATUSES = frozenset({STATUS_QUEUED, STATUS_RUNNING})
"""Statuses that count against an owner's quota of active syntheses."""

TERMINAL_STATUSES = frozenset({STATUS_FINISHED, STATUS_FAILED, STATUS_CANCELED})
"""Statuses that never change again."""

CHUNK_QUEUED = "queued"
"""A chunk whose job waits in the queue."""

CHUNK_RUNNING = "running"
"""A chunk a worker is executing now."""

CHUNK_FINISHED = "finished"
"""A chunk whose starts are all recorded."""

CHUNK_FAILED = "failed"
"""A chunk whose last attempt raised; rq retries it while retries are left."""

CHUNK_STOPPED = "stopped"
"""A chunk that stopped early because its synthesis was canceled."""

DEFAULT_QUEUE_NAME = "motionsynth"
"""The rq queue name service and workers share unless settings say otherwise."""

DEFAULT_RESULT_TTL = 7 * 24 * 3600
"""Seconds that a synthesis (request, progress, result, traces) is kept after its last write."""

MIN_CHUNK_SIZE = 8
"""Starts per chunk job at least (a chain whose starts take tens of milliseconds or more)."""

MAX_CHUNK_SIZE = 64
"""Starts per chunk job at most: the starts a worker takes at once, which an idle worker can
split but not take back once they are done."""

CHUNK_SECONDS = 0.5
"""What one chunk should compute, at its chain's hint of a start's time: rq's fork and
bookkeeping of each chunk cost 30-40 ms (5-10 ms for a small chunk run in the worker's
thread, :meth:`worker.main.SynthesisWorker.execute_inline`), and at 8 starts a chunk of 3 ms starts
(``planar_rr``) that held two workers to 1.28x one on a 256-start job
(``python bench/service_bench.py --only speedup``); a 256-start planar_4r in 32 chunks took
1.33x its time in one process on one worker, in 4 chunks 1.17x. It is also about the
longest a new synthesis waits for a busy worker's chunk to end."""


def chunk_size_for(chain: str, total: int = 0, idle_workers: int = 0) -> int:
    """Starts per chunk of a ``chain``'s synthesis of ``total`` starts when the settings do
    not fix one: the power of two of starts that computes about :data:`CHUNK_SECONDS` at the
    chain's hint (:attr:`solver.chains.protocol.Chain.start_seconds`), within the bounds
    above, and no more than an even share of ``total`` among ``idle_workers`` (more than
    one): a 32-start planar_4r then opens on both idle workers of a 2-core machine at once,
    where one chunk would reach the second only by a split, a fork later."""
    from solver.chains import chain_or_group  # the worker's light modules load no chain until a job does

    fits = max(1.0, CHUNK_SECONDS / chain_or_group(chain).start_seconds)
    size = int(min(MAX_CHUNK_SIZE, max(MIN_CHUNK_SIZE, 2 ** math.floor(math.log2(fits)))))
    if idle_workers > 1 and total > 0:
        size = min(size, -(-total // idle_workers))
    return size

DEFAULT_JOB_TIMEOUT = 1800
"""Seconds a chunk or fan-in job may run before rq kills it."""

DEFAULT_CHUNK_RETRIES = 2
"""How many times rq re-runs a chunk that raised or was abandoned, before it counts as failed."""

DEFAULT_MAINTENANCE_INTERVAL = 10
"""Seconds between a worker's maintenance passes (rq's registry cleaning, which requeues the
jobs of a dead worker); rq's default of 600 s would leave an abandoned chunk for ten minutes."""

DEFAULT_JOB_MONITORING_INTERVAL = 5
"""Seconds between a worker's heartbeats while its horse runs a job (rq's default is 30 s)."""

HEARTBEAT_GRACE = 10
"""Seconds a started job's registry entry outlives its worker's last heartbeat (rq's is 60).
After that, a maintenance pass of any live worker takes the worker for dead and retries the
job; a live but starved worker that misses it only causes a repeat, and chunks are idempotent."""

UNCLAIMED_GRACE = 10.0
"""Seconds a job may be queued by its status yet in no queue and not started before a
maintenance pass pushes it back (a dequeue lost with Redis), and a fed chunk may be without
a job before a pass enqueues it (a feed cut off between pick and enqueue); see
:mod:`worker.scheduler`."""

RUN_CHUNK = "worker.jobs.run_chunk"
"""The chunk job's function, named as rq imports it: the scheduler enqueues it by this name
because :mod:`worker.jobs` imports the scheduler, which therefore cannot import it back."""

FINALIZE = "worker.jobs.finalize"
"""The fan-in job's function, named as rq imports it (see :data:`RUN_CHUNK`)."""

JOB_FUNCTIONS = frozenset({RUN_CHUNK, FINALIZE})
"""The only functions a worker runs; any other job in its queue is refused (rq itself would
import and run whatever a job names)."""

RECONNECT_MIN_DELAY = 0.5
"""Seconds a worker waits before its first attempt to start again after losing Redis."""

RECONNECT_MAX_DELAY = 10.0
"""The longest wait between a worker's attempts to start again (the backoff doubles)."""

HUNGRY_KEEP = 60.0
"""Seconds an idle worker's hungry note is kept (:func:`worker.scheduler.note_idle`); each
maintenance pass of a waiting worker renews it, and taking a job removes it. A note left by
a worker that died idle costs one needless split at most."""

SPLIT_POLL_INTERVAL = 0.05
"""Least seconds between a running chunk's asks whether a worker is hungry (one Redis
script each: asked before every compiled start of 2 ms, it would cost a few per cent), when
it could not subscribe to the hungry channel: a start's record counts the idle workers on
its way, and a count younger than this that is zero spares the ask
(:class:`worker.jobs.SplitProbe`). Subscribed, it asks on a message only."""

RECORD_BATCH_SECONDS = 0.05
"""Least seconds between a running chunk's sends of its records: the starts finished in
between go in one write (:class:`worker.recorder.Recorder`). A send and the read of its
replies cost 0.28 ms whatever it holds, a 2 ms planar_rr start's tenth, and each wakes
Redis, which then takes a computing worker's core. At 25 ms, the two workers of a 256-start
planar_4r spent 45-60 ms each recording their 128 starts; at 50 ms, 32-49 ms. The status
that the replies bring stays younger than :data:`CANCEL_POLL_INTERVAL`, so the cancel probe
still seldom asks for it itself; a split no longer waits on the idle count that each send
brings (the hungry channel tells at once, :class:`worker.jobs.SplitProbe`)."""

SPLIT_MIN_SECONDS = 0.03
"""Least compute, at the chunk's own pace so far, that a split hands an idle worker: its new
chunk costs that worker 5-10 ms of pickup and set-up before its first start in a thread
(30-40 ms with a forked horse, when this was 0.1 s). At 0.1 s, the two workers of a 256-start
planar_4r job ended 0.14 s apart (``python bench/service_bench.py --only speedup``)."""

CANCEL_POLL_INTERVAL = 0.1
"""Seconds between reads of the cancel flag from inside a running start (``should_stop``)."""

PUBSUB_POLL_INTERVAL = 1.0
"""Seconds a worker's command-channel thread waits per poll; rq's 60 s made a warm shutdown
of an idle worker hang for up to a minute with redis-py 8 (see ``SynthesisWorker.subscribe``)."""

FANIN_QUEUE_SUFFIX = "-fanin"
"""The fan-in queue is the chunk queue's name plus this; workers take it first, so that a
synthesis whose starts are all done gets its result whatever else is queued."""

QUEUE_WINDOW = 1
"""Chunk jobs kept in the chunk queue; the scheduler tops it up as workers take them, so a
new synthesis waits behind at most this many chunks of the others. One is enough to keep
every worker busy (each chunk that starts feeds the next) and decides the next chunk as
late as possible, when the share of each synthesis is known best."""

PICK_SCAN = 32
"""Syntheses a pick weighs at each end of an owner's ring (:mod:`worker.scheduler`): what
bounds a pick's cost whatever the backlog."""

DEFAULT_MAX_BATCH = 100
"""Most requests in one ``POST /v1/syntheses:batch``."""

IDEMPOTENCY_TTL = 24 * 3600
"""Seconds an ``Idempotency-Key`` is remembered."""

SUBMIT_ATTEMPTS = 50
"""Most rounds of a submission whose watched keys (an owner's active set, an idempotency
key) changed under it before it gives up with a 503: each round is a few milliseconds, and
only a flood of one key's submissions could contend that long."""

ROOM_MIN_DELAY = 0.05
"""Seconds a worker's write that a full Redis refused waits before it is sent again
(:mod:`worker.patient`); the wait doubles up to :data:`ROOM_MAX_DELAY`."""

ROOM_MAX_DELAY = 2.0
"""The longest wait between two attempts of a write refused for memory: room comes back
when results expire or are deleted, and a two-second lag then costs nothing."""

ROOM_LOG_INTERVAL = 30.0
"""Seconds between two warnings of a write that waits for room (the first is at once)."""

WORKER_RETRY_ATTEMPTS = 8
"""Times a worker's command is sent again after a lost connection, waiting
:data:`WORKER_RETRY_MIN_DELAY` doubling to :data:`WORKER_RETRY_MAX_DELAY` (about 20 s in
all): a Sentinel failover takes seconds, and a chunk whose write failed in it would be run
again whole. Past that the error is raised as before (rq retries the chunk, the worker
starts again)."""

WORKER_RETRY_MIN_DELAY = 0.1
"""Seconds before a worker's first retry of a command after a lost connection."""

WORKER_RETRY_MAX_DELAY = 4.0
"""The longest wait between two retries of a worker's command after a lost connection."""

TRACE_POINTS = 100
"""Most values of a start's convergence trace that are stored (the first, the last and
evenly spaced between; :func:`worker.storage.capped_trace`). A trace has a value per outer
iteration, up to ``max_iterations`` + 1 (1001), and is stored twice, in the start's record
and in the result: uncapped, 4096 starts of 1000 iterations would keep 160 MB of traces."""

LOST_START_RERUNS = 3
"""Times the fan-in of a synthesis sends starts that no chunk failed on, yet that have no
record, to run again (:func:`worker.jobs.finalize`) before it fails the synthesis: records
lost with a Redis master that died before its replica had them (a failover)."""
