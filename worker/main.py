"""``motionsynth worker``: a forking rq worker on the synthesis queue, JSON serializer.

Start as many as there are cores, on as many machines as reach the same ``REDIS_URL``: every
synthesis is split into chunk jobs, so one big job spreads over all of them.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import socket
import sys
from types import FrameType

from redis import Redis, RedisError
from rq import Worker
from rq.serializers import JSONSerializer

# One BLAS thread per worker process: the parallelism is the workers (one per core), and
# the solver's matrices are small, so BLAS threads would only contend. Set before numpy loads.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")

# Imported here, in the parent, so that each forked horse starts with numpy, scipy and the
# solver already loaded instead of importing them for every chunk.
import worker.jobs  # noqa: E402, F401
from worker import constants as c  # noqa: E402
from worker import scheduler  # noqa: E402
from worker.fanout import make_queue  # noqa: E402
from worker.reaper import reap  # noqa: E402
from worker.storage import SynthesisStore  # noqa: E402

log = logging.getLogger(__name__)


class SynthesisWorker(Worker):
    """rq's forking ``Worker``: graceful stops hand work back, maintenance repairs and feeds.

    - The first SIGTERM (rq's warm shutdown) also tells the running horse, by ``SIGUSR1``,
      to finish its current start and give the rest of its chunk back, instead of running
      the whole chunk first.
    - The maintenance pass requeues jobs whose lease lapsed (:mod:`worker.reaper`), repairs
      what a crash between two scheduler steps left (:func:`worker.scheduler.recover`) and
      tops the chunk queue up.

    Parameters
    ----------
    lease_grace : float
        Seconds a started job may go without a lease before it counts as abandoned.
    *args, **kwargs
        As for :class:`rq.Worker`.
    """

    def __init__(self, *args: object, lease_grace: float, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.lease_grace = lease_grace

    def _install_signal_handlers(self) -> None:
        super()._install_signal_handlers()  # type: ignore[no-untyped-call]
        # Installed before any fork, so a horse has it from its first instruction on (the
        # default action of SIGUSR1 would kill it).
        signal.signal(signal.SIGUSR1, worker.jobs.request_hand_back)

    def request_stop(self, signum: int, frame: FrameType | None) -> None:
        """Warm shutdown, and the running chunk hands its remaining starts back."""
        if self.horse_pid:
            try:
                os.kill(self.horse_pid, signal.SIGUSR1)
            except ProcessLookupError:
                pass
        super().request_stop(signum, frame)  # type: ignore[no-untyped-call]

    def subscribe(self) -> None:
        """rq's command channel, with a 1 s instead of a 60 s poll of its pubsub thread.

        redis-py 8 joins that thread without a timeout on ``stop()``, and once rq has
        unsubscribed, the thread sleeps out its full poll: with rq's 60 s, a warm shutdown
        of an idle worker could hang for a minute.
        """
        self.log.info("Worker %s: subscribing to channel %s", self.name, self.pubsub_channel_name)
        self.pubsub = self.connection.pubsub()
        self.pubsub.subscribe(**{self.pubsub_channel_name: self.handle_payload})
        self.pubsub_thread = self.pubsub.run_in_thread(  # type: ignore[assignment]
            sleep_time=c.PUBSUB_POLL_INTERVAL,
            daemon=True,
            exception_handler=self._pubsub_exception_handler,
        )

    def run_maintenance_tasks(self) -> None:
        """rq's maintenance, then the lease reaper on each queue."""
        super().run_maintenance_tasks()  # type: ignore[no-untyped-call]
        store = SynthesisStore(self.connection)
        try:
            for queue in self.queues:
                reap(queue, store, self.lease_grace, owner=self.name)
            scheduler.recover(self.connection, self.chunk_queue_name)
            scheduler.feed(self.connection, self.chunk_queue_name)
        except RedisError as exc:  # maintenance must never take the worker down
            self.log.warning("maintenance failed: %s", exc)

    @property
    def chunk_queue_name(self) -> str:
        """The chunk queue (the last one listened to; the fan-in queue comes first)."""
        return str(self.queues[-1].name)


def default_worker_name() -> str:
    """A readable name that is unique per live process: ``<host>-<pid>``."""
    return f"{socket.gethostname()}-{os.getpid()}"


def build_worker(
    connection: Redis,
    *,
    queue_name: str,
    name: str | None = None,
    lease_ttl: int,
    maintenance_interval: int,
    job_monitoring_interval: int,
) -> SynthesisWorker:
    """Configure a worker the way ``motionsynth worker`` runs it (tests build theirs here too).

    ``worker_ttl`` is derived so that an idle worker wakes from its blocking dequeue every
    ``maintenance_interval`` seconds (rq waits ``worker_ttl - 15`` s), which is what lets it
    reap jobs of a dead worker while nothing else is queued. The fan-in queue is listed
    first: rq takes from its queues in order, so a fan-in never waits behind chunks.
    """
    return SynthesisWorker(
        [
            make_queue(connection, scheduler.fanin_queue_name(queue_name)),
            make_queue(connection, queue_name),
        ],
        connection=connection,
        name=name or default_worker_name(),
        serializer=JSONSerializer,
        maintenance_interval=maintenance_interval,
        job_monitoring_interval=job_monitoring_interval,
        worker_ttl=maintenance_interval + 15,
        lease_grace=float(lease_ttl),
    )


def worker_command(args: argparse.Namespace) -> None:
    """Entry point of ``motionsynth worker``.

    Parameters
    ----------
    args : argparse.Namespace
        ``burst`` (bool: quit when the queue is empty) and ``name`` (str or None).

    Raises
    ------
    SystemExit
        Status 2 when ``REDIS_URL`` is missing, 1 when Redis cannot be used.
    """
    # The shared settings class lives with the service (one class for both, by design); it
    # imports no FastAPI, so the worker stays light.
    from service.config import Settings

    settings = Settings()
    if not settings.redis_url:
        print(
            "motionsynth worker: REDIS_URL is not set (e.g. REDIS_URL=redis://127.0.0.1:6379/0)",
            file=sys.stderr,
        )
        raise SystemExit(2)
    connection = Redis.from_url(settings.redis_url)
    try:
        worker = build_worker(
            connection,
            queue_name=settings.queue_name,
            name=getattr(args, "name", None),
            lease_ttl=settings.lease_ttl,
            maintenance_interval=settings.maintenance_interval,
            job_monitoring_interval=settings.job_monitoring_interval,
        )
        worker.work(burst=bool(getattr(args, "burst", False)), logging_level="INFO")
    except RedisError as exc:
        print(
            f"motionsynth worker: cannot use Redis at {settings.redis_url}: {exc}", file=sys.stderr
        )
        raise SystemExit(1) from None
    finally:
        connection.close()
