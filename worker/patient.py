"""A Redis client whose writes wait for room in a full store instead of failing.

Redis under ``maxmemory-policy noeviction`` refuses writes past its ``maxmemory`` with
``OOM command not allowed``, which redis-py raises as ``OutOfMemoryError``. For the API
that is a 503: it admits new work by memory (:mod:`worker.memory`) and a refused write
refuses a request. A worker, though, runs work already accepted: a refused write there
failed the synthesis (its chunk raised) and made rq's own bookkeeping raise out of the
worker's loop, which then reconnected over and over. The workers' client is therefore
:class:`PatientRedis`: every command and pipeline, rq's among them, that Redis refuses for
memory is sent again after a backoff until there is room (results expiring, syntheses
deleted, an operator raising ``maxmemory``), and the job goes on where it was.

Only refusals for memory are retried. Redis refuses a command for memory before running
it, a transaction as a whole (its ``EXEC`` aborts), and a script only before its first
write, so sending one again never applies anything twice. Reads are never refused, except
inside ``MULTI``, which is why the readers' transactions are plain pipelines
(:func:`worker.storage.read_sync`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any, TypeVar

from redis import Redis
from redis.client import Pipeline
from redis.exceptions import OutOfMemoryError, WatchError

from worker import constants as c

log = logging.getLogger(__name__)

T = TypeVar("T")

_last_refusal = -float("inf")
"""``time.monotonic()`` when this process last had a write refused for memory."""


def seconds_since_refusal() -> float:
    """Seconds since this process last had a write refused for memory (inf: never)."""
    return time.monotonic() - _last_refusal


class _Backoff:
    """Waits between attempts: doubling from :data:`~worker.constants.ROOM_MIN_DELAY` to
    :data:`~worker.constants.ROOM_MAX_DELAY`, with a warning when the wait begins and then
    every :data:`~worker.constants.ROOM_LOG_INTERVAL` seconds, so that a full store is seen
    in the log without a line per attempt."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.delay = c.ROOM_MIN_DELAY
        self.began = time.monotonic()
        self.logged = -c.ROOM_LOG_INTERVAL

    def wait(self, error: OutOfMemoryError) -> None:
        global _last_refusal
        _last_refusal = time.monotonic()
        waited = _last_refusal - self.began
        if waited - self.logged >= c.ROOM_LOG_INTERVAL:
            self.logged = waited
            log.warning(
                "Redis is full (maxmemory): %s waits for room, %.0f s so far (%s)",
                self.what, waited, error,
            )
        time.sleep(self.delay)
        self.delay = min(2 * self.delay, c.ROOM_MAX_DELAY)


def until_room(call: Callable[[], T], what: str) -> T:
    """``call()``, again after a backoff for as long as Redis refuses it for memory."""
    backoff: _Backoff | None = None
    while True:
        try:
            return call()
        except OutOfMemoryError as exc:
            backoff = backoff or _Backoff(what)
            backoff.wait(exc)


class PatientPipeline(Pipeline):
    """A pipeline that, refused for memory, is sent again once there is room.

    A transaction is refused as a whole and sent again whole. In a plain pipeline each
    command stands alone: only the refused ones are sent again. A transaction under
    ``WATCH`` cannot be sent again (the watch ended with the refusal, and the values the
    caller read may be stale), so after the backoff it raises ``WatchError``, which a
    ``WATCH`` loop answers by reading again and retrying.
    """

    def execute(self, raise_on_error: bool = True) -> list[Any]:
        """Send the queued commands; see the class notes for a full store."""
        stack = list(self.command_stack)
        scripts = set(self.scripts)
        watching, explicit = self.watching, self.explicit_transaction
        # ``transaction`` is an attribute of a pipeline, shadowing Redis.transaction().
        if not (bool(vars(self)["transaction"]) or explicit):
            return self._execute_each(stack, scripts, raise_on_error)
        backoff: _Backoff | None = None
        while True:
            try:
                return list(super().execute(raise_on_error))
            except OutOfMemoryError as exc:
                backoff = backoff or _Backoff("a transaction")
                backoff.wait(exc)
                if watching:
                    raise WatchError("Redis was full; read the watched keys again") from exc
                # execute() reset the pipeline: queue the same transaction again.
                self.command_stack = list(stack)
                self.scripts = set(scripts)
                self.explicit_transaction = explicit

    def _execute_each(
        self, stack: list[Any], scripts: set[Any], raise_on_error: bool
    ) -> list[Any]:
        replies = list(super().execute(raise_on_error=False))
        backoff: _Backoff | None = None
        while refused := [i for i, r in enumerate(replies) if isinstance(r, OutOfMemoryError)]:
            backoff = backoff or _Backoff("a pipeline")
            backoff.wait(replies[refused[0]])
            self.command_stack = [stack[i] for i in refused]
            self.scripts = set(scripts)
            for i, reply in zip(refused, super().execute(raise_on_error=False), strict=True):
                replies[i] = reply
        if raise_on_error:
            self.raise_first_error(stack, replies)  # type: ignore[no-untyped-call]
        return replies


class PatientRedis(Redis):
    """A ``redis.Redis`` whose commands and pipelines wait for room in a full store.

    The workers' client (:func:`worker.connection.connect`); rq takes it as its connection,
    so rq's own writes (job hashes, registries, results, heartbeats) wait too.
    """

    def execute_command(self, *args: Any, **options: Any) -> Any:
        """Send one command, again after a backoff while Redis refuses it for memory."""
        send: Callable[..., Any] = super().execute_command
        return until_room(lambda: send(*args, **options), str(args[0]) if args else "a command")

    def pipeline(self, transaction: bool = True, shard_hint: Any = None) -> PatientPipeline:
        """A :class:`PatientPipeline` on this client's connections."""
        return PatientPipeline(
            self.connection_pool, self.response_callbacks, transaction, shard_hint
        )
