"""Real ``motionsynth worker`` processes: SIGKILL, restart under the same name, foreign jobs.

Recovery after a SIGKILL is rq's own: a started job's registry entry outlives the worker's
last heartbeat by ``HEARTBEAT_GRACE`` seconds, then any live worker's maintenance retries it.
The tests shorten the heartbeat and maintenance intervals through settings, as an operator
could, so that they take seconds.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import pytest
from redis import Redis
from worker_support import EXAMPLE, worker_process

from service.processes import child_pids, kill_tree, motionsynth_argv, wait_until
from solver.synthesis.multistart import solve
from solver.synthesis.schema import parse_synthesis
from worker import constants as c
from worker import fanout
from worker.storage import SynthesisStore

RECOVERY_LIMIT = 60.0
"""Seconds within which a SIGKILLed worker's chunk must be running again elsewhere."""


def _submit(redis_conn: Redis, body: dict[str, Any], chunk_size: int) -> str:
    request = parse_synthesis(body)
    options = fanout.FarmOptions(chunk_size=chunk_size, chunk_retries=2)
    return fanout.submit(redis_conn, request.model_dump(mode="json"), request, options).id


def _kill_mid_chunk(store: SynthesisStore, sid: str, victim: subprocess.Popen[bytes]) -> float:
    """Wait until the victim runs chunk 0 and has recorded a start of it, then SIGKILL it
    (worker and horse: the machine dies). Returns the time of the kill."""
    wait_until(
        lambda: store.chunks(sid)[0].state == c.CHUNK_RUNNING
        and store.done_indices(sid) & set(store.chunks(sid)[0].starts),
        timeout=120,
        what="the victim to be in the middle of chunk 0",
        alive=victim,
        interval=0.01,
    )
    kill_tree(victim.pid)
    killed_at = time.monotonic()
    victim.wait()
    return killed_at


def test_worker_without_redis_url_exits_2() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("REDIS_URL", "MOTIONSYNTH_REDIS_URL")}
    done = subprocess.run(
        motionsynth_argv("worker", "--burst"), env=env, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2
    assert "REDIS_URL" in done.stderr


@pytest.mark.parametrize("cut_short_pass", [False, True], ids=["", "cleaning-lock-left"])
def test_a_sigkilled_workers_chunk_is_retried_elsewhere_within_60_s(
    redis_conn: Redis, paper_body: dict[str, Any], cut_short_pass: bool
) -> None:
    # Two big chunks: the victim takes chunk 0 and dies in its middle. Closed-chain starts
    # (tens of ms each, written as they end) leave the middle long enough to be seen.
    body = dict(paper_body, chain="planar_4r", starts=64)
    store = SynthesisStore(redis_conn)
    with worker_process("victim") as victim:
        sid = _submit(redis_conn, body, chunk_size=32)
        killed_at = _kill_mid_chunk(store, sid, victim)
    taken = store.chunks(sid)[0]
    assert taken.state == c.CHUNK_RUNNING and taken.workers == ["victim"]
    if cut_short_pass:
        # The victim also died inside a registry-cleaning pass of the chunk queue, as rq
        # takes its lock (for 899 s), so the lock was never released. A Redis kill -9 in
        # mid-pass leaves the same; the fault test of tests/service hit it now and then.
        from rq import Queue

        lock = Queue(c.DEFAULT_QUEUE_NAME, connection=redis_conn).registry_cleaning_key
        assert redis_conn.set(lock, 1, nx=True, ex=899)
    with worker_process("survivor"):
        wait_until(
            lambda: store.chunks(sid)[0].workers == ["victim", "survivor"],
            timeout=RECOVERY_LIMIT,
            what="the survivor to take over chunk 0",
        )
        recovered = time.monotonic() - killed_at
        print(f"\nchunk of the SIGKILLed worker running again {recovered:.1f} s after the kill")
        wait_until(
            lambda: store.status(sid) in c.TERMINAL_STATUSES,
            timeout=120,
            what="the survivor to finish the synthesis",
        )
    assert recovered < RECOVERY_LIMIT
    snap = store.snapshot(sid)
    assert snap.meta.status == c.STATUS_FINISHED, snap.meta.error
    result = snap.result
    assert result is not None
    # Every start once, and the same best as an uninterrupted run of the same request.
    assert sorted(t["index"] for t in result["traces"]) == list(range(64))
    assert result["starts"]["total"] == 64
    alone = solve(parse_synthesis(body))
    assert result["best"]["objective"] == pytest.approx(alone["best"]["objective"], rel=1e-9)
    # Field by field: a design holds lists (pivots), and pytest 9's approx refuses a dict
    # whose values are not numbers.
    design, alone_design = result["best"]["design"], alone["best"]["design"]
    assert design.keys() == alone_design.keys()
    for field, value in alone_design.items():
        assert design[field] == pytest.approx(value), field


def test_a_worker_restarted_under_its_own_name_takes_over_at_once(
    redis_conn: Redis, paper_body: dict[str, Any], tmp_path: Path
) -> None:
    """rq refuses a name whose registration looks alive (a crashed worker's, for about a
    minute, or one restored with Redis' AOF); a restarted container reuses its name."""
    body = dict(paper_body, chain="planar_4r", starts=32)
    store = SynthesisStore(redis_conn)
    with worker_process("w1") as first:
        sid = _submit(redis_conn, body, chunk_size=32)
        killed_at = _kill_mid_chunk(store, sid, first)
    log = tmp_path / "w1.log"
    with worker_process("w1", log=log) as again:
        wait_until(
            lambda: store.status(sid) in c.TERMINAL_STATUSES,
            timeout=120,
            what="the restarted worker to finish the synthesis",
            alive=again,
        )
        taken_over = time.monotonic() - killed_at
        assert again.poll() is None
    text = log.read_text()
    assert "taking its name over" in text and "There exists an active worker" not in text
    assert store.status(sid) == c.STATUS_FINISHED
    assert store.chunks(sid)[0].workers == ["w1", "w1"]
    # No waiting for the heartbeat to expire: the old registration's job is retried at once.
    assert taken_over < c.HEARTBEAT_GRACE + 30


def test_an_idle_worker_restarted_under_its_own_name_takes_over_and_works(
    redis_conn: Redis, paper_body: dict[str, Any], tmp_path: Path
) -> None:
    """The stale registration of a worker that died between jobs names no current job."""
    from rq import Worker

    def registered() -> bool:
        return "idle" in {w.name for w in Worker.all(connection=redis_conn)}

    with worker_process("idle") as first:
        wait_until(registered, 60, "the worker to register", alive=first)
        kill_tree(first.pid)
        first.wait()
    assert not redis_conn.hexists("rq:worker:idle", "current_job")
    log = tmp_path / "idle.log"
    store = SynthesisStore(redis_conn)
    with worker_process("idle", log=log) as again:
        sid = _submit(redis_conn, dict(paper_body, starts=4), chunk_size=4)
        wait_until(
            lambda: store.status(sid) in c.TERMINAL_STATUSES,
            timeout=120,
            what="the restarted worker to finish the synthesis",
            alive=again,
        )
    assert "taking its name over" in log.read_text()
    assert store.status(sid) == c.STATUS_FINISHED


def test_a_worker_runs_only_the_projects_job_functions(redis_conn: Redis, tmp_path: Path) -> None:
    """Anyone who can write to Redis can enqueue any importable function; it must not run."""
    target = tmp_path / "made-by-a-foreign-job"
    queue = fanout.make_queue(redis_conn, c.DEFAULT_QUEUE_NAME)
    job = queue.enqueue("os.mkdir", str(target))
    log = tmp_path / "worker.log"
    with worker_process("guard", log=log):
        wait_until(
            lambda: job.get_status(refresh=True) == "failed",
            timeout=60,
            what="the foreign job to be refused",
        )
    assert not target.exists()
    assert "'os.mkdir' is not a motionsynth job function" in log.read_text()


def test_a_job_over_the_memory_limit_fails_its_synthesis_once(
    redis_conn: Redis, paper_body: dict[str, Any], tmp_path: Path
) -> None:
    """A closed chain's refined search on 1000 locations needs more than 1500 MB of address
    space (200 locations ran in 800 MB); without the limit the kernel's OOM killer would pick
    a process on a big enough request, and rq retry the job."""
    locations = [dict(loc, x=loc["x"] + 0.01 * k) for k in range(100) for loc in
                 paper_body["locations"]]
    body = dict(paper_body, chain="planar_4r", locations=locations, starts=1,
                options={"grid": 4096, "max_iterations": 1})
    store = SynthesisStore(redis_conn)
    log = tmp_path / "worker.log"
    with worker_process("small", log=log, MOTIONSYNTH_WORKER_MEMORY_MB="1500") as worker:
        sid = _submit(redis_conn, body, chunk_size=1)
        wait_until(lambda: store.status(sid) in c.TERMINAL_STATUSES, 120, "the end", alive=worker)
        assert worker.poll() is None
    meta = store.meta(sid)
    assert meta.status == c.STATUS_FAILED
    assert meta.error is not None and "more memory than a worker may use" in meta.error
    assert store.chunks(sid)[0].attempts == 1


def test_an_idle_worker_gets_half_of_a_running_chunk(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    """One chunk of 32 closed-chain starts (half a second of work) and two workers: the
    running chunk splits for the waiting worker (and splits again as workers run dry), so
    both work on it. A split must hand over at least SPLIT_MIN_SECONDS of work."""
    from rq import Worker

    body = dict(paper_body, chain="planar_4r", starts=32)
    store = SynthesisStore(redis_conn)
    with worker_process("w1"), worker_process("w2"):
        wait_until(
            lambda: {w.name for w in Worker.all(connection=redis_conn)} >= {"w1", "w2"},
            60,
            "both workers to register",
        )
        sid = _submit(redis_conn, body, chunk_size=32)
        wait_until(lambda: store.status(sid) in c.TERMINAL_STATUSES, 180, "the synthesis to end")
    snap = store.snapshot(sid)
    assert snap.meta.status == c.STATUS_FINISHED, snap.meta.error
    assert len(snap.chunks) >= 2
    assert {r.worker for r in snap.chunks} == {"w1", "w2"}
    # The chunks partition the starts, and the result is the one process' result.
    held = sorted(i for r in snap.chunks for i in r.starts)
    assert held == list(range(32))
    result = snap.result
    assert result is not None
    assert sorted(t["index"] for t in result["traces"]) == list(range(32))
    alone = solve(parse_synthesis(body))
    assert result["best"]["objective"] == pytest.approx(alone["best"]["objective"], rel=1e-9)


def _niceness(pid: int) -> int:
    return _niceness_of(Path(f"/proc/{pid}/stat"))


def _niceness_of(stat: Path) -> int:
    return int(stat.read_text().rpartition(")")[2].split()[16])  # field 19, after the name


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads niceness from /proc")
@pytest.mark.parametrize("inline_cells", ["1048576", "0"], ids=["in-a-thread", "forked"])
def test_a_workers_jobs_run_at_its_niceness_and_the_worker_at_its_own(
    redis_conn: Redis, inline_cells: str
) -> None:
    """A small chunk runs in a thread of the worker, niced on its own; with
    ``MOTIONSYNTH_INLINE_CELLS=0`` (or a big search) it forks a niced horse."""
    store = SynthesisStore(redis_conn)
    # 256 planar 4R starts: seconds of work, so the job is still running when looked at.
    body = json.loads((EXAMPLE.parent / "planar_4r.json").read_text()) | {"starts": 256}
    env = {"MOTIONSYNTH_WORKER_NICE": "7", "MOTIONSYNTH_INLINE_CELLS": inline_cells}
    with worker_process("nice", **env) as process:
        sid = _submit(redis_conn, body, chunk_size=256)
        wait_until(lambda: store.chunks(sid)[0].state == c.CHUNK_RUNNING, 120,
                   "the chunk to run", alive=process, interval=0.01)
        own = _niceness(os.getpid())
        threads = {int(t.name): _niceness_of(t / "stat") for t in Path(f"/proc/{process.pid}/task").iterdir()}
        assert threads[process.pid] == own  # the main thread's heartbeats keep their priority
        if inline_cells == "0":
            (horse,) = child_pids(process.pid)
            assert _niceness(horse) == own + 7
            assert set(threads.values()) == {own}
        else:
            assert child_pids(process.pid) == []
            # The chunk's thread (and its job timer, started from it); rq's pubsub thread not.
            assert set(threads.values()) == {own, own + 7}
        store.cancel(sid)


def test_a_canceled_chunk_in_a_thread_stops_and_its_worker_goes_on(redis_conn: Redis) -> None:
    """rq's stop-job command kills a horse's process group; a chunk that runs in a thread
    of its worker has none (rq's kill would take the worker's own group), so it stops at
    the canceled status, and the worker takes the next job."""
    store = SynthesisStore(redis_conn)
    body = json.loads((EXAMPLE.parent / "planar_4r.json").read_text()) | {"starts": 256}
    with worker_process("canceled") as process:
        sid = _submit(redis_conn, body, chunk_size=256)
        wait_until(lambda: store.done_indices(sid), 120, "the chunk to record a start",
                   alive=process, interval=0.01)
        assert child_pids(process.pid) == []  # it runs in the worker
        fanout.cancel(redis_conn, sid, c.DEFAULT_QUEUE_NAME)
        from rq import Worker

        wait_until(lambda: all(w.get_current_job_id() is None for w in Worker.all(connection=redis_conn)),
                   10, "the chunk to stop", alive=process)
        stopped_at = len(store.done_indices(sid))
        small = json.loads(EXAMPLE.read_text()) | {"starts": 2}
        after = _submit(redis_conn, small, chunk_size=2)
        wait_until(lambda: store.status(after) in c.TERMINAL_STATUSES, 60, "the next synthesis",
                   alive=process)
        assert process.poll() is None
    assert store.status(sid) == c.STATUS_CANCELED
    assert stopped_at < 256
    assert store.status(after) == c.STATUS_FINISHED


def test_a_chunk_in_a_thread_past_its_job_timeout_fails_and_its_worker_goes_on(
    redis_conn: Redis,
) -> None:
    """rq's timeout of a job run in a thread is a timer that the chunk reads (SIGALRM
    reaches only the main thread): the chunk fails as a timed-out horse's would."""
    store = SynthesisStore(redis_conn)
    body = json.loads((EXAMPLE.parent / "planar_4r.json").read_text()) | {"starts": 1024}
    request = parse_synthesis(body)
    options = fanout.FarmOptions(chunk_size=1024, chunk_retries=0, job_timeout=1)
    with worker_process("timed") as process:
        sid = fanout.submit(redis_conn, request.model_dump(mode="json"), request, options).id
        wait_until(lambda: store.status(sid) in c.TERMINAL_STATUSES, 60, "the synthesis to end",
                   alive=process)
        assert process.poll() is None
        meta = store.meta(sid)
        small = json.loads(EXAMPLE.read_text()) | {"starts": 2}
        after = _submit(redis_conn, small, chunk_size=2)
        wait_until(lambda: store.status(after) in c.TERMINAL_STATUSES, 60, "the next synthesis",
                   alive=process)
    assert meta.status == c.STATUS_FAILED
    assert meta.error is not None and "timeout" in meta.error.lower(), meta.error
    assert 0 < len(store.done_indices(sid)) < 1024
    assert store.status(after) == c.STATUS_FINISHED


def test_a_worker_stopped_mid_chunk_in_a_thread_hands_the_rest_back(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    """A warm shutdown (SIGTERM) of a worker whose chunk runs in a thread: the chunk ends
    its current start and gives the rest back, as a horse does on its SIGUSR1; the worker
    exits 0 at once, and another one finishes the synthesis with every start once."""
    body = dict(paper_body, chain="planar_4r", starts=64)
    store = SynthesisStore(redis_conn)
    with worker_process("leaving") as leaving:
        sid = _submit(redis_conn, body, chunk_size=64)
        wait_until(lambda: store.done_indices(sid), 120, "a start to be recorded",
                   alive=leaving, interval=0.01)
        assert child_pids(leaving.pid) == []
        leaving.send_signal(signal.SIGTERM)
        assert leaving.wait(timeout=30) == 0
    handed = store.chunks(sid)[0]
    assert handed.state == c.CHUNK_FINISHED and 1 <= len(handed.starts) < 64
    with worker_process("staying"):
        wait_until(lambda: store.status(sid) in c.TERMINAL_STATUSES, 120, "the synthesis to end")
    snap = store.snapshot(sid)
    assert snap.meta.status == c.STATUS_FINISHED, snap.meta.error
    assert sorted(i for r in snap.chunks for i in r.starts) == list(range(64))
    result = snap.result
    assert result is not None
    assert sorted(t["index"] for t in result["traces"]) == list(range(64))
    alone = solve(parse_synthesis(body))
    assert result["best"]["objective"] == pytest.approx(alone["best"]["objective"], rel=1e-9)
