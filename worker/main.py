"""``motionsynth worker``: a forking rq worker on the synthesis queue, JSON serializer.

Start as many as there are cores, on as many machines as reach the same ``REDIS_URL``: every
synthesis is split into chunk jobs, so one big job spreads over all of them.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import resource
import secrets
import signal
import socket
import sys
import threading
import time
from types import FrameType

from redis import Redis, RedisError
from rq import Queue, Worker
from rq.job import Job
from rq.serializers import JSONSerializer
from rq.timeouts import BaseDeathPenalty, UnixSignalDeathPenalty
from rq.utils import as_text, now
from rq.worker import WorkerStatus

# One BLAS thread per worker process: the parallelism is the workers (one per core), and
# the solver's matrices are small, so BLAS threads would only contend. Set before numpy loads.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

# Imported here, in the parent, so that each forked horse starts with numpy, scipy and the
# solver already loaded instead of importing them for every chunk.
import worker.jobs  # noqa: E402
from worker import constants as c  # noqa: E402
from worker import patient, scheduler, trust  # noqa: E402
from worker.connection import connect_worker  # noqa: E402
from worker.fanout import make_queue  # noqa: E402
from worker.memory import read_memory  # noqa: E402
from worker.settings import Settings  # noqa: E402
from worker.storage import SynthesisStore  # noqa: E402
from worker.warmup import warm_solver  # noqa: E402

log = logging.getLogger(__name__)


class OvertimePenalty(BaseDeathPenalty):
    """rq's job timeout for a chunk run in a worker's thread: a timer that sets
    :data:`worker.jobs.OVERTIME`, which the chunk raises as rq's ``JobTimeoutException`` at
    its next cancel check (milliseconds apart)."""

    _timer: threading.Timer | None = None

    def setup_death_penalty(self) -> None:
        """Start the timer."""
        worker.jobs.OVERTIME.clear()
        if self._timeout > 0:
            message = f"Task exceeded maximum timeout value ({self._timeout} seconds)"
            self._timer = threading.Timer(self._timeout, worker.jobs.OVERTIME.start, (message,))
            self._timer.daemon = True
            self._timer.start()

    def cancel_death_penalty(self) -> None:
        """Stop the timer; a time run out is forgotten with its job."""
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        worker.jobs.OVERTIME.clear()


class SynthesisWorker(Worker):
    """rq's forking ``Worker``, hardened for a network: own jobs only, quick recovery.

    - It runs only the project's own job functions (:data:`worker.constants.JOB_FUNCTIONS`),
      and no job with a callback or a webhook (:mod:`worker.trust`): rq runs whatever
      importable function a job names and POSTs to whatever URL, so anyone who can write to
      Redis could otherwise run code, or make requests, here. Such a job fails with a logged
      error, unrun.
    - A started job's registry entry lives :data:`worker.constants.HEARTBEAT_GRACE` seconds
      past each heartbeat instead of rq's 60, so that a live worker's maintenance pass
      retries the job of a SIGKILLed worker within seconds. This is rq's own mechanism
      (``get_heartbeat_ttl``), with a shorter grace; no lease of our own is needed.
    - A heartbeat that fails because Redis blinked is logged, not fatal: the job goes on.
    - A worker that finds a live-looking registration of its own name (its own previous
      run, which crashed or lost Redis) takes the name over instead of refusing to start;
      the job that registration held is handed to rq's cleanup (retry) at once. Two live
      workers must therefore never share a name; the default name is unique per process.
    - The first SIGTERM (rq's warm shutdown) also tells the running horse, by ``SIGUSR1``,
      to finish its current start and give the rest of its chunk back, instead of running
      the whole chunk first.
    - rq's registry cleaning of a queue is locked for two maintenance intervals, not 15
      minutes, when a pass is cut short (:meth:`clean_registries`).
    - While it waits for a job with nothing queued, it is noted hungry, and running chunks
      split their remaining starts for it (:func:`worker.scheduler.note_idle`).
    - A chunk of a synthesis whose search is small (:attr:`inline_cells`) runs in a thread
      of the worker, not in a forked horse (:meth:`execute_inline`).
    - The maintenance pass, after rq's own (which retries the jobs of dead workers), repairs
      what a crash between two scheduler steps left (:func:`worker.scheduler.recover`: it
      also settles a chunk that rq's cleanup failed for good) and tops the chunk queue up.
    """

    nice: int = 0
    """Niceness added in a horse (``os.nice``): the solver yields the cores to the API and
    to the workers' own heartbeats, which then answer in milliseconds under any load."""

    memory_limit: int | None = None
    """Bytes of address space a horse may use (``RLIMIT_AS``); None: no limit. Past it, the
    job's allocation raises MemoryError, which fails the synthesis with the reason, instead
    of the kernel's OOM killer picking some process of the machine."""

    inline_cells: int = 0
    """A chunk whose synthesis' search has at most this many grid cells
    (:attr:`worker.storage.SynthesisMeta.cells`) runs in a thread (:meth:`execute_inline`);
    0: every job forks a horse."""

    _inline: threading.Thread | None = None
    """The thread running a chunk in the worker, while there is one."""

    @property
    def death_penalty_class(self) -> type[BaseDeathPenalty]:  # type: ignore[override]  # rq's is an attribute
        """rq's job timeout: SIGALRM in the main thread (a horse's, or the fork's monitor);
        for a chunk run in a thread (signals reach only the main thread), a timer that the
        chunk itself reads (:class:`OvertimePenalty`)."""
        if threading.current_thread() is threading.main_thread():
            return UnixSignalDeathPenalty
        return OvertimePenalty

    def main_work_horse(self, job: Job, queue: Queue) -> None:
        """rq's horse, under :attr:`memory_limit`."""
        if self.nice:
            os.nice(self.nice)
        if self.memory_limit is not None:
            resource.setrlimit(resource.RLIMIT_AS, (self.memory_limit, self.memory_limit))
        super().main_work_horse(job, queue)

    def get_heartbeat_ttl(self, job: Job) -> int:
        """Seconds until the next heartbeat is due, plus :data:`HEARTBEAT_GRACE`."""
        interval = self.job_monitoring_interval
        if job.timeout and job.timeout > 0:
            interval = min(job.timeout - self.current_job_working_time, interval)
        return int(interval) + c.HEARTBEAT_GRACE

    def maintain_heartbeats(self, job: Job) -> None:
        """rq's heartbeat, surviving a Redis blip (the entry expires if Redis stays away)."""
        try:
            super().maintain_heartbeats(job)
        except RedisError as exc:
            self.log.warning("Worker %s: heartbeat failed, job goes on: %s", self.name, exc)

    def dequeue_job_and_maintain_ttl(
        self, timeout: int | None, max_idle_time: int | None = None
    ) -> tuple[Job, Queue] | None:
        """rq's wait for a job, the worker noted hungry first if nothing is queued."""
        self._note_idle()
        return super().dequeue_job_and_maintain_ttl(timeout, max_idle_time)

    def _note_idle(self) -> None:
        try:
            scheduler.note_idle(self.connection, self.name, self.chunk_queue_name)
        except RedisError as exc:  # a missed note costs only a split
            self.log.warning("Worker %s: noting it idle failed: %s", self.name, exc)

    def execute_job(self, job: Job, queue: Queue) -> None:
        """Run one of our jobs; refuse anything else with a logged error."""
        worker.jobs.DEQUEUED_AT = time.time()  # a forked horse inherits it
        with contextlib.suppress(RedisError):  # the note expires anyway
            scheduler.no_longer_idle(self.connection, self.name)
        refused = trust.refusal(job)
        if refused is None:
            if self._runs_inline(job):
                self.execute_inline(job, queue)
            else:
                super().execute_job(job, queue)
            return
        reason = f"refused: {refused}"
        self.log.error("Worker %s: job %s %s", self.name, job.id, reason)
        trust.disarm(job)  # failing it below must call nothing it names
        job.retries_left = 0  # refused again on any retry
        self.prepare_execution(job)  # rq's failure handling cleans up an execution
        self.handle_job_failure(job, queue, exc_string=reason)
        self.set_state(WorkerStatus.IDLE)

    def _runs_inline(self, job: Job) -> bool:
        if not self.inline_cells or job.func_name != c.RUN_CHUNK or not job.args:
            return False
        try:
            cells = SynthesisStore(self.connection).cells(str(job.args[0]))
        except RedisError:  # the horse meets the same Redis and says so
            return False
        return 0 < cells <= self.inline_cells

    def execute_inline(self, job: Job, queue: Queue) -> None:
        """Run a small chunk as rq's ``SimpleWorker`` would, in a thread of this process.

        A fork of the warm worker (400 MB of pages) and the horse's first touches of them
        cost 10-15 ms, as much as a small synthesis' compute (``python
        bench/roundtrip_bench.py``). What the horse gave is kept:

        - Heartbeats: this thread renews them every ``job_monitoring_interval`` while the
          chunk runs, as rq's monitor of a horse does; a killed worker's chunk is retried
          elsewhere as a killed horse's is.
        - Priority: the chunk's thread runs at the horses' niceness (Linux nices threads one
          by one); the worker's heartbeats, and the API, keep theirs.
        - A stop-job command (a cancel) cannot kill a thread: the chunk stops at its next
          read of the canceled status, :data:`worker.constants.CANCEL_POLL_INTERVAL` at most
          (:meth:`kill_horse`). A warm shutdown hands the chunk's rest back, as in a horse.
        - Memory: no ``RLIMIT_AS`` (it would bind the whole worker), so only chunks of a
          known small search run here (:attr:`inline_cells`: a planar_4r start on 400
          locations, 2.3 M cells, peaked 65 MB above the warm worker); a bigger one forks
          under the limit.
        - A job's error is rq's failure of the job, as in a horse; the worker goes on. Its
          timeout is a timer that the chunk reads where it reads its cancel
          (:class:`OvertimePenalty`: every kernel call returns within milliseconds); a crash of the process, which a
          horse would have taken alone, takes the worker, and its chunk is retried elsewhere.
        """
        self.prepare_execution(job)
        thread = threading.Thread(
            target=self._perform_inline, args=(job, queue), name=f"job {job.id}", daemon=True
        )
        self._inline = thread
        job.started_at = now()
        try:
            thread.start()
            while thread.is_alive():
                thread.join(self.job_monitoring_interval)
                if thread.is_alive():
                    self.set_current_job_working_time((now() - job.started_at).total_seconds())
                    self.maintain_heartbeats(job)
        finally:
            self._inline = None
        self.set_current_job_working_time(0)
        worker.jobs.HAND_BACK.clear()  # a horse's flag died with it; this one must not stay
        self.set_state(WorkerStatus.IDLE)

    def _perform_inline(self, job: Job, queue: Queue) -> None:
        if self.nice:
            thread = threading.get_native_id()
            os.setpriority(os.PRIO_PROCESS, thread, os.getpriority(os.PRIO_PROCESS, thread) + self.nice)
        try:
            self.perform_job(job, queue)
        except Exception:  # rq's own handling failed (Redis lost): the job's heartbeat
            # expires with this thread, and rq's cleanup retries it, as for a lost horse.
            self.log.exception("Worker %s: job %s: its handling failed", self.name, job.id)

    def kill_horse(self, sig: signal.Signals = signal.SIGKILL) -> None:
        """rq's, for a horse; a chunk in a thread is left to stop at its canceled status.

        rq sends a stop-job command only for a canceled synthesis' chunk, and with no horse
        rq's own would ``killpg`` this worker's process group.
        """
        if self._inline is not None or not self.horse_pid:
            self.log.info("Worker %s: no horse to kill; the chunk stops at its flag", self.name)
            return
        super().kill_horse(sig)

    def register_birth(self) -> None:
        """Register, taking over a stale registration of the same name (see class notes)."""
        if self.connection.exists(self.key) and not self.connection.hexists(self.key, "death"):
            self.log.warning(
                "Worker %s: a previous worker of this name did not register its death "
                "(it was killed or lost Redis); taking its name over",
                self.name,
            )
            self._retire_previous()
            self.connection.delete(self.key)
        super().register_birth()  # type: ignore[no-untyped-call]  # unannotated in rq

    def _retire_previous(self) -> None:
        job_id = as_text(self.connection.hget(self.key, "current_job") or b"")
        if not job_id:  # it died between two jobs: nothing to hand over
            return
        for queue in self.queues:
            registry = queue.started_job_registry
            entries = {
                f"{jid}:{eid}": 1
                for jid, eid in registry.get_job_and_execution_ids(cleanup=False)
                if jid == job_id
            }
            if entries:
                # Scored in the past, the entry is expired to rq: its cleanup retries the
                # job if retries are left, else fails it and releases its dependents.
                self.connection.zadd(registry.key, entries, xx=True)
                registry.cleanup()

    def _install_signal_handlers(self) -> None:
        super()._install_signal_handlers()  # type: ignore[no-untyped-call]  # unannotated in rq
        # Installed before any fork, so a horse has it from its first instruction on (the
        # default action of SIGUSR1 would kill it).
        signal.signal(signal.SIGUSR1, worker.jobs.request_hand_back)

    def request_stop(self, signum: int, frame: FrameType | None) -> None:
        """Warm shutdown, and the running chunk hands its remaining starts back."""
        if self._inline is not None:
            worker.jobs.HAND_BACK.set()
        elif self.horse_pid:
            try:
                os.kill(self.horse_pid, signal.SIGUSR1)
            except ProcessLookupError:
                pass
        super().request_stop(signum, frame)  # type: ignore[no-untyped-call]  # unannotated in rq

    def clean_registries(self) -> None:
        """rq's registry cleaning, with its per-queue lock cut to two maintenance intervals.

        rq takes the lock for 899 s and deletes it after the pass; a pass cut short (Redis
        lost or killed mid-pass, the worker killed) left it for 15 minutes, and rq's cleanup
        of that queue's abandoned jobs with it: a chunk whose dequeue was lost with Redis then
        waited 15 minutes for its retry. A pass takes milliseconds, so a lock older than two
        intervals belongs to a pass that will never release it.
        """
        if self._store_was_full():
            self.last_cleaned_at = now()  # type: ignore[assignment]  # rq's mark of a pass
            return
        limit = 2 * self.maintenance_interval
        for queue in self.queues:
            if self.connection.ttl(queue.registry_cleaning_key) > limit:
                self.connection.expire(queue.registry_cleaning_key, limit)
        super().clean_registries()  # type: ignore[no-untyped-call]  # unannotated in rq

    def _store_was_full(self) -> bool:
        """Whether Redis is full now, or refused this worker a write lately.

        While Redis refuses writes, no worker can renew its heartbeats: rq's cleaning would
        take every running job for abandoned once the heartbeats expire, and retry it (a
        retry spent for nothing each time) or fail it. It waits until the heartbeats had
        time to be renewed after the store had room again.
        """
        grace = self.job_monitoring_interval + c.HEARTBEAT_GRACE
        full: bool = patient.seconds_since_refusal() < grace
        if not full:
            try:
                full = read_memory(self.connection).over(1.0)
            except RedisError:
                return False  # rq's cleaning meets the same error, and says so
        if full:
            self.log.warning(
                "Worker %s: Redis is or was just full; registry cleaning waits for the "
                "heartbeats to be renewed", self.name,
            )
        return full

    def run_maintenance_tasks(self) -> None:
        """rq's maintenance, then the scheduler's repairs and a top-up of the chunk queue."""
        super().run_maintenance_tasks()  # type: ignore[no-untyped-call]  # unannotated in rq
        self._note_idle()  # rq runs it only while the worker waits for a job
        try:
            scheduler.recover(self.connection, self.chunk_queue_name)
            scheduler.feed(self.connection, self.chunk_queue_name)
        except RedisError as exc:  # maintenance must never take the worker down
            self.log.warning("maintenance failed: %s", exc)
        except Exception:  # nor may a state no repair foresaw: the next pass tries again
            self.log.exception("maintenance failed")

    @property
    def chunk_queue_name(self) -> str:
        """The chunk queue (the last one listened to; the fan-in queue comes first)."""
        return str(self.queues[-1].name)

    def subscribe(self) -> None:
        """rq's command channel, with a 1 s instead of a 60 s poll of its pubsub thread.

        redis-py 8 joins that thread without a timeout on ``stop()``, and once rq has
        unsubscribed, the thread sleeps out its full poll: with rq's 60 s, a warm shutdown
        of an idle worker could hang for a minute.
        """
        self.log.info("Worker %s: subscribing to channel %s", self.name, self.pubsub_channel_name)
        self.pubsub = self.connection.pubsub()
        self.pubsub.subscribe(**{self.pubsub_channel_name: self.handle_payload})
        # rq declares the attribute by assigning None, so mypy types it None alone.
        self.pubsub_thread = self.pubsub.run_in_thread(  # type: ignore[assignment]
            sleep_time=c.PUBSUB_POLL_INTERVAL,
            daemon=True,
            exception_handler=self._pubsub_exception_handler,
        )


def default_worker_name() -> str:
    """A readable name unique per process run: ``<host>-<pid>-<random>``.

    The random part matters in containers, where a restarted container has the same host
    name and, often, the same pid as the run that crashed.
    """
    return f"{socket.gethostname()}-{os.getpid()}-{secrets.token_hex(3)}"


def build_worker(
    connection: Redis,
    *,
    queue_name: str,
    name: str | None = None,
    maintenance_interval: int,
    job_monitoring_interval: int,
    memory_limit_mb: int | None = None,
    nice: int = 0,
    inline_cells: int = 0,
) -> SynthesisWorker:
    """Configure a worker the way ``motionsynth worker`` runs it (tests build theirs here too).

    ``worker_ttl`` is derived so that an idle worker wakes from its blocking dequeue every
    ``maintenance_interval`` seconds (rq waits ``worker_ttl - 15`` s), which is what lets it
    retry jobs of a dead worker while nothing else is queued. The fan-in queue is listed
    first: rq takes from its queues in order, so a fan-in never waits behind chunks.
    """
    worker = SynthesisWorker(
        [
            make_queue(connection, scheduler.fanin_queue_name(queue_name)),
            make_queue(connection, queue_name),
        ],
        connection=connection,
        name=name or default_worker_name(),
        serializer=JSONSerializer,
        job_class=trust.TrustedJob,
        maintenance_interval=maintenance_interval,
        job_monitoring_interval=job_monitoring_interval,
        worker_ttl=maintenance_interval + 15,
    )
    worker.memory_limit = memory_limit_mb * 2**20 if memory_limit_mb else None
    worker.nice = nice
    worker.inline_cells = inline_cells
    return worker


def warm_solver_kernels() -> None:
    """Load the solver's compiled kernels and its lazy imports before taking jobs (every
    horse forks with them); the first worker after an install compiles them, and says so.

    scipy.optimize (the spatial starts' cone fit) costs 0.3 s to import: in a horse it was
    paid by every chunk, and a 256-start spatial_cc job on one worker took 18.1 s against
    6.5 s in one process (``python bench/service_bench.py --only speedup --chain spatial_cc``).
    """
    import scipy.optimize  # noqa: F401

    warm_solver()


def worker_command(args: argparse.Namespace) -> None:
    """Entry point of ``motionsynth worker``.

    It works until stopped by a signal (or, with ``--burst``, until the queue is empty).
    Losing Redis does not end it: rq's loop gives up on some connection errors, and then
    this loop builds a new worker under the same name after a backoff of 0.5 s doubling to
    :data:`worker.constants.RECONNECT_MAX_DELAY`, reset by a run that lasted a while.

    Parameters
    ----------
    args : argparse.Namespace
        ``burst`` (bool: quit when the queue is empty) and ``name`` (str or None).

    Raises
    ------
    SystemExit
        Status 2 when ``REDIS_URL`` is missing; 1 when a ``--burst`` worker cannot use Redis.
    """
    settings = Settings()
    if not settings.external_redis:
        print(
            "motionsynth worker: REDIS_URL is not set (e.g. REDIS_URL=redis://127.0.0.1:6379/0), "
            "nor REDIS_SENTINELS",
            file=sys.stderr,
        )
        raise SystemExit(2)
    warm_solver_kernels()
    burst = bool(getattr(args, "burst", False))
    name = getattr(args, "name", None) or default_worker_name()
    stop = threading.Event()
    # Writes refused by a full Redis wait for room; a failover is ridden out (connect_worker).
    connection = connect_worker(settings)
    delay = c.RECONNECT_MIN_DELAY
    try:
        while not stop.is_set():
            began = time.monotonic()
            worker = None
            try:
                worker = build_worker(
                    connection,
                    queue_name=settings.queue_name,
                    name=name,
                    maintenance_interval=settings.maintenance_interval,
                    job_monitoring_interval=settings.job_monitoring_interval,
                    memory_limit_mb=settings.worker_memory_mb,
                    nice=settings.worker_nice,
                    inline_cells=settings.inline_cells,
                )
                worker.work(burst=burst, logging_level="INFO")
                problem = "its loop ended"
            except RedisError as exc:
                # Never the URL: it may carry the Redis password.
                problem = f"Redis failed: {type(exc).__name__}: {exc}"
                if burst:
                    print(f"motionsynth worker: cannot use Redis: {problem}", file=sys.stderr)
                    raise SystemExit(1) from None
            if burst or (worker is not None and worker._shutdown_requested_date is not None):
                return
            # rq's handlers are still installed; until the next worker, a signal stops here.
            for sig in (signal.SIGTERM, signal.SIGINT):
                signal.signal(sig, lambda *_: stop.set())
            if time.monotonic() - began > c.RECONNECT_MAX_DELAY:
                delay = c.RECONNECT_MIN_DELAY
            log.error("worker %s: %s; starting again in %.1f s", name, problem, delay)
            stop.wait(delay)
            delay = min(2 * delay, c.RECONNECT_MAX_DELAY)
    finally:
        connection.close()
