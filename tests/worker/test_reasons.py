"""Failure reasons name no address, command or key (issue 21, item 5): the probe's stored
reason was ``OutOfMemoryError: Command # 5 (EXPIRE motionsynth:syn:...:starts 604800)``."""

from __future__ import annotations

import pytest
from redis.exceptions import ConnectionError as RedisConnectionError
from redis.exceptions import OutOfMemoryError, ResponseError, TimeoutError

from worker.reasons import describe, public, scrub

SID = "0123456789abcdef0123456789abcdef"

LEAKS = ("127.0.0.1", "6391", "10.0.0.5", "redis:6379", "EXPIRE", "604800", "motionsynth:",
         "rq:", "s3cret", "::1")


@pytest.mark.parametrize(
    "exc",
    [
        OutOfMemoryError(
            f"Command # 5 (EXPIRE motionsynth:syn:{SID}:starts 604800) of pipeline caused "
            "error: OOM command not allowed when used memory > 'maxmemory'."
        ),
        TimeoutError("Timeout reading from 127.0.0.1:6391"),
        RedisConnectionError("Error 111 connecting to redis:6379. Connection refused."),
        ResponseError("WRONGTYPE Operation against a key holding the wrong kind of value"),
    ],
)
def test_a_redis_error_is_named_by_its_class_alone(exc: Exception) -> None:
    reason = describe(exc)
    assert reason == f"the job store (Redis) failed ({type(exc).__name__})"


@pytest.mark.parametrize(
    "text",
    [
        f"KeyError: 'motionsynth:syn:{SID}:chunks'",
        "OSError: cannot reach 10.0.0.5:6379 (redis://:s3cret@10.0.0.5:6379/0)",
        "RuntimeError: [::1]:6391 went away while reading rq:job:x",
        "Error: Command # 2 (HSET motionsynth:syn:x:starts 3 {}) failed",
    ],
)
def test_any_other_message_is_scrubbed(text: str) -> None:
    scrubbed = scrub(text)
    for leak in LEAKS:
        assert leak not in scrubbed, (leak, scrubbed)


def test_the_solvers_own_reasons_stay_readable() -> None:
    reason = describe(ValueError("location 3: the quaternion's norm 1.2 is over 1e-2 from 1"))
    assert reason == "ValueError: location 3: the quaternion's norm 1.2 is over 1e-2 from 1"
    kept = "chunk 3 (starts 0-7) gave up after 2 attempt(s) (last on worker-1): at 10:30"
    assert public(kept) == kept
    assert public(None) is None


def test_a_view_returns_a_stored_reason_scrubbed() -> None:
    """Reasons stored before the scrubbing, or by a path that did not scrub, are scrubbed on
    the way out too."""
    from service.schemas import SynthesisSummary
    from worker.storage import SynthesisMeta

    raw = f"fan-in failed: Timeout reading from 127.0.0.1:6391 on motionsynth:syn:{SID}"
    meta = SynthesisMeta(
        id=SID, status="failed", created_at="2026-01-01T00:00:00+00:00", started_at=None,
        finished_at=None, total=1, n_chunks=1, chunk_size=1, error=raw, ttl=60,
        chain="planar_rr",
    )
    summary = SynthesisSummary.from_meta(meta)
    assert summary.error is not None and "fan-in failed" in summary.error
    for leak in LEAKS:
        assert leak not in summary.error
