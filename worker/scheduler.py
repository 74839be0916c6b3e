"""Fair feeding of chunk jobs: an equal share of the workers per owner first, then per synthesis.

rq's queue is first in, first out: enqueueing every chunk of a synthesis at once put a
small synthesis behind all of a big one's chunks, and its fan-in behind everything. Here the
chunk queue holds only a few jobs (the *window*, ``QUEUE_WINDOW``: one). Whenever a worker
starts a chunk it tops the queue up with the chunk of the least loaded owner's least loaded synthesis,
a synthesis' load being its chunks in flight (fed and not yet settled). A new synthesis thus
waits behind at most a window of others' chunks, then gets an equal share of the workers,
per owner first (with API keys, per key), then per synthesis. The fan-in of a synthesis is
enqueued on its own queue, which workers take first, by whoever settles its last chunk.

Keys (besides the synthesis' hash fields ``fed``, ``n_chunks`` and ``owner``):

``motionsynth:sched:owners``          list: owners with chunks left to feed (ties go in order)
``motionsynth:sched:owner:<owner>``   list: that owner's syntheses with chunks left
``motionsynth:sched:active``          set: syntheses not yet final, for :func:`recover`
``motionsynth:sched:unclaimed``       hash: job id -> when :func:`recover` first saw it unclaimed
``motionsynth:sched:hungry``          sorted set: idle worker -> when it went idle

A worker that waits for a job with both queues empty is noted *hungry* (:func:`note_idle`).
A running chunk of any synthesis that still has two starts or more to run then gives the
second half of them back as a new chunk (:func:`split`), which the hungry worker takes. So
the last chunks of a run end together instead of one worker finishing a whole chunk while
the others wait, and a long start (a closed chain's can take a second) holds up at most
itself.

A pick advances ``fed`` in the same script that chooses the chunk, so no chunk is handed out
twice. A crash between a pick and its enqueue leaves a fed chunk without a job, and a crash
between a chunk's end and its settling leaves a chunk unsettled: :func:`recover`, run on
every worker's maintenance pass, finds and repairs both, so nothing accepted is lost. A
fed chunk without a job is enqueued only once a pass has seen it so for
:data:`worker.constants.UNCLAIMED_GRACE` seconds: a live feed is between its pick and its
enqueue for milliseconds, and a pass in that moment enqueued the chunk a second time, which
two workers then ran side by side.

A third gap is rq's own: a worker on two queues (fan-in and chunks) dequeues by ``LPOP``,
and a job is in no list from then until its horse registers it as started. Redis lost in
between leaves the job queued by its status, yet in no queue and run by no worker. Such an
*unclaimed* job is pushed back onto its queue once :func:`recover` has seen it unclaimed for
:data:`worker.constants.UNCLAIMED_GRACE` seconds (a live dequeue registers in milliseconds;
a repeat would cost only time, since chunks and fan-ins are idempotent).

Redis restarted from an append-only file written ``everysec`` may also come back without its
last second of writes, and three more states follow, each repaired after the same grace:

- a job *started* by its status, in no started registry and run by no worker (the registry
  entry lost, the horse's status written after the restart): it is put in its queue's
  started registry as already expired, so that rq's own cleanup treats it as abandoned and
  retries it as it would any crashed job (counting the attempt);
- a fan-in *finished* while its synthesis is not final (the final write lost): it is
  enqueued again;
- a job hash without its ``data`` field, which rq's ``Job.fetch_many`` refuses with
  ``NoSuchJobError``: it counts as missing (:func:`_fetch_jobs`), so that one such hash
  neither stops the pass nor hides the other jobs from it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from typing import Any

from redis import Redis
from redis.client import Pipeline
from rq import Queue, Retry
from rq.exceptions import NoSuchJobError
from rq.job import Job, JobStatus
from rq.serializers import JSONSerializer
from rq.worker import Worker

from worker import constants as c
from worker.storage import ChunkRecord, Command, SynthesisMeta, SynthesisStore, owner_tag, utc_now
from worker.trust import TrustedJob

log = logging.getLogger(__name__)

OWNERS_KEY = f"{c.KEY_PREFIX}:sched:owners"
ACTIVE_KEY = f"{c.KEY_PREFIX}:sched:active"
UNCLAIMED_KEY = f"{c.KEY_PREFIX}:sched:unclaimed"
HUNGRY_KEY = f"{c.KEY_PREFIX}:sched:hungry"
HUNGRY_CHANNEL = f"{c.KEY_PREFIX}:sched:hungry"
"""Where a worker noted hungry says so, its name the message: a running chunk that listens
splits at its next start instead of at its next ask (:class:`worker.jobs.SplitProbe`)."""


def owner_ring_key(owner: str | None) -> str:
    """The ring of one owner's syntheses that have chunks left to feed."""
    return _ring_key_of_tag(owner_tag(owner))


def fanin_queue_name(queue_name: str) -> str:
    """Name of the fan-in queue that goes with a chunk queue."""
    return queue_name + c.FANIN_QUEUE_SUFFIX


def make_queue(connection: Redis, name: str) -> Queue:
    """Return an rq queue, always with the JSON serializer (nothing is pickled) and jobs
    that call no callback or webhook but ours (:class:`worker.trust.TrustedJob`)."""
    return Queue(name, connection=connection, serializer=JSONSerializer, job_class=TrustedJob)


def chunk_job_id(synthesis_id: str, chunk: int) -> str:
    """rq job id of a chunk: derived from the synthesis, so nothing else needs storing."""
    return f"{synthesis_id}-chunk-{chunk}"


def finalize_job_id(synthesis_id: str) -> str:
    """rq job id of the fan-in job."""
    return f"{synthesis_id}-finalize"


# Enter a synthesis in its owner's ring and the owner in the ring of owners (once each).
# KEYS: owners ring, owner ring, active set. ARGV: owner tag, synthesis id.
_ENLIST_LUA = """
if not redis.call('LPOS', KEYS[2], ARGV[2]) then redis.call('RPUSH', KEYS[2], ARGV[2]) end
if not redis.call('LPOS', KEYS[1], ARGV[1]) then redis.call('RPUSH', KEYS[1], ARGV[1]) end
redis.call('SADD', KEYS[3], ARGV[2])
return 1
"""

# Pick up to (window - queue length) chunks, advancing each picked synthesis' `fed`.
# A synthesis' load is its chunks in flight (fed, not settled), an owner's the sum over its
# syntheses: the least loaded owner is served first, then its least loaded synthesis. Ties
# go to the synthesis with the shorter chunks so far (busy_s / settled; a new one has none):
# its running chunk frees a worker soonest, and without the queued chunk it would then have
# none, while the other keeps its worker for a long chunk. Then to the one fed least so far,
# then round-robin (the pick moves to the end of its ring). Syntheses that are final,
# expired or fully fed leave their ring, owners with an empty ring leave theirs.
# Of a ring longer than twice ARGV[2] (the scan), only that many at each end are weighed:
# the head waited longest, and the tail holds the syntheses picked last, whose chunks are in
# flight (what loads the owner). A scan of the whole ring made each pick cost in proportion
# to the backlog: 2000 queued syntheses held Redis up to 19 ms a pick, and the API's
# submissions behind it took a p99 of 0.3-1.1 s (python bench/service_bench.py --only latency).
# Every key comes in KEYS (none is built here, see pick_commands): the caller read the rings
# just before, and an owner or synthesis enlisted since, whose keys it could not pass, is
# left for the next pick.
# KEYS: owners ring, rq chunk queue list, each owner's ring, then per synthesis its meta,
# chunks hash and settled set. ARGV: window, scan, owner count, owner tags..., synthesis ids...
# Returns a flat list: synthesis id, chunk, chunk record JSON, job timeout, retries, ttl, ...
_PICK_LUA = """
local want = tonumber(ARGV[1]) - redis.call('LLEN', KEYS[2])
local scan = tonumber(ARGV[2])
local n_owners = tonumber(ARGV[3])
local rings, syntheses = {}, {}
for i = 1, n_owners do rings[ARGV[3 + i]] = KEYS[2 + i] end
for j = 4 + n_owners, #ARGV do
  local k = 2 + n_owners + 3 * (j - 4 - n_owners)
  syntheses[ARGV[j]] = {KEYS[k + 1], KEYS[k + 2], KEYS[k + 3]}
end
local function ends(ring)
  if ring == nil then return {} end
  if redis.call('LLEN', ring) <= 2 * scan then return redis.call('LRANGE', ring, 0, -1) end
  local both = redis.call('LRANGE', ring, 0, scan - 1)
  for _, sid in ipairs(redis.call('LRANGE', ring, -scan, -1)) do table.insert(both, sid) end
  return both
end
local out = {}
while want > 0 do
  local best_owner, best_sid, best_load = nil, nil, nil
  for _, owner in ipairs(redis.call('LRANGE', KEYS[1], 0, -1)) do
    local ring = rings[owner]
    local owner_load, pick, pick_load, pick_chunk_s, pick_fed, unseen = 0, nil, nil, nil, nil, ring == nil
    for _, sid in ipairs(ends(ring)) do
      local keys = syntheses[sid]
      if keys == nil then
        unseen = true
      else
        local h = redis.call('HMGET', keys[1], 'status', 'fed', 'n_chunks', 'busy_s')
        local fed, total = tonumber(h[2] or '0'), tonumber(h[3] or '0')
        if (h[1] == 'queued' or h[1] == 'running') and fed < total then
          local settled = redis.call('SCARD', keys[3])
          local load = fed - settled
          local chunk_s = tonumber(h[4] or '0') / math.max(settled, 1)
          owner_load = owner_load + load
          if pick == nil or load < pick_load or (load == pick_load and (chunk_s < pick_chunk_s
              or (chunk_s == pick_chunk_s and fed < pick_fed))) then
            pick, pick_load, pick_chunk_s, pick_fed = sid, load, chunk_s, fed
          end
        else
          redis.call('LREM', ring, 0, sid)
        end
      end
    end
    if pick == nil then
      if not unseen then redis.call('LREM', KEYS[1], 0, owner) end
    elseif best_load == nil or owner_load < best_load then
      best_owner, best_sid, best_load = owner, pick, owner_load
    end
  end
  if best_owner == nil then break end
  local ring, keys = rings[best_owner], syntheses[best_sid]
  redis.call('LREM', KEYS[1], 0, best_owner)
  redis.call('RPUSH', KEYS[1], best_owner)
  redis.call('LREM', ring, 0, best_sid)
  local h = redis.call('HMGET', keys[1], 'fed', 'n_chunks', 'job_timeout', 'chunk_retries', 'ttl')
  local fed = tonumber(h[1] or '0')
  redis.call('HSET', keys[1], 'fed', fed + 1)
  if fed + 1 < tonumber(h[2] or '0') then redis.call('RPUSH', ring, best_sid) end
  local record = redis.call('HGET', keys[2], tostring(fed)) or ''
  for _, v in ipairs({best_sid, tostring(fed), record, h[3] or '', h[4] or '0', h[5] or ''}) do
    table.insert(out, v)
  end
  want = want - 1
end
return out
"""

# Make the starts of ARGV[1] (a chunk record JSON with "chunk": -1) a new chunk of the
# synthesis, fed after those before it. KEYS: meta, chunks hash, owners ring, owner ring.
# ARGV: record, owner tag, synthesis id. Returns the new chunk's number, or -1 when the
# synthesis is gone or final (its starts would never run).
_SPLIT_LUA = """
local status = redis.call('HGET', KEYS[1], 'status')
if status ~= 'queued' and status ~= 'running' then return -1 end
local new_chunk = redis.call('HINCRBY', KEYS[1], 'n_chunks', 1) - 1
local record = string.gsub(ARGV[1], '"chunk": %-1,', '"chunk": ' .. new_chunk .. ',', 1)
redis.call('HSET', KEYS[2], tostring(new_chunk), record)
if not redis.call('LPOS', KEYS[4], ARGV[3]) then redis.call('RPUSH', KEYS[4], ARGV[3]) end
if not redis.call('LPOS', KEYS[3], ARGV[2]) then redis.call('RPUSH', KEYS[3], ARGV[2]) end
return new_chunk
"""

# Settle a chunk once (a set of settled chunk numbers). KEYS: meta, settled set.
# ARGV: chunk, now, seconds the chunk ran (added to the synthesis' busy_s, which the pick's
# tie-break uses). Returns {newly settled (0/1), settled count, n_chunks, status}.
_SETTLE_LUA = """
local status = redis.call('HGET', KEYS[1], 'status')
if not status then return nil end
local added = redis.call('SADD', KEYS[2], ARGV[1])
if added == 1 then redis.call('HINCRBYFLOAT', KEYS[1], 'busy_s', ARGV[3]) end
local settled = redis.call('SCARD', KEYS[2])
local total = tonumber(redis.call('HGET', KEYS[1], 'n_chunks'))
redis.call('EXPIRE', KEYS[2], tonumber(redis.call('HGET', KEYS[1], 'ttl') or '604800'))
if added == 1 and settled >= total then redis.call('HSET', KEYS[1], 'settled_at', ARGV[2]) end
return {added, settled, total, status}
"""

# Note a worker idle if both of its queues are empty. KEYS: hungry set, chunk queue list,
# fan-in queue list. ARGV: worker, now, seconds the note is kept. Returns 1 if noted.
_IDLE_LUA = """
if redis.call('LLEN', KEYS[2]) > 0 or redis.call('LLEN', KEYS[3]) > 0 then return 0 end
redis.call('ZADD', KEYS[1], ARGV[2], ARGV[1])
redis.call('EXPIRE', KEYS[1], ARGV[3])
redis.call('PUBLISH', ARGV[4], ARGV[1])
return 1
"""

# Serve the longest-idle hungry worker but the asking one, forgetting notes older than
# ARGV[3] seconds; none while the chunk queue holds a job (a hungry worker is about to take
# it). KEYS: hungry set, chunk queue list. ARGV: asking worker, now, keep. Returns the
# worker's name, or false.
_SERVE_LUA = """
if redis.call('LLEN', KEYS[2]) > 0 then return false end
redis.call('ZREMRANGEBYSCORE', KEYS[1], '-inf', tonumber(ARGV[2]) - tonumber(ARGV[3]))
redis.call('ZREM', KEYS[1], ARGV[1])
local first = redis.call('ZPOPMIN', KEYS[1])
return first[1] or false
"""


def enlist_commands(owner: str | None, synthesis_id: str) -> list[Command]:
    """Commands entering a new synthesis in the round-robin (sent with its creation)."""
    keys = (OWNERS_KEY, owner_ring_key(owner), ACTIVE_KEY)
    return [("eval", (_ENLIST_LUA, len(keys), *keys, owner_tag(owner), synthesis_id), {})]


def pick_commands(
    connection: Redis,
    queue_name: str,
    window: int,
    adding: Sequence[tuple[str | None, str]] = (),
) -> list[Command]:
    """Commands picking the chunks that top the chunk queue up to ``window`` jobs.

    The rings are read first (two round trips, outside any transaction), so that the
    script gets every key it may touch; ``adding`` are ``(owner, synthesis id)`` pairs that
    the same transaction enters before the pick (a submission's own).
    """
    owners = [_text(o) for o in connection.lrange(OWNERS_KEY, 0, -1)]
    owners += [owner_tag(owner) for owner, _ in adding]
    owners = list(dict.fromkeys(owners))
    scan = c.PICK_SCAN
    with connection.pipeline(transaction=False) as reads:
        for owner in owners:  # the ends the script weighs (or more: a ring may shrink)
            reads.lrange(_ring_key_of_tag(owner), 0, scan - 1)
            reads.lrange(_ring_key_of_tag(owner), -scan, -1)
        ends = reads.execute()
    rings = [head + tail for head, tail in zip(ends[::2], ends[1::2])]
    sids = [_text(sid) for ring in rings for sid in ring] + [sid for _, sid in adding]
    sids = list(dict.fromkeys(sids))
    keys = [OWNERS_KEY, Queue.redis_queue_namespace_prefix + queue_name]
    keys += [_ring_key_of_tag(owner) for owner in owners]
    for sid in sids:
        keys += [SynthesisStore.key(sid, part) for part in (None, "chunks", "settled")]
    args = (window, scan, len(owners), *owners, *sids)
    return [("eval", (_PICK_LUA, len(keys), *keys, *args), {})]


def _text(value: bytes | str) -> str:
    return value.decode() if isinstance(value, bytes) else value


def _ring_key_of_tag(tag: str) -> str:
    return f"{c.KEY_PREFIX}:sched:owner:{tag}"


def enqueue_picks(connection: Redis, queue_name: str, picked: Sequence[Any]) -> list[str]:
    """Enqueue the chunk jobs a pick returned (the flat list of :data:`_PICK_LUA`)."""
    if not picked:
        return []
    fields = [v.decode() if isinstance(v, bytes) else str(v) for v in picked]
    data = []
    for i in range(0, len(fields), 6):
        sid, chunk, record, timeout, retries, ttl = fields[i : i + 6]
        k = int(chunk)
        starts = ChunkRecord.from_json(record).starts if record else []
        ttl_s = int(ttl) if ttl else c.DEFAULT_RESULT_TTL
        data.append(
            Queue.prepare_data(
                c.RUN_CHUNK,
                args=(sid, k, starts),
                job_id=chunk_job_id(sid, k),
                description=f"synthesis {sid} chunk {k} ({len(starts)} starts)",
                timeout=int(timeout) if timeout else c.DEFAULT_JOB_TIMEOUT,
                result_ttl=ttl_s,
                failure_ttl=ttl_s,
                retry=Retry(max=int(retries)) if int(retries or 0) > 0 else None,
            )
        )
    jobs = make_queue(connection, queue_name).enqueue_many(data)
    return [job.id for job in jobs]


def feed(connection: Redis, queue_name: str, window: int = c.QUEUE_WINDOW) -> list[str]:
    """Top the chunk queue up to ``window`` jobs, fairly; return the enqueued job ids."""
    (picked,) = _run(connection, pick_commands(connection, queue_name, window))
    return enqueue_picks(connection, queue_name, picked)


def _run(connection: Redis, commands: Sequence[Command]) -> list[Any]:
    return [getattr(connection, name)(*args, **kwargs) for name, args, kwargs in commands]


def enqueue_finalize(connection: Redis, synthesis_id: str, queue_name: str, ttl: int, timeout: int) -> None:
    """Put a synthesis' fan-in on the fan-in queue (idempotent: the job id is fixed).

    It has retries like a chunk: a fan-in whose worker died is retried by rq's heartbeat
    cleanup, as a chunk is, instead of failing with the synthesis left running.
    """
    make_queue(connection, fanin_queue_name(queue_name)).enqueue_call(
        c.FINALIZE,
        args=(synthesis_id,),
        job_id=finalize_job_id(synthesis_id),
        description=f"synthesis {synthesis_id} fan-in",
        timeout=timeout,
        result_ttl=ttl,
        failure_ttl=ttl,
        retry=Retry(max=c.DEFAULT_CHUNK_RETRIES),
    )


def _split_command(meta: SynthesisMeta, synthesis_id: str, starts: Sequence[int]) -> Command:
    store_keys = (
        SynthesisStore.key(synthesis_id),
        SynthesisStore.key(synthesis_id, "chunks"),
        OWNERS_KEY,
        owner_ring_key(meta.owner),
    )
    record = ChunkRecord(chunk=-1, starts=list(starts)).to_json()
    args = (_SPLIT_LUA, len(store_keys), *store_keys, record, owner_tag(meta.owner), synthesis_id)
    return ("eval", args, {})


def split(connection: Redis, synthesis_id: str, chunk: int, keep: Sequence[int],
          give: Sequence[int], queue_name: str) -> int | None:
    """Give starts of a running chunk to a new chunk, fed at once; return its number.

    Parameters
    ----------
    chunk : int
        The running chunk; its record keeps only ``keep`` (what its job still runs or ran).
    keep, give : sequence of int
        The chunk's starts that stay, and those that become the new chunk.

    Returns
    -------
    int or None
        None when the synthesis is gone or final: nothing was split.
    """
    store = SynthesisStore(connection)
    meta = store.meta(synthesis_id)
    (new_chunk,) = _run(connection, [_split_command(meta, synthesis_id, give)])
    if int(new_chunk) < 0:
        return None
    # Only now: a retry of this chunk runs what its record holds, and a crash in between
    # must leave the given starts in two chunks (run twice), never in none.
    store.update_chunk(synthesis_id, chunk, starts=list(keep))
    feed(connection, queue_name)
    return int(new_chunk)


def rerun(connection: Redis, synthesis_id: str, starts: Sequence[int], queue_name: str) -> int | None:
    """Make ``starts`` a new chunk of the synthesis, fed at once; its number (None when the
    synthesis is gone or final). Settling it enqueues the fan-in again."""
    meta = SynthesisStore(connection).meta(synthesis_id)
    (new_chunk,) = _run(connection, [_split_command(meta, synthesis_id, starts)])
    if int(new_chunk) < 0:
        return None
    feed(connection, queue_name)
    return int(new_chunk)


def settle(
    connection: Redis,
    synthesis_id: str,
    chunk: int,
    queue_name: str,
    give_back: Sequence[int] = (),
    seconds: float = 0.0,
) -> int | None:
    """Mark a chunk as done with (finished, stopped, failed for good), once.

    Parameters
    ----------
    give_back : sequence of int
        Starts of the chunk that did not run (a worker stopping gracefully): they become a
        new chunk of the same synthesis, fed again, in the same transaction.
    seconds : float
        How long the chunk ran (the scheduler favours syntheses with short chunks on ties).

    Returns
    -------
    int or None
        The new chunk's number when starts were given back.

    The call that settles the last chunk enqueues the fan-in.
    """
    store = SynthesisStore(connection)
    meta = store.meta(synthesis_id)
    keys = (store.key(synthesis_id), store.key(synthesis_id, "settled"))
    with connection.pipeline(transaction=True) as pipe:
        if give_back:
            _run(pipe, [_split_command(meta, synthesis_id, give_back)])
        pipe.eval(_SETTLE_LUA, len(keys), *keys, chunk, utc_now(), repr(float(seconds)))
        *split_answer, answer = pipe.execute()
    new_chunk = int(split_answer[0]) if split_answer else -1
    if answer is None:
        return None
    added, settled, total, status = answer
    status = status.decode() if isinstance(status, bytes) else status
    if int(added) and int(settled) >= int(total) and status not in c.TERMINAL_STATUSES:
        enqueue_finalize(connection, synthesis_id, queue_name, meta.ttl, meta.job_timeout)
    if new_chunk >= 0:
        feed(connection, queue_name)
        return new_chunk
    return None


def note_idle(connection: Redis, worker: str, queue_name: str) -> bool:
    """Note ``worker`` hungry if both its queues are empty (it is about to wait for work),
    and publish its name on :data:`HUNGRY_CHANNEL`; running chunks then split for it
    (:func:`serve_hungry`). Returns whether it was noted."""
    keys = (HUNGRY_KEY, Queue.redis_queue_namespace_prefix + queue_name,
            Queue.redis_queue_namespace_prefix + fanin_queue_name(queue_name))
    ttl = int(c.HUNGRY_KEEP) + 1
    return bool(connection.eval(_IDLE_LUA, len(keys), *keys, worker, repr(time.time()), ttl, HUNGRY_CHANNEL))


def count_idle(pipe: Pipeline) -> None:
    """Queue on ``pipe`` the count of workers noted hungry within
    :data:`worker.constants.HUNGRY_KEEP` seconds (a worker that died idle counts until then)."""
    _, key, low, high = idle_count_command()
    pipe.zcount(key, low, high)


def idle_count_command() -> tuple[str, ...]:
    """The command of :func:`count_idle`, for a connection of one's own (its reply is an
    integer)."""
    return ("ZCOUNT", HUNGRY_KEY, repr(time.time() - c.HUNGRY_KEEP), "+inf")


def no_longer_idle(connection: Redis, worker: str) -> None:
    """Forget that ``worker`` was hungry: it has a job."""
    connection.zrem(HUNGRY_KEY, worker)


def serve_hungry(connection: Redis, worker: str, queue_name: str) -> str | None:
    """Take the longest-idle hungry worker other than ``worker`` (noted within
    :data:`worker.constants.HUNGRY_KEEP` seconds); its name, or None if none is hungry or
    the chunk queue holds a job for it."""
    keys = (HUNGRY_KEY, Queue.redis_queue_namespace_prefix + queue_name)
    answer = connection.eval(_SERVE_LUA, len(keys), *keys, worker, repr(time.time()), c.HUNGRY_KEEP)
    return answer.decode() if isinstance(answer, bytes) else answer or None


def _fetch_jobs(connection: Redis, job_ids: Sequence[str]) -> list[Job | None]:
    """``Job.fetch_many``, with a hash that lost its ``data`` (see the module notes) as None."""
    try:
        return Job.fetch_many(job_ids, connection=connection, serializer=JSONSerializer)
    except NoSuchJobError:
        out: list[Job | None] = []
        for job_id in job_ids:
            try:
                out += Job.fetch_many([job_id], connection=connection, serializer=JSONSerializer)
            except NoSuchJobError:
                out.append(None)
        return out


def _run_by_its_worker(connection: Redis, job: Job) -> bool:
    """Whether the worker the job names is registered and says it runs this job."""
    if not job.worker_name:
        return False
    current = connection.hget(Worker.redis_worker_namespace_prefix + job.worker_name, "current_job")
    return current is not None and _text(current) == job.id


def _requeue_unclaimed(connection: Redis, jobs: Sequence[Job], grace: float) -> list[str]:
    """Push back the jobs unclaimed for ``grace`` seconds; return what was done.

    A job is unclaimed when its status says queued, yet neither its queue holds it nor rq's
    started registry (see the module notes); or when its status says started, yet no started
    registry holds it and its worker runs something else (or is gone). Seen so, it is noted
    in :data:`UNCLAIMED_KEY`; a later pass repairs it, the one pass whose ``HDEL`` removes the
    note (passes of several workers may overlap). A queued one goes back on its queue; a
    started one goes into the started registry as expired, so that rq's registry cleanup
    retries it (or fails it, its retries spent) through rq's own path for abandoned jobs.
    """
    started: dict[str, list[str]] = {}  # per queue: rq registers a job before its horse runs
    lost = []
    for job in jobs:
        status = job.get_status(refresh=False)
        if status not in (JobStatus.QUEUED, JobStatus.STARTED):
            continue
        queue = make_queue(connection, job.origin)
        if status == JobStatus.QUEUED and connection.lpos(queue.key, job.id) is not None:
            continue
        if job.origin not in started:
            started[job.origin] = queue.started_job_registry.get_job_ids(cleanup=False)
        if job.id in started[job.origin]:
            continue
        if status == JobStatus.STARTED and _run_by_its_worker(connection, job):
            continue
        lost.append(job)
    claimed = [job.id for job in jobs if job not in lost]
    if claimed:
        connection.hdel(UNCLAIMED_KEY, *claimed)
    repaired = []
    for job in lost:
        if not _missing_past_grace(connection, job.id, grace):
            continue
        queue = make_queue(connection, job.origin)
        if job.get_status(refresh=False) == JobStatus.QUEUED:
            queue.push_job_id(job.id)
            repaired.append(f"requeued unclaimed {job.id}")
        else:
            # An execution id of our own: rq's cleanup reads only the job id before the colon.
            connection.zadd(queue.started_job_registry.key, {f"{job.id}:recovered": 1})
            repaired.append(f"abandoned {job.id}")
    return repaired


def _missing_past_grace(connection: Redis, job_id: str, grace: float) -> bool:
    """Note a job missing from where it should be; True for the one pass that finds it
    missing ``grace`` seconds after it was first noted (its ``HDEL`` removes the note)."""
    now = time.time()
    if connection.hsetnx(UNCLAIMED_KEY, job_id, repr(now)):
        connection.expire(UNCLAIMED_KEY, c.DEFAULT_RESULT_TTL)  # notes of jobs gone
    first_seen = float(connection.hget(UNCLAIMED_KEY, job_id) or now)
    return now - first_seen >= grace and bool(connection.hdel(UNCLAIMED_KEY, job_id))


def recover(
    connection: Redis, queue_name: str, unclaimed_grace: float = c.UNCLAIMED_GRACE
) -> list[str]:
    """Repair what a crash between two steps left behind; return what was done.

    For every synthesis not yet final: a fed chunk without a job is enqueued again, a chunk
    whose job finished or failed for good but was not settled is settled, a synthesis whose
    chunks are all settled but that has no fan-in job gets one, and a chunk or fan-in job
    left unclaimed for ``unclaimed_grace`` seconds goes back on its queue. Final syntheses
    leave the active set. Cheap: only fed, unsettled chunks are looked at.
    """
    store = SynthesisStore(connection)
    done: list[str] = []
    waiting: list[Job] = []  # jobs that should be in a queue or running
    active = [_text(raw) for raw in connection.smembers(ACTIVE_KEY)]
    for sid, meta, settled in store.metas_and_settled(active):
        if meta is None or meta.is_final:
            connection.srem(ACTIVE_KEY, sid)
            continue
        if len(settled) >= meta.n_chunks:
            (fan_in,) = _fetch_jobs(connection, [finalize_job_id(sid)])
            if fan_in is None:
                enqueue_finalize(connection, sid, queue_name, meta.ttl, meta.job_timeout)
                done.append(f"fan-in of {sid}")
            elif fan_in.get_status(refresh=False) == JobStatus.FAILED:
                # Its retries spent on crashes (deterministic errors fail the synthesis
                # themselves): say so rather than leave the synthesis running.
                store.fail(sid, "the fan-in's workers died on every attempt; submit it again")
                done.append(f"failed {sid}: fan-in lost")
            elif fan_in.get_status(refresh=False) == JobStatus.FINISHED:
                # Finished, the synthesis not final: its final write was lost (module notes).
                # The grace leaves a fan-in that finished since ``meta`` was read to a later
                # pass, which then finds the synthesis final.
                if _missing_past_grace(connection, finalize_job_id(sid), unclaimed_grace):
                    enqueue_finalize(connection, sid, queue_name, meta.ttl, meta.job_timeout)
                    done.append(f"fan-in of {sid} again")
            else:
                waiting.append(fan_in)
            continue
        open_chunks = [k for k in range(meta.fed) if k not in settled]
        if not open_chunks:
            continue
        records = {r.chunk: r for r in store.chunks(sid)}
        jobs = _fetch_jobs(connection, [chunk_job_id(sid, k) for k in open_chunks])
        for k, job in zip(open_chunks, jobs, strict=True):
            record = records.get(k)
            state = record.state if record else c.CHUNK_QUEUED
            status = job.get_status(refresh=False) if job is not None else None
            if job is None and state not in (c.CHUNK_FINISHED, c.CHUNK_STOPPED):
                # A feed between its pick and its enqueue looks the same for milliseconds:
                # enqueued now, the chunk would be queued twice and run by two workers.
                if not _missing_past_grace(connection, chunk_job_id(sid, k), unclaimed_grace):
                    continue
                starts = record.starts if record else []
                picked = [sid, k, ChunkRecord(k, starts).to_json(), meta.job_timeout, meta.chunk_retries, meta.ttl]
                enqueue_picks(connection, queue_name, [str(v) for v in picked])
                done.append(f"requeued {chunk_job_id(sid, k)}")
            elif (job is None and state in (c.CHUNK_FINISHED, c.CHUNK_STOPPED)) or (
                status in (JobStatus.FINISHED, JobStatus.FAILED, JobStatus.CANCELED)
            ):
                settle(connection, sid, k, queue_name)
                done.append(f"settled {chunk_job_id(sid, k)}")
            elif job is not None:
                waiting.append(job)
    done += _requeue_unclaimed(connection, waiting, unclaimed_grace)
    if done:
        log.warning("scheduler recovery: %s", "; ".join(done))
    return done


def queue_depths(connection: Redis, queue_name: str) -> dict[str, int]:
    """Jobs waiting in the chunk queue and in the fan-in queue."""
    names = (queue_name, fanin_queue_name(queue_name))
    return {name: make_queue(connection, name).count for name in names}

