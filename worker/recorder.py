"""A chunk's writes of its finished starts, sent while the next starts compute.

A record is one script call in Redis (:meth:`worker.storage.SynthesisStore.record_start`),
and right after a start's numerics a round trip took 0.4-0.7 ms, against 0.12 ms in a loop of
writes alone: the Redis process and this one's network path have gone cold while the start
computed. A 4 ms start paid a tenth of its time so, a 14 ms one a twentieth.

A writer thread hid the wait but not its cost: the solver's thread holds the interpreter
lock through its kernels, and each wake of the writer (a record queued, its reply read)
waited out the switch interval and then forced a hand-over, which kept the solver off its
core 0.7 ms a record (128 planar_4r starts in a thread: 0.09 s of 3 s spent waiting, in
two runs), more than the write itself. So the chunk's own thread sends the records on a
connection of its own and reads the replies only at its next record, by which time they
have long arrived: a start pays the encoding and the system calls, and never waits on Redis.

The starts that finish within :data:`worker.constants.RECORD_BATCH_SECONDS` of the last
send wait and go with the next one, one packet of script calls: the pack, the send and the
read of the replies (0.28 ms of a record's 0.4 ms, cold) are paid once for all of them.

Each send also asks how many workers wait for work (:func:`worker.scheduler.idle_count_command`),
so that a running chunk learns whether to split without a round trip of its own
(:class:`worker.jobs.SplitProbe`).

A reply that is an error, or a connection lost in flight, sends the records of that send
again through the store's client, with its waits for room in a full store
(:mod:`worker.patient`), its reconnects and its loading of the script: a record is
idempotent (the same fields, the same score; at most one more progress event). An error
there is raised by the next :meth:`Recorder.record` or by :meth:`Recorder.close`, and the
records after it are not written: the chunk fails. A crash loses at most the records not yet
read back, a few starts' worth, which a retry computes again (start ``i`` depends only on
the seed and ``i``).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from typing import Any

from redis import RedisError

from worker import constants as c
from worker import scheduler
from worker.storage import SynthesisStore, record_reply

log = logging.getLogger(__name__)


class Recorder:
    """Writes what a running chunk finished, in order, one send in flight at a time.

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
        send was written, and its ``time.monotonic()`` at sending.
    batch_seconds : float
        Least seconds between sends (:data:`worker.constants.RECORD_BATCH_SECONDS`); 0
        sends each record as it comes.
    """

    def __init__(
        self,
        store: SynthesisStore,
        synthesis_id: str,
        ttl: int,
        saw_status: Callable[[str | None], Any],
        saw_idle: Callable[[int, float], Any] | None = None,
        batch_seconds: float = c.RECORD_BATCH_SECONDS,
    ) -> None:
        self._store = store
        self._synthesis_id = synthesis_id
        self._ttl = ttl
        self._saw_status = saw_status
        self._saw_idle = saw_idle
        self._batch_seconds = batch_seconds
        self._pool = store.connection.connection_pool
        self._connection: Any = None
        self._pending: list[dict[str, Any]] = []
        self._sent_at = -math.inf
        self._in_flight: tuple[list[dict[str, Any]], float] | None = None
        self._error: BaseException | None = None

    def record(self, start: dict[str, Any]) -> None:
        """Take one finished start's record, sent now if the last send is older than the
        batch interval; read the replies of the send before, and raise a failed earlier
        write's error."""
        self._settle()
        self._raise()
        self._pending.append(start)
        if time.monotonic() - self._sent_at >= self._batch_seconds:
            self._send()

    def save_shared_state(self, state: dict[str, Any]) -> None:
        """Write the task's shared state (:func:`solver.synthesis.starts.shared_state`), once
        the records before it are in."""
        self._flush()
        try:
            self._store.save_shared_state(self._synthesis_id, state, self._ttl)
        except RedisError as exc:
            self._error = exc
            raise

    def close(self, quietly: bool = False) -> None:
        """Send what waits, read the last replies and give the connection back; then raise
        the first write's error, unless ``quietly`` (the chunk fails for another reason
        already: nothing more is sent or waited for). Idempotent."""
        if quietly:
            self._pending, self._in_flight = [], None
            self._drop_connection(None)
        else:
            self._flush()
        if self._connection is not None:
            self._pool.release(self._connection)
            self._connection = None
        if not quietly:
            self._raise()

    def _flush(self) -> None:
        """Send what waits and read every reply; raise a failed write's error."""
        self._settle()
        self._raise()
        self._send()
        self._settle()
        self._raise()

    def _send(self) -> None:
        """Send the waiting records, and the count of idle workers, in one packet."""
        starts, self._pending = self._pending, []
        if not starts:
            return
        sha = self._store.record_script_sha
        commands: list[tuple[Any, ...]] = []
        for start in starts:
            keys, args = self._store.record_arguments(self._synthesis_id, start, self._ttl)
            commands.append(("EVALSHA", sha, len(keys), *keys, *args))
        commands.append(scheduler.idle_count_command())
        self._sent_at = time.monotonic()
        try:
            if self._connection is None:
                self._connection = self._pool.get_connection()
            self._connection.send_packed_command(self._connection.pack_commands(commands))
        except RedisError as exc:  # lost before it was sent: through the store's client
            self._drop_connection(exc)
            self._write_again(starts)
            return
        self._in_flight = (starts, self._sent_at)

    def _settle(self) -> None:
        """Read the replies of the send in flight, if one is."""
        if self._in_flight is None:
            return
        starts, sent_at = self._in_flight
        self._in_flight = None
        try:
            statuses = [self._connection.read_response() for _ in starts]
            idle = self._connection.read_response()
        except RedisError as exc:  # an error reply (full store, no script) or a lost link
            self._drop_connection(exc)
            self._write_again(starts)  # those already in are written again: idempotent
            return
        for status in statuses:
            self._saw_status(record_reply(status))
        if self._saw_idle is not None:
            self._saw_idle(int(idle), sent_at)

    def _write_again(self, starts: list[dict[str, Any]]) -> None:
        for start in starts:
            try:
                self._saw_status(self._store.record_start(self._synthesis_id, start, self._ttl))
            except Exception as exc:  # raised in the chunk by record or close
                self._error = exc
                return

    def _drop_connection(self, exc: BaseException | None) -> None:
        """Close the connection (what it still had to read is lost with it) and release it."""
        if self._connection is None:
            return
        if exc is not None:
            log.info("synthesis %s: records go through the store again: %s", self._synthesis_id, exc)
        self._connection.disconnect()
        self._pool.release(self._connection)
        self._connection = None

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error
