"""A chunk's writes of its finished starts, each in flight while the next start computes.

A record is one round trip to Redis (:meth:`worker.storage.SynthesisStore.record_start`),
and right after a start's numerics it took 0.4-0.7 ms, against 0.12 ms in a loop of writes
alone: the Redis process and this one's network path have gone cold while the start
computed. A 4 ms start paid a tenth of its time so, a 14 ms one a twentieth.

A writer thread hid the wait but not its cost: the solver's thread holds the interpreter
lock through its kernels, and each wake of the writer (a record queued, its reply read)
waited out the switch interval and then forced a hand-over, which kept the solver off its
core 0.7 ms a record (128 planar_4r starts in a thread: 0.09 s of 3 s spent waiting, in
two runs), more than the write itself. So the chunk's own thread sends each record on a connection of its own and
reads the reply only when it sends the next one, by which time it has long arrived: a
start pays the encoding and two system calls, and never waits on Redis.

The same send asks how many workers wait for work (:func:`worker.scheduler.idle_count_command`),
so that a running chunk learns whether to split without a round trip of its own
(:class:`worker.jobs.SplitProbe`).

A reply that is an error, or a connection lost in flight, sends that record again through
the store's client, with its waits for room in a full store (:mod:`worker.patient`), its
reconnects and its loading of the script: the record is idempotent (the same fields, the
same score; at most one more progress event). An error there is raised by the next
:meth:`Recorder.record` or by :meth:`Recorder.close`, and the records after it are not
written: the chunk fails. A crash loses at most the record in flight, whose start a retry
computes again (start ``i`` depends only on the seed and ``i``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from redis import RedisError

from worker import scheduler
from worker.storage import SynthesisStore, record_reply

log = logging.getLogger(__name__)


class Recorder:
    """Writes what a running chunk finished, in order, one write in flight at a time.

    Parameters
    ----------
    store : SynthesisStore
        The store to write to.
    synthesis_id : str
        The synthesis.
    ttl : int
        Seconds its keys live after each write.
    saw_status : callable
        Called with the status each record read, or None when the synthesis is gone: the
        chunk's cancel probe (:meth:`worker.jobs.CancelProbe.saw`).
    saw_idle : callable, optional
        Called with ``(count, sent_at)``: how many workers were waiting for work when a
        record was written, and its ``time.monotonic()`` at sending.
    """

    def __init__(
        self,
        store: SynthesisStore,
        synthesis_id: str,
        ttl: int,
        saw_status: Callable[[str | None], Any],
        saw_idle: Callable[[int, float], Any] | None = None,
    ) -> None:
        self._store = store
        self._synthesis_id = synthesis_id
        self._ttl = ttl
        self._saw_status = saw_status
        self._saw_idle = saw_idle
        self._pool = store.connection.connection_pool
        self._connection: Any = None
        self._in_flight: tuple[dict[str, Any], float] | None = None
        self._error: BaseException | None = None

    def record(self, start: dict[str, Any]) -> None:
        """Send one finished start's record, after reading the reply of the one before;
        raise a failed earlier write's error."""
        self._settle()
        self._raise()
        keys, args = self._store.record_arguments(self._synthesis_id, start, self._ttl)
        try:
            if self._connection is None:
                self._connection = self._pool.get_connection()
            self._connection.send_packed_command(self._connection.pack_commands([
                ("EVALSHA", self._store.record_script_sha, len(keys), *keys, *args),
                scheduler.idle_count_command(),
            ]))
        except RedisError as exc:  # lost before it was sent: through the store's client
            self._drop_connection(exc)
            self._write_again(start)
            return
        self._in_flight = (start, time.monotonic())

    def save_shared_state(self, state: dict[str, Any]) -> None:
        """Write the task's shared state (:func:`solver.synthesis.starts.shared_state`), once
        the record in flight is in."""
        self._settle()
        self._raise()
        try:
            self._store.save_shared_state(self._synthesis_id, state, self._ttl)
        except RedisError as exc:
            self._error = exc
            raise

    def close(self, quietly: bool = False) -> None:
        """Read the last reply and give the connection back; then raise the first write's
        error, unless ``quietly`` (the chunk fails for another reason already). Idempotent."""
        if quietly:
            self._in_flight = None  # its reply is not waited for: the chunk fails anyway
            self._drop_connection(None)
        self._settle()
        if self._connection is not None:
            self._pool.release(self._connection)
            self._connection = None
        if not quietly:
            self._raise()

    def _settle(self) -> None:
        """Read the reply of the record in flight, if one is."""
        if self._in_flight is None:
            return
        start, sent_at = self._in_flight
        self._in_flight = None
        try:
            status, idle = self._connection.read_response(), self._connection.read_response()
        except RedisError as exc:  # an error reply (full store, no script) or a lost link
            self._drop_connection(exc)
            self._write_again(start)
            return
        self._saw_status(record_reply(status))
        if self._saw_idle is not None:
            self._saw_idle(int(idle), sent_at)

    def _write_again(self, start: dict[str, Any]) -> None:
        try:
            self._saw_status(self._store.record_start(self._synthesis_id, start, self._ttl))
        except Exception as exc:  # raised in the chunk by record or close
            self._error = exc

    def _drop_connection(self, exc: BaseException | None) -> None:
        """Close the connection (what it still had to read is lost with it) and release it."""
        if self._connection is None:
            return
        if exc is not None:
            log.info("synthesis %s: a record goes through the store again: %s", self._synthesis_id, exc)
        self._connection.disconnect()
        self._pool.release(self._connection)
        self._connection = None

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error
