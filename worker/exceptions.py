"""Exceptions of the worker layer (one module, rq's ``exceptions.py`` style)."""

from __future__ import annotations


class WorkerLayerError(Exception):
    """Base class of the errors raised by :mod:`worker`."""


class NoSuchSynthesis(WorkerLayerError):
    """No synthesis with this id is stored (never created, or its TTL expired)."""

    def __init__(self, synthesis_id: str) -> None:
        super().__init__(f"no synthesis with id {synthesis_id!r}")
        self.synthesis_id = synthesis_id


class AlreadyFinal(WorkerLayerError):
    """The synthesis reached a final status that an operation (cancel) cannot change."""

    def __init__(self, synthesis_id: str, status: str) -> None:
        super().__init__(f"synthesis {synthesis_id!r} is already {status}")
        self.synthesis_id = synthesis_id
        self.status = status


class QuotaExceeded(WorkerLayerError):
    """The owner already has as many queued or running syntheses as it may."""

    def __init__(self, limit: int) -> None:
        super().__init__(
            f"this API key already has {limit} queued or running syntheses, the most allowed; "
            "retry when one has finished"
        )
        self.limit = limit


class AlreadyClaimed(WorkerLayerError):
    """An ``Idempotency-Key`` already names a stored synthesis: nothing new was stored.

    ``digest`` is the hash of the body that the first request stored under the key.
    """

    def __init__(self, synthesis_id: str, digest: str) -> None:
        super().__init__(f"this Idempotency-Key already names synthesis {synthesis_id!r}")
        self.synthesis_id = synthesis_id
        self.digest = digest


class StoreFull(WorkerLayerError):
    """Redis' used memory is above the share of ``maxmemory`` that admits new work."""

    def __init__(self, fraction: float, threshold: float) -> None:
        super().__init__(
            f"the job store is {fraction:.0%} full, over the {threshold:.0%} that admits new "
            "syntheses; retry later"
        )
        self.fraction = fraction
        self.threshold = threshold


class ReplicationShortfall(WorkerLayerError):
    """A submission was stored on the master, but fewer replicas than required hold it."""

    def __init__(self, acked: int, required: int, timeout: float) -> None:
        super().__init__(
            f"the job store confirmed this submission on {acked} of the {required} replicas "
            f"required within {timeout:g} s; it may run, or be lost if Redis fails over now: "
            "retry it with the same Idempotency-Key"
        )
        self.acked = acked
        self.required = required
