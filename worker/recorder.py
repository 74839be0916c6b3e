"""A chunk's writes of its finished starts, made in a thread while the next start computes.

A record is one round trip to Redis (:meth:`worker.storage.SynthesisStore.record_start`),
and right after a start's numerics it took 0.4-0.7 ms, against 0.12 ms in a loop of writes
alone: the Redis process and this one's network path have gone cold while the start
computed. A 4 ms start paid a tenth of its time so, a 14 ms one a twentieth. In a thread of
its own the write waits on Redis while the next start computes: the solver's thread is kept
from the interpreter only while the writer encodes and parses (about 0.1 ms a record).

A crash loses at most the records still queued, whose starts a retry computes again (start
``i`` depends only on the seed and ``i``), as a crash in a start's compute loses that start.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

from worker.storage import SynthesisStore


class Recorder:
    """Writes, in order and in a thread of their own, what a running chunk finished.

    Parameters
    ----------
    store : SynthesisStore
        The store to write to.
    synthesis_id : str
        The synthesis.
    ttl : int
        Seconds its keys live after each write.
    saw_status : callable
        Called (in the writer's thread) with the status each record read, or None when the
        synthesis is gone: the chunk's cancel probe (:meth:`worker.jobs.CancelProbe.saw`).
    """

    def __init__(
        self,
        store: SynthesisStore,
        synthesis_id: str,
        ttl: int,
        saw_status: Callable[[str | None], Any],
    ) -> None:
        self._store = store
        self._synthesis_id = synthesis_id
        self._ttl = ttl
        self._saw_status = saw_status
        self._writes: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._error: BaseException | None = None
        self._closed = False
        # Started from the chunk's thread, it has the chunk's niceness (Linux, per thread).
        self._thread = threading.Thread(target=self._run, name=f"records {synthesis_id}", daemon=True)
        self._thread.start()

    def record(self, start: dict[str, Any]) -> None:
        """Queue one finished start's record; raise a failed earlier write's error."""
        self._raise()
        self._writes.put(lambda: self._saw_status(
            self._store.record_start(self._synthesis_id, start, self._ttl)))

    def save_shared_state(self, state: dict[str, Any]) -> None:
        """Queue the task's shared state (:func:`solver.synthesis.starts.shared_state`)."""
        self._raise()
        self._writes.put(lambda: self._store.save_shared_state(self._synthesis_id, state, self._ttl))

    def close(self, quietly: bool = False) -> None:
        """Wait until every queued write is made; then raise the first write's error, unless
        ``quietly`` (the chunk fails for another reason already). Idempotent."""
        if not self._closed:
            self._closed = True
            self._writes.put(None)
            self._thread.join()
        if not quietly:
            self._raise()

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def _run(self) -> None:
        while (write := self._writes.get()) is not None:
            if self._error is not None:
                continue  # after a failed write the rest are dropped: the chunk fails
            try:
                write()
            except BaseException as exc:  # raised in the chunk's thread, by record or close
                self._error = exc
