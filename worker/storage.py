"""The Redis layout of a synthesis: the only module that knows keys, TTLs and JSON shapes.

One synthesis ``<id>`` owns these keys, every one refreshed to the synthesis' TTL on each
write so that a synthesis disappears as a whole once nobody touched it for that long:

``motionsynth:syn:{<id>}``            hash: status, timestamps, totals, error, ttl, owner, deadline
``motionsynth:syn:{<id>}:request``    string: the request body as JSON
``motionsynth:syn:{<id>}:starts``     hash: start index -> ``run_start`` dict as JSON
``motionsynth:syn:{<id>}:objectives`` sorted set: start index scored by its objective
``motionsynth:syn:{<id>}:chunks``     hash: chunk number -> chunk record as JSON
``motionsynth:syn:{<id>}:result``     string: the merged result as JSON, once finished
``motionsynth:syn:{<id>}:settled``    set: chunk numbers that reached a final state
``motionsynth:syn:{<id>}:shared``     string: what the starts compute once (seeds, dyad pool)
``motionsynth:syn:{<id>}:appraised``  hash: start index -> its appraisal as JSON, computed ahead
                                     of the merge; ``claim:<index>`` -> the worker computing it
                                     (deleted once the synthesis is final)

The braces are a Redis Cluster hash tag: all keys of one synthesis share a slot, so that a
script touching several of them (a status read, a settle) could run on a Cluster. Scripts
get every key they touch as ``KEYS``.

and, outside a synthesis, ``motionsynth:owner:<owner>:active`` (a set of the owner's
syntheses that may still be queued or running, for quotas; pruned whenever it is counted),
``motionsynth:index:<owner>`` (sorted set: the owner's syntheses
by creation time, for listing), ``motionsynth:idem:<owner>:<key>`` (an idempotency key's
synthesis) and ``motionsynth:status-counts`` (hash: syntheses per status, for the metrics).
The scheduler's rings (:mod:`worker.scheduler`) and the event channels (:mod:`worker.events`)
are described where they are used.

Reads and writes that the API also makes from ``redis.asyncio`` are written once, as lists
of commands (:data:`Command`) plus a function parsing their replies; :func:`run_sync` and
:func:`run_async` send such a list as one transaction, :func:`read_sync` and
:func:`read_async` a list of reads as a plain pipeline: a Redis at its ``maxmemory`` refuses
every command queued in ``MULTI``, reads too, and reads must go on when it is full (a read
that needs to be atomic is one read-only script, which a full Redis runs).

Per-start records make progress idempotent: a chunk that is retried after a crash rewrites
the same fields, so ``done`` never counts a start twice, and it can skip the starts that a
previous attempt already recorded. Status changes go through one Lua script, so that a
``canceled`` written by a client is never overwritten by a chunk or the fan-in.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from typing import Any

import orjson
from redis import Redis

from worker import constants as c
from worker import events
from worker.exceptions import AlreadyFinal, NoSuchSynthesis

_OPTIONS = orjson.OPT_NON_STR_KEYS | orjson.OPT_SERIALIZE_NUMPY  # what json.dumps took of ours


def dumps(value: Any) -> bytes:
    """A stored value as JSON: the requests, start records, shared states and results.

    orjson, not the standard library: right after its start, a planar_4r start's record
    (4.8 kB then, with its per-location rows) encoded in 0.03 ms against 0.20 ms, the fan-in
    read 256 of them in 2.5 ms against 12 ms, and their 390 kB result encoded in 1.7 ms
    against 15.5 ms (``python bench/records_bench.py``), each in the chunk's or the fan-in's
    own time. It
    writes a non-finite float as ``null``, where ``json.dumps`` wrote ``NaN`` (which is no
    JSON); nothing stored holds one (``motionsynth solve`` writes results with
    ``allow_nan=False``).
    """
    return orjson.dumps(value, option=_OPTIONS)


def loads(raw: bytes | str) -> Any:
    """A stored value read back (:func:`dumps`); a value written by ``json.dumps`` before
    it, with a ``NaN`` in it, is read by ``json.loads`` as it was."""
    try:
        return orjson.loads(raw)
    except orjson.JSONDecodeError:
        return json.loads(raw)


Command = tuple[str, tuple[Any, ...], dict[str, Any]]
"""One Redis command as ``(client method name, args, kwargs)``, for sync or async clients."""


def run_sync(connection: Redis, commands: Sequence[Command]) -> list[Any]:
    """Send commands as one MULTI/EXEC transaction on a sync client; return the replies."""
    with connection.pipeline(transaction=True) as pipe:
        for name, args, kwargs in commands:
            getattr(pipe, name)(*args, **kwargs)
        return list(pipe.execute())


async def run_async(connection: Any, commands: Sequence[Command]) -> list[Any]:
    """As :func:`run_sync`, on a ``redis.asyncio`` client."""
    async with connection.pipeline(transaction=True) as pipe:
        for name, args, kwargs in commands:
            getattr(pipe, name)(*args, **kwargs)
        return list(await pipe.execute())


def read_sync(connection: Redis, commands: Sequence[Command]) -> list[Any]:
    """Send reads in one round trip, not as a transaction (a full Redis answers them)."""
    with connection.pipeline(transaction=False) as pipe:
        for name, args, kwargs in commands:
            getattr(pipe, name)(*args, **kwargs)
        return list(pipe.execute())


async def read_async(connection: Any, commands: Sequence[Command]) -> list[Any]:
    """As :func:`read_sync`, on a ``redis.asyncio`` client."""
    async with connection.pipeline(transaction=False) as pipe:
        for name, args, kwargs in commands:
            getattr(pipe, name)(*args, **kwargs)
        return list(await pipe.execute())


def owner_tag(owner: str | None) -> str:
    """How an owner appears in keys: open mode (no API keys) has the one owner ``-``."""
    return owner or "-"

# Moves a synthesis to a new status only from one of the allowed ones, stamping a timestamp
# field and optionally an error and a payload key (the result) in the same atomic step.
# KEYS: meta, payload key, status counts. ARGV: new status, timestamp field ("" skips),
# timestamp, error ("" skips), payload ("" skips), ttl, allowed statuses...
# The payload key is always a real key: an empty one is no key a Redis ACL can allow
# (deploy/redis/users.acl grants motionsynth:* only), and every key the script may touch
# must be in KEYS anyway.
# Returns {changed (0/1), previous status} or nil when the synthesis does not exist.
_TRANSITION_LUA = """
local current = redis.call('HGET', KEYS[1], 'status')
if not current then return nil end
for i = 7, #ARGV do
  if current == ARGV[i] then
    redis.call('HSET', KEYS[1], 'status', ARGV[1])
    redis.call('HINCRBY', KEYS[3], current, -1)
    redis.call('HINCRBY', KEYS[3], ARGV[1], 1)
    if ARGV[2] ~= '' then redis.call('HSET', KEYS[1], ARGV[2], ARGV[3]) end
    if ARGV[4] ~= '' then redis.call('HSET', KEYS[1], 'error', ARGV[4]) end
    if ARGV[5] ~= '' then redis.call('SET', KEYS[2], ARGV[5], 'EX', tonumber(ARGV[6])) end
    return {1, current}
  end
end
return {0, current}
"""


# One finished start: its record and its objective's rank, every key's TTL renewed (the first
# records create the starts and objectives), and its progress event published with it.
# KEYS: starts, objectives, meta, then the synthesis' other keys. ARGV: start index, record
# (JSON), objective (the rank), ttl, event channel, event message.
# Returns the synthesis' status (false when it is gone): the running chunk's check whether
# to go on, in the same round trip.
_RECORD_LUA = """
redis.call('HSET', KEYS[1], ARGV[1], ARGV[2])
redis.call('ZADD', KEYS[2], ARGV[3], ARGV[1])
for i = 1, #KEYS do redis.call('EXPIRE', KEYS[i], ARGV[4]) end
redis.call('PUBLISH', ARGV[5], ARGV[6])
return redis.call('HGET', KEYS[3], 'status')
"""


# A status read in one atomic step: the hash (flat), the starts done, the best start's record
# (false before any start finished), the chunk records and the result (each false unless
# asked for). Only reads: a Redis at its maxmemory runs it.
# KEYS: meta, objectives, starts, chunks, result. ARGV: with chunks (0/1), with result (0/1).
_SNAPSHOT_LUA = """
local best = redis.call('ZRANGE', KEYS[2], 0, 0)
local record = false
if #best > 0 then record = redis.call('HGET', KEYS[3], best[1]) end
local chunks, result = false, false
if ARGV[1] == '1' then chunks = redis.call('HVALS', KEYS[4]) end
if ARGV[2] == '1' then result = redis.call('GET', KEYS[5]) end
return {redis.call('HGETALL', KEYS[1]), redis.call('ZCARD', KEYS[2]), record, chunks, result}
"""

# An index page: ``count`` entries at or below the cursor's score, plus every entry sharing
# that score (ids created in the same microsecond), which the caller filters by id.
# KEYS: index. ARGV: top score ("+inf" for the first page), count.
_PAGE_LUA = """
local extra = 0
if ARGV[1] ~= '+inf' then extra = redis.call('ZCOUNT', KEYS[1], ARGV[1], ARGV[1]) end
return redis.call('ZREVRANGEBYSCORE', KEYS[1], ARGV[1], '-inf', 'WITHSCORES', 'LIMIT', 0,
                  tonumber(ARGV[2]) + extra)
"""


def capped_trace(trace: Sequence[float | None], points: int = c.TRACE_POINTS) -> list[float | None]:
    """At most ``points`` values of a convergence trace: the first, the last (the start's
    objective) and evenly spaced ones between."""
    if len(trace) <= points:
        return list(trace)
    step = (len(trace) - 1) / (points - 1)
    return [trace[round(i * step)] for i in range(points)]


def utc_now() -> str:
    """Return the current time as an ISO 8601 string in UTC (the timestamps' format)."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def record_reply(reply: Any) -> str | None:
    """The synthesis' status that a start's record read (None: the synthesis is gone)."""
    return _text(reply)


def _text(value: bytes | str | None) -> str | None:
    if value is None:
        return None
    return value.decode() if isinstance(value, bytes) else value


@dataclass(frozen=True)
class SynthesisMeta:
    """The small, always-present part of a stored synthesis."""

    id: str
    status: str
    created_at: str
    started_at: str | None
    finished_at: str | None
    total: int
    n_chunks: int
    chunk_size: int
    error: str | None
    ttl: int
    owner: str | None = None
    chain: str = ""
    fed: int = 0
    job_timeout: int = c.DEFAULT_JOB_TIMEOUT
    chunk_retries: int = c.DEFAULT_CHUNK_RETRIES
    settled_at: str | None = None
    deadline: float | None = None
    """Unix time by which it must be final; past it, the next check fails it (time cap)."""
    cells: int = 0
    """Grid cells of its search (:func:`solver.synthesis.task.search_cells`), which its
    starts' memory grows with; 0 when not known."""

    @property
    def is_final(self) -> bool:
        """Whether the status can no longer change."""
        return self.status in c.TERMINAL_STATUSES


@dataclass(frozen=True)
class ChunkRecord:
    """Which starts a chunk holds, who ran it and how it went."""

    chunk: int
    starts: list[int]
    state: str = c.CHUNK_QUEUED
    attempts: int = 0
    workers: list[str] = field(default_factory=list)
    done: int = 0
    error: str | None = None
    started_at: str | None = None
    finished_at: str | None = None
    cpu_s: float | None = None
    phases: dict[str, float] = field(default_factory=dict)
    """Seconds of the latest attempt's parts (:func:`worker.jobs.run_chunk`): ``pickup``
    (the synthesis' creation to the worker's dequeue), ``fork`` (from there to the job
    function: rq's bookkeeping, the fork), ``claim`` (to the
    chunk record marked running), ``setup`` (the task prepared, to the first start),
    ``starts`` (their compute) and ``records`` (their writes, with the shared state)."""

    @property
    def worker(self) -> str | None:
        """The worker of the latest attempt, if any."""
        return self.workers[-1] if self.workers else None

    def to_json(self) -> str:
        """Serialise for the chunks hash, as ``json.dumps`` spaces it: a split's script
        renumbers the record it is given by its text (:mod:`worker.scheduler`)."""
        return json.dumps(self.__dict__)

    @classmethod
    def from_json(cls, text: bytes | str) -> ChunkRecord:
        """Inverse of :meth:`to_json`."""
        return cls(**loads(text))


@dataclass(frozen=True)
class Snapshot:
    """Everything a status read returns, taken in one round trip (plus one for the best)."""

    meta: SynthesisMeta
    done: int
    best: dict[str, Any] | None
    chunks: list[ChunkRecord]
    result: dict[str, Any] | None


class SynthesisStore:
    """Reads and writes syntheses in Redis.

    Parameters
    ----------
    connection : redis.Redis
        A client with ``decode_responses=False`` (the same one rq uses).
    """

    def __init__(self, connection: Redis) -> None:
        self.connection = connection
        self._transition = connection.register_script(_TRANSITION_LUA)
        self._record = connection.register_script(_RECORD_LUA)

    # -- keys ---------------------------------------------------------------------------

    @staticmethod
    def key(synthesis_id: str, part: str | None = None) -> str:
        """Key of a synthesis' hash, or of one of its parts (``"request"``, ``"starts"``...)."""
        base = f"{c.KEY_PREFIX}:syn:{{{synthesis_id}}}"
        return base if part is None else f"{base}:{part}"

    _key = key

    def _keys(self, synthesis_id: str) -> list[str]:
        return [self._key(synthesis_id)] + [
            self._key(synthesis_id, part)
            for part in ("request", "starts", "objectives", "chunks", "result", "settled", "shared",
                         "appraised")
        ]

    @staticmethod
    def active_key(owner: str) -> str:
        """Set of an owner's syntheses that may still be queued or running (quotas)."""
        return f"{c.KEY_PREFIX}:owner:{owner}:active"

    @staticmethod
    def index_key(owner: str | None) -> str:
        """Sorted set of an owner's syntheses, scored by creation time (µs since the epoch,
        exact in a double)."""
        return f"{c.KEY_PREFIX}:index:{owner_tag(owner)}"

    @staticmethod
    def idempotency_key(owner: str | None, key: str) -> str:
        """Where the synthesis created under an ``Idempotency-Key`` is remembered."""
        digest = hashlib.sha256(key.encode()).hexdigest()
        return f"{c.KEY_PREFIX}:idem:{owner_tag(owner)}:{digest}"

    STATUS_COUNTS_KEY = f"{c.KEY_PREFIX}:status-counts"
    """Hash: syntheses per status (every transition moves one count), for the metrics."""

    def _refresh_ttl(self, pipe: Any, synthesis_id: str, ttl: int) -> None:
        # EXPIRE on a key that does not exist yet is a no-op, so all keys can be touched.
        for key in self._keys(synthesis_id):
            pipe.expire(key, ttl)

    # -- creation and reads ---------------------------------------------------------------

    def ping(self) -> bool:
        """Return True when Redis answers (raises ``redis.RedisError`` otherwise)."""
        return bool(self.connection.ping())

    @classmethod
    def create_commands(
        cls,
        synthesis_id: str,
        request_body: dict[str, Any],
        chunks: Sequence[Sequence[int]],
        *,
        ttl: int,
        chunk_size: int,
        owner: str | None = None,
        job_timeout: int = c.DEFAULT_JOB_TIMEOUT,
        chunk_retries: int = c.DEFAULT_CHUNK_RETRIES,
        max_seconds: float | None = None,
        cells: int = 0,
    ) -> tuple[list[Command], SynthesisMeta]:
        """The commands that store a new synthesis in status ``queued``, and its metadata.

        The synthesis is also entered in its owner's index (listing), in its owner's active
        set (quotas; with an owner) and counted as queued. ``max_seconds`` is the most
        seconds it may take from now, stored as its ``deadline``.
        """
        total = sum(len(chunk) for chunk in chunks)
        created = datetime.now(timezone.utc)
        created_at = created.isoformat(timespec="milliseconds")
        chain = str(request_body.get("chain", ""))
        mapping: dict[str, str | int] = {
            "status": c.STATUS_QUEUED,
            "created_at": created_at,
            "total": total,
            "n_chunks": len(chunks),
            "chunk_size": chunk_size,
            "ttl": ttl,
            "owner": owner_tag(owner),
            "chain": chain,
            "fed": 0,
            "job_timeout": job_timeout,
            "chunk_retries": chunk_retries,
            "cells": cells,
        }
        deadline = time.time() + max_seconds if max_seconds is not None else None
        if deadline is not None:
            mapping["deadline"] = repr(deadline)
        records: dict[str, str] = {
            str(k): ChunkRecord(chunk=k, starts=list(starts)).to_json()
            for k, starts in enumerate(chunks)
        }
        commands: list[Command] = [
            ("hset", (cls.key(synthesis_id),), {"mapping": mapping}),
            ("set", (cls.key(synthesis_id, "request"), dumps(request_body)), {}),
        ]
        if records:
            commands.append(("hset", (cls.key(synthesis_id, "chunks"),), {"mapping": records}))
        commands += [
            ("expire", (key, ttl), {})
            for key in (cls.key(synthesis_id), *(cls.key(synthesis_id, p) for p in ("request", "chunks")))
        ]
        index = cls.index_key(owner)
        commands += [
            ("zadd", (index, {synthesis_id: int(created.timestamp() * 1_000_000)}), {}),
            ("expire", (index, ttl), {}),
            ("hincrby", (cls.STATUS_COUNTS_KEY, c.STATUS_QUEUED, 1), {}),
        ]
        if owner is not None:
            commands += [
                ("sadd", (cls.active_key(owner), synthesis_id), {}),
                ("expire", (cls.active_key(owner), ttl), {}),
            ]
        meta = SynthesisMeta(
            id=synthesis_id,
            status=c.STATUS_QUEUED,
            created_at=created_at,
            started_at=None,
            finished_at=None,
            total=total,
            n_chunks=len(chunks),
            chunk_size=chunk_size,
            error=None,
            ttl=ttl,
            owner=owner,
            chain=chain,
            job_timeout=job_timeout,
            chunk_retries=chunk_retries,
            deadline=deadline,
            cells=cells,
        )
        return commands, meta

    def create(
        self,
        synthesis_id: str,
        request_body: dict[str, Any],
        chunks: Sequence[Sequence[int]],
        **options: Any,
    ) -> SynthesisMeta:
        """Store a new synthesis (see :meth:`create_commands`) in one transaction."""
        commands, meta = self.create_commands(synthesis_id, request_body, chunks, **options)
        run_sync(self.connection, commands)
        return meta

    def count_active(self, owner: str, pipeline: Any = None) -> int:
        """Count the owner's syntheses that are queued or running.

        Members that reached a final status or expired are pruned on the way, so the set
        needs no bookkeeping at each status change. With ``pipeline`` (a transaction in its
        immediate, WATCH phase) the reads go through it.
        """
        conn = pipeline if pipeline is not None else self.connection
        key = self.active_key(owner)
        members = [_text(m) or "" for m in conn.smembers(key)]
        # One round trip for every member's status (a WATCHed set needs no watch on these:
        # a status only ever leaves the active ones). One HGET each cost a round trip per
        # active synthesis, inside every retry of a contended submission.
        with self.connection.pipeline(transaction=False) as reads:
            for m in members:
                reads.hget(self.key(m), "status")
            statuses = [_text(v) for v in reads.execute()]
        gone = [m for m, s in zip(members, statuses, strict=True) if s not in c.ACTIVE_STATUSES]
        if gone and pipeline is None:
            conn.srem(key, *gone)
        return len(members) - len(gone)

    @staticmethod
    def _meta_from_hash(synthesis_id: str, raw: Mapping[Any, Any]) -> SynthesisMeta:
        h = {_text(k): _text(v) for k, v in raw.items()}
        owner, deadline = h.get("owner"), h.get("deadline")
        return SynthesisMeta(
            id=synthesis_id,
            status=h["status"] or "",
            created_at=h["created_at"] or "",
            started_at=h.get("started_at"),
            finished_at=h.get("finished_at"),
            total=int(h["total"] or 0),
            n_chunks=int(h["n_chunks"] or 0),
            chunk_size=int(h.get("chunk_size") or 0),
            error=h.get("error"),
            ttl=int(h.get("ttl") or c.DEFAULT_RESULT_TTL),
            owner=None if owner in (None, "-") else owner,
            chain=h.get("chain") or "",
            fed=int(h.get("fed") or 0),
            job_timeout=int(h.get("job_timeout") or c.DEFAULT_JOB_TIMEOUT),
            chunk_retries=int(h.get("chunk_retries") or 0),
            settled_at=h.get("settled_at"),
            deadline=float(deadline) if deadline else None,
            cells=int(h.get("cells") or 0),
        )

    def meta(self, synthesis_id: str) -> SynthesisMeta:
        """Return the synthesis' metadata; raises :class:`NoSuchSynthesis`."""
        raw = self.connection.hgetall(self._key(synthesis_id))
        if not raw:
            raise NoSuchSynthesis(synthesis_id)
        return self._meta_from_hash(synthesis_id, raw)

    def metas_and_settled(
        self, synthesis_ids: Sequence[str], batch: int = 256
    ) -> Iterator[tuple[str, SynthesisMeta | None, set[int]]]:
        """Each synthesis' metadata (None when gone or unreadable) and settled chunk numbers,
        read ``batch`` syntheses a round trip: a maintenance pass reads every active one, and
        one round trip each made a pass over 2000 queued syntheses cost its worker half a
        second of a core."""
        for lo in range(0, len(synthesis_ids), batch):
            ids = synthesis_ids[lo : lo + batch]
            with self.connection.pipeline(transaction=False) as pipe:
                for sid in ids:
                    pipe.hgetall(self._key(sid))
                    pipe.smembers(self._key(sid, "settled"))
                replies = pipe.execute()
            for sid, raw, settled in zip(ids, replies[::2], replies[1::2], strict=True):
                try:
                    meta = self._meta_from_hash(sid, raw) if raw else None
                except Exception:  # a hash no version wrote: the pass drops it
                    meta = None
                yield sid, meta, {int(k) for k in settled}

    def status(self, synthesis_id: str) -> str | None:
        """Return only the status (None when the synthesis does not exist)."""
        return _text(self.connection.hget(self._key(synthesis_id), "status"))

    def cells(self, synthesis_id: str) -> int:
        """Return only :attr:`SynthesisMeta.cells` (0 when not known or gone)."""
        return int(_text(self.connection.hget(self._key(synthesis_id), "cells")) or 0)

    def request(self, synthesis_id: str) -> dict[str, Any]:
        """Return the stored request body."""
        raw = self.connection.get(self._key(synthesis_id, "request"))
        if raw is None:
            raise NoSuchSynthesis(synthesis_id)
        body: dict[str, Any] = loads(raw)
        return body

    @classmethod
    def snapshot_commands(
        cls, synthesis_id: str, *, with_result: bool = True, with_chunks: bool = True
    ) -> list[Command]:
        """Commands whose replies :meth:`parse_snapshot` turns into a :class:`Snapshot`.

        One read-only script, so that a status read is one round trip, consistent, and
        answered by a full Redis (send it with :func:`read_sync` or :func:`read_async`).
        Without ``with_chunks`` the chunk records are left out (a progress event needs
        none, and parsing them was a seventh of its CPU).
        """
        keys = [cls.key(synthesis_id, part) for part in (None, "objectives", "starts", "chunks", "result")]
        flags = (int(with_chunks), int(with_result))
        return [("eval", (_SNAPSHOT_LUA, len(keys), *keys, *flags), {})]

    @classmethod
    def parse_snapshot(
        cls, synthesis_id: str, replies: Sequence[Any], *, with_chunks: bool = True
    ) -> Snapshot:
        """The :class:`Snapshot` from the replies to :meth:`snapshot_commands` (called with
        the same ``with_chunks``; without, the snapshot's ``chunks`` are empty)."""
        flat_meta, done, raw_start, raw_chunks, raw_result = replies[0]
        if not flat_meta:
            raise NoSuchSynthesis(synthesis_id)
        meta = cls._meta_from_hash(synthesis_id, dict(zip(flat_meta[::2], flat_meta[1::2], strict=True)))
        raw_chunks = raw_chunks or []
        result = loads(raw_result) if raw_result is not None else None
        best: dict[str, Any] | None = None
        if result is not None and result.get("best"):
            final = result["best"]
            best = {
                "objective": final["objective"],
                "design": final["design"],
                "start": (final.get("starts") or [None])[0],
            } | ({"chain": final["chain"]} if "chain" in final else {})  # a group's solutions name theirs
        elif result is None and raw_start:
            start = loads(raw_start)
            if start.get("objective") is not None:
                best = {
                    "objective": start["objective"],
                    "design": start["design"],
                    "start": start["index"],
                } | ({"chain": start["chain"]} if "chain" in start else {})
        chunks = sorted((ChunkRecord.from_json(v) for v in raw_chunks), key=lambda r: r.chunk)
        return Snapshot(meta=meta, done=int(done), best=best, chunks=chunks, result=result)

    def snapshot(self, synthesis_id: str, *, with_result: bool = True) -> Snapshot:
        """Return status, progress, best so far, chunk records and (optionally) the result."""
        commands = self.snapshot_commands(synthesis_id, with_result=with_result)
        return self.parse_snapshot(synthesis_id, read_sync(self.connection, commands))

    def start_results(self, synthesis_id: str) -> list[dict[str, Any]]:
        """Return every recorded ``run_start`` dict, sorted by start index."""
        raw = self.connection.hvals(self._key(synthesis_id, "starts"))
        return sorted((loads(v) for v in raw), key=lambda s: int(s["index"]))

    def shared_state(self, synthesis_id: str) -> dict[str, Any] | None:
        """What the starts of a synthesis compute once and share (its exact seeds and dyad
        pool, :func:`solver.synthesis.starts.shared_state`), as the first chunk to compute it left it."""
        raw = self.connection.get(self._key(synthesis_id, "shared"))
        return None if raw is None else loads(raw)

    def save_shared_state(self, synthesis_id: str, state: dict[str, Any], ttl: int) -> None:
        """Keep the shared state for the chunks to come (any writer's is the same: it
        depends on the task alone)."""
        self.connection.set(self._key(synthesis_id, "shared"), dumps(state), ex=ttl)

    # -- appraisals computed ahead of the merge (worker.jobs.appraise_ahead) ---------------

    def _ahead_commands(self, synthesis_id: str, ttl: int, queue_key: str) -> list[Command]:
        """What an appraisal ahead's writes read in the same round trip, to say whether to
        go on: the appraisals' TTL renewed, the synthesis' status, the length of the list
        ``queue_key`` (rq's queue: there, another synthesis waits)."""
        return [("expire", (self._key(synthesis_id, "appraised"), ttl), {}),
                ("hget", (self._key(synthesis_id), "status"), {}),
                ("llen", (queue_key,), {})]

    def claim_appraisals(
        self, synthesis_id: str, indices: Sequence[int], worker: str, ttl: int, queue_key: str
    ) -> tuple[list[int], str | None, int]:
        """Claim the appraisals of starts ``indices`` for ``worker``, those no other worker
        has claimed: ``(the claimed indices in their order, status, waiting)``, the last two
        read in the same round trip (:meth:`_ahead_commands`)."""
        key = self._key(synthesis_id, "appraised")
        *claimed, _, status, waiting = read_sync(self.connection, [
            *(("hsetnx", (key, f"claim:{i}", worker), {}) for i in indices),
            *self._ahead_commands(synthesis_id, ttl, queue_key),
        ])
        return [i for i, won in zip(indices, claimed) if won], _text(status), int(waiting)

    def save_appraisal(
        self, synthesis_id: str, index: int, appraisal: Any, ttl: int, queue_key: str
    ) -> tuple[str | None, int]:
        """Keep a start's appraisal for the merge: ``(status, waiting)``, read in the same
        round trip (:meth:`_ahead_commands`).

        ``json.dumps``, not :func:`dumps`: a defects report may hold an infinite or NaN
        float, which orjson would write as ``null``, and the merge must read back what it
        would have computed."""
        key = self._key(synthesis_id, "appraised")
        _, _, status, waiting = read_sync(self.connection, [
            ("hset", (key, str(index), json.dumps(appraisal)), {}),
            *self._ahead_commands(synthesis_id, ttl, queue_key),
        ])
        return _text(status), int(waiting)

    def release_appraisals(self, synthesis_id: str, indices: Sequence[int]) -> None:
        """Give back claims of appraisals that their worker will not make."""
        if indices:
            self.connection.hdel(self._key(synthesis_id, "appraised"), *(f"claim:{i}" for i in indices))

    def appraising(self, synthesis_id: str) -> bool:
        """Whether a worker began appraising ahead of the merge."""
        return bool(self.connection.exists(self._key(synthesis_id, "appraised")))

    def appraisals(self, synthesis_id: str) -> dict[int, Any] | None:
        """The appraisals saved so far by start index; None if no worker began any."""
        raw = self.connection.hgetall(self._key(synthesis_id, "appraised"))
        if not raw:
            return None
        return {int(k): json.loads(v) for k, v in raw.items() if not str(_text(k)).startswith("claim:")}

    def appraisal(self, synthesis_id: str, index: int) -> Any | None:
        """One start's saved appraisal, if any."""
        raw = self.connection.hget(self._key(synthesis_id, "appraised"), str(index))
        return None if raw is None else json.loads(raw)

    def chunk_inputs(self, synthesis_id: str) -> tuple[dict[str, Any], dict[str, Any] | None, set[int]]:
        """What a chunk reads before its first start, in one round trip: the request, the
        shared state (None if no chunk saved one) and the indices of the starts recorded."""
        request, shared, done = read_sync(self.connection, [
            ("get", (self._key(synthesis_id, "request"),), {}),
            ("get", (self._key(synthesis_id, "shared"),), {}),
            ("hkeys", (self._key(synthesis_id, "starts"),), {}),
        ])
        if request is None:
            raise NoSuchSynthesis(synthesis_id)
        return loads(request), None if shared is None else loads(shared), {int(k) for k in done}

    def done_indices(self, synthesis_id: str) -> set[int]:
        """Return the indices of the starts already recorded."""
        return {int(k) for k in self.connection.hkeys(self._key(synthesis_id, "starts"))}

    def chunks(self, synthesis_id: str) -> list[ChunkRecord]:
        """Return every chunk record, by chunk number."""
        raw = self.connection.hvals(self._key(synthesis_id, "chunks"))
        return sorted((ChunkRecord.from_json(v) for v in raw), key=lambda r: r.chunk)

    # -- listing ----------------------------------------------------------------------------

    @classmethod
    def page_commands(cls, owner: str | None, before: tuple[int, str] | None, count: int) -> list[Command]:
        """Commands reading the next ``count`` ids of an owner's index, newest first.

        ``before`` is the cursor: ``(created µs, id)`` of the last item already listed.
        Ties in the creation time are broken by id, so paging never skips nor repeats one.
        """
        top = "+inf" if before is None else str(before[0])
        return [("eval", (_PAGE_LUA, 1, cls.index_key(owner), top, count), {})]

    @staticmethod
    def parse_page(replies: Sequence[Any], before: tuple[int, str] | None) -> list[tuple[int, str]]:
        """``(created µs, id)`` pairs after the cursor, newest first."""
        flat = replies[0]
        pairs = [(int(float(flat[i + 1])), _text(flat[i]) or "") for i in range(0, len(flat), 2)]
        # Redis' own order: by score, then by id, both descending.
        pairs.sort(reverse=True)
        if before is not None:
            pairs = [p for p in pairs if p < before]
        return pairs

    @classmethod
    def metas_commands(cls, synthesis_ids: Sequence[str]) -> list[Command]:
        """Commands reading the hashes of several syntheses."""
        return [("hgetall", (cls.key(sid),), {}) for sid in synthesis_ids]

    @classmethod
    def parse_metas(cls, synthesis_ids: Sequence[str], replies: Sequence[Any]) -> list[SynthesisMeta | None]:
        """The metadata of each synthesis (None for one that expired)."""
        return [
            cls._meta_from_hash(sid, raw) if raw else None
            for sid, raw in zip(synthesis_ids, replies, strict=True)
        ]

    # -- writes by the jobs ---------------------------------------------------------------

    def record_start(self, synthesis_id: str, start: dict[str, Any], ttl: int) -> str | None:
        """Record one finished start: its dict, and its objective for the best so far.

        The trace is stored capped to :data:`worker.constants.TRACE_POINTS` values (the
        result's traces are built from these records). The same atomic step publishes a
        progress event (:mod:`worker.events`) and reads the synthesis' status, which it
        returns (None when the synthesis is gone): one round trip a start. A 5 kB record
        took 0.12 ms so against 0.19 ms as a transaction of 13 commands, whose chunk read
        the status in a second round trip of 0.07 ms (a quiet machine's own Redis). A
        running chunk sends the same script without waiting for its reply
        (:class:`worker.recorder.Recorder`).
        """
        keys, args = self.record_arguments(synthesis_id, start, ttl)
        return record_reply(self._record(keys=keys, args=args))

    @property
    def record_script_sha(self) -> str:
        """SHA1 of :meth:`record_start`'s script, for ``EVALSHA`` with
        :meth:`record_arguments` (Redis answers ``NOSCRIPT`` until the store's client has
        run it once since Redis started)."""
        return str(self._record.sha)

    def record_arguments(
        self, synthesis_id: str, start: dict[str, Any], ttl: int
    ) -> tuple[list[str], list[bytes | str | int]]:
        """``(keys, args)`` of :meth:`record_start`'s script for one start; its reply is
        read by :func:`record_reply`."""
        if len(start.get("trace") or ()) > c.TRACE_POINTS:
            start = {**start, "trace": capped_trace(start["trace"])}
        objective = start.get("objective")
        # A start with no objective (an infeasible draw) can never be the best; Redis rejects
        # NaN scores, so those rank last too.
        score = float(objective) if objective is not None else math.inf
        score = score if math.isfinite(score) else math.inf
        index = str(int(start["index"]))
        meta, *others = self._keys(synthesis_id)
        starts, objectives = self._key(synthesis_id, "starts"), self._key(synthesis_id, "objectives")
        keys = [starts, objectives, meta, *(k for k in others if k not in (starts, objectives))]
        args: list[bytes | str | int] = [index, dumps(start), repr(score), ttl,
                                 events.channel(synthesis_id), events.message(events.PROGRESS)]
        return keys, args

    def update_chunk(self, synthesis_id: str, chunk: int, **changes: Any) -> ChunkRecord:
        """Read-modify-write one chunk record.

        Only the job that holds the chunk writes its record, so no lock is needed; the
        ``attempt`` and ``worker`` keywords append to the attempt count and worker list.
        """
        key = self._key(synthesis_id, "chunks")
        raw = self.connection.hget(key, str(chunk))
        record = ChunkRecord.from_json(raw) if raw is not None else ChunkRecord(chunk, [])
        fields = dict(record.__dict__)
        worker = changes.pop("worker", None)
        if worker is not None:
            fields["workers"] = [*record.workers, worker]
            fields["attempts"] = record.attempts + 1
        fields.update(changes)
        updated = ChunkRecord(**fields)
        self.connection.hset(key, str(chunk), updated.to_json())
        return updated

    def _move(
        self,
        synthesis_id: str,
        new_status: str,
        allowed: Iterable[str],
        *,
        timestamp_field: str = "",
        error: str = "",
        result: dict[str, Any] | None = None,
        ttl: int | None = None,
    ) -> tuple[bool, str]:
        ttl = ttl if ttl is not None else self.meta(synthesis_id).ttl
        answer = self._transition(
            keys=[self._key(synthesis_id), self._key(synthesis_id, "result"), self.STATUS_COUNTS_KEY],
            args=[
                new_status,
                timestamp_field,
                utc_now(),
                error,
                dumps(result) if result is not None else "",
                ttl,
                *allowed,
            ],
        )
        if answer is None:
            raise NoSuchSynthesis(synthesis_id)
        changed, previous = int(answer[0]), _text(answer[1]) or ""
        if changed:
            with self.connection.pipeline(transaction=False) as pipe:
                self._refresh_ttl(pipe, synthesis_id, ttl)
                if new_status in c.TERMINAL_STATUSES:  # only a merge reads them
                    pipe.delete(self._key(synthesis_id, "appraised"))
                events.publish(pipe, synthesis_id, events.STATUS)
                pipe.execute()
        return bool(changed), previous

    def count_rerun(self, synthesis_id: str) -> int:
        """Count one more rerun of lost starts (:func:`worker.jobs.finalize`); the count."""
        return int(self.connection.hincrby(self._key(synthesis_id), "reruns", 1))

    def mark_running(self, synthesis_id: str, ttl: int | None = None) -> bool:
        """Move ``queued`` to ``running`` and stamp ``started_at`` (the first chunk wins);
        ``ttl``, the synthesis' own, spares reading it."""
        changed, _ = self._move(
            synthesis_id, c.STATUS_RUNNING, [c.STATUS_QUEUED], timestamp_field="started_at", ttl=ttl
        )
        return changed

    def finish(self, synthesis_id: str, result: dict[str, Any]) -> bool:
        """Write the result and move to ``finished``, unless the synthesis was canceled."""
        changed, _ = self._move(
            synthesis_id,
            c.STATUS_FINISHED,
            [c.STATUS_QUEUED, c.STATUS_RUNNING],
            timestamp_field="finished_at",
            result=result,
        )
        return changed

    def fail(self, synthesis_id: str, reason: str) -> bool:
        """Move to ``failed`` with a reason, unless the synthesis already reached a final status."""
        changed, _ = self._move(
            synthesis_id,
            c.STATUS_FAILED,
            [c.STATUS_QUEUED, c.STATUS_RUNNING],
            timestamp_field="finished_at",
            error=reason,
        )
        return changed

    def cancel(self, synthesis_id: str) -> bool:
        """Move to ``canceled``; True if this call canceled it, False if it already was.

        Raises :class:`AlreadyFinal` when the synthesis finished or failed before.
        """
        changed, previous = self._move(
            synthesis_id,
            c.STATUS_CANCELED,
            [c.STATUS_QUEUED, c.STATUS_RUNNING],
            timestamp_field="finished_at",
        )
        if not changed and previous != c.STATUS_CANCELED:
            raise AlreadyFinal(synthesis_id, previous)
        return changed

    def status_counts(self) -> dict[str, int]:
        """Syntheses per status (expired ones keep counting in their final status)."""
        raw = self.connection.hgetall(self.STATUS_COUNTS_KEY)
        return {(_text(k) or ""): int(v) for k, v in raw.items()}
