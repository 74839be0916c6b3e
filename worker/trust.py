"""What a job from Redis may make a worker do: run our job functions, and nothing else.

rq imports and calls whatever a job's hash names: its function, and its success, failure
and stopped callbacks; it POSTs to its webhooks. Whoever can write to Redis writes those
hashes, so a job naming ``os.system`` as its failure callback, or a webhook on an internal
address, would run code or make requests from the workers' network. motionsynth sets no
callbacks and no webhooks on its jobs, so any job that has one is not ours: it is refused,
unrun, before anything of it runs (:meth:`worker.main.SynthesisWorker.execute_job`).

:class:`TrustedJob`, the job class of every queue and worker here, is the second line: rq
also reads callbacks outside ``execute_job`` (a failure callback when it cleans up an
abandoned job, a stopped callback on a stop command), and there it resolves no name and
sends no webhook that is not ours.
"""

from __future__ import annotations

import logging
from typing import Any

from rq.job import Job

from worker import constants as c

log = logging.getLogger(__name__)

OWN_CALLBACKS: frozenset[str] = frozenset()
"""Callback names a job of ours may carry: none (the scheduler does that work itself)."""

CALLBACK_KINDS = ("success", "failure", "stopped")
"""rq's three callbacks; each is stored as ``<kind>_callback_name`` in the job's hash."""


def refusal(job: Job) -> str | None:
    """Why ``job`` must not run, or None when all it names is ours.

    Parameters
    ----------
    job : rq.job.Job
        A job as fetched from Redis (nothing of it has been imported or called).

    Returns
    -------
    str or None
        Every reason, joined: a function that is not one of
        :data:`worker.constants.JOB_FUNCTIONS`, a callback not in :data:`OWN_CALLBACKS`, a
        webhook (none is ours).
    """
    reasons = []
    try:
        func_name = job.func_name
    except Exception:  # data that does not even decode
        func_name = "<undecodable>"
    if func_name not in c.JOB_FUNCTIONS:
        reasons.append(f"{func_name!r} is not a motionsynth job function")
    for kind in CALLBACK_KINDS:
        name = getattr(job, f"_{kind}_callback_name", None)
        if name and name not in OWN_CALLBACKS:
            reasons.append(f"its {kind} callback {name!r} is not ours")
    webhooks = getattr(job, "webhooks", None) or []
    if webhooks:
        # Never the URL: it is the attacker's, and logs are read by people and tools.
        reasons.append(f"it carries {len(webhooks)} webhook(s), and no job of ours does")
    return "; ".join(reasons) or None


def disarm(job: Job) -> None:
    """Drop the callbacks and webhooks of a refused job, so that failing it calls nothing."""
    for kind in CALLBACK_KINDS:
        setattr(job, f"_{kind}_callback_name", None)
        setattr(job, f"_{kind}_callback", None)
    job.webhooks = []


class TrustedJob(Job):
    """rq's job, which resolves no callback and sends no webhook that is not ours.

    rq resolves callbacks lazily through these properties wherever it runs them (the
    worker's success and failure handling, the started registry's cleanup of abandoned
    jobs, the stop command), so a foreign name is caught here whatever the path.
    """

    def _own_callback(self, kind: str) -> Any:
        name = getattr(self, f"_{kind}_callback_name", None)
        if name and name not in OWN_CALLBACKS:
            log.error("job %s: %s callback %r refused: not ours", self.id, kind, name)
            return None
        return getattr(super(), f"{kind}_callback")

    @property
    def success_callback(self) -> Any:
        """rq's success callback, None unless it is one of :data:`OWN_CALLBACKS`."""
        return self._own_callback("success")

    @property
    def failure_callback(self) -> Any:
        """rq's failure callback, None unless it is one of :data:`OWN_CALLBACKS`."""
        return self._own_callback("failure")

    @property
    def stopped_callback(self) -> Any:
        """rq's stopped callback, None unless it is one of :data:`OWN_CALLBACKS`."""
        return self._own_callback("stopped")

    def send_webhooks(self, status: Any, *, exc_string: str | None = None) -> None:
        """Send nothing: no job of ours has a webhook, so any is someone else's."""
        if self.webhooks:
            log.error("job %s: %d webhook(s) refused: not ours", self.id, len(self.webhooks))
