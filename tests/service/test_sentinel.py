"""Redis that fails over: a master, a replica and three sentinels; the master is SIGKILLed.

The API and two workers find Redis through the sentinels (``REDIS_SENTINELS``). While
syntheses run the master is killed; the sentinels promote the replica, the clients follow
it, and every accepted synthesis finishes. All processes are the test's own, on free
loopback ports in temporary directories, with a short ``down-after-milliseconds``.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
from redis import Redis
from stack_support import FINAL

from service.processes import LocalService, free_port, spawn, stop, wait_until

MASTER_NAME = "motionsynth-test"

SETTINGS = {
    "job_monitoring_interval": 1,
    "maintenance_interval": 2,
    "chunk_size": 4,
    "redis_sentinel_master": MASTER_NAME,
    "redis_timeout": 2.0,
    "redis_min_replica_acks": 1,
}


@dataclass
class SentinelGroup:
    """A master, a replica and three sentinels watching them."""

    workdir: Path
    executable: str
    processes: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)
    ports: dict[str, int] = field(default_factory=dict)
    argv: dict[str, list[str]] = field(default_factory=dict)

    def _redis(self, name: str, *extra: str) -> None:
        port = free_port()
        directory = self.workdir / name
        directory.mkdir()
        argv = [self.executable, "--port", str(port), "--bind", "127.0.0.1",
                "--dir", str(directory), "--save", "", "--appendonly", "yes",
                "--logfile", str(directory / "redis.log"), *extra]  # fmt: skip
        self.processes[name] = spawn(argv, stdout=subprocess.DEVNULL)
        self.ports[name] = port
        self.argv[name] = argv
        with Redis(port=port) as redis:
            wait_until(redis.ping, 30, name, alive=self.processes[name])

    def _sentinel(self, name: str) -> None:
        port = free_port()
        directory = self.workdir / name
        directory.mkdir()
        config = directory / "sentinel.conf"  # a sentinel rewrites its own configuration
        config.write_text(
            f"port {port}\nbind 127.0.0.1\ndir {directory}\n"
            f"logfile {directory / 'sentinel.log'}\n"
            f"sentinel monitor {MASTER_NAME} 127.0.0.1 {self.ports['master']} 2\n"
            f"sentinel down-after-milliseconds {MASTER_NAME} 1000\n"
            f"sentinel failover-timeout {MASTER_NAME} 10000\n"
            f"sentinel parallel-syncs {MASTER_NAME} 1\n"
        )
        self.processes[name] = spawn([self.executable, str(config), "--sentinel"],
                                     stdout=subprocess.DEVNULL)
        self.ports[name] = port
        with Redis(port=port) as sentinel:
            wait_until(lambda: sentinel.execute_command("SENTINEL", "MASTERS"), 30, name,
                       alive=self.processes[name])

    def start(self) -> None:
        self._redis("master")
        self._redis("replica", "--replicaof", "127.0.0.1", str(self.ports["master"]))
        with Redis(port=self.ports["replica"]) as replica:
            wait_until(
                lambda: replica.info("replication").get("master_link_status") == "up", 30,
                "the replica to sync",
            )
        for k in (1, 2, 3):
            self._sentinel(f"sentinel-{k}")
        # Each sentinel has found the replica and the other sentinels: a failover can start.
        for k in (1, 2, 3):
            with Redis(port=self.ports[f"sentinel-{k}"]) as sentinel:
                wait_until(
                    lambda s=sentinel: int(self._master_info(s)["num-other-sentinels"]) == 2
                    and int(self._master_info(s)["num-slaves"]) == 1,
                    60, "the sentinels to know each other and the replica",
                )

    @staticmethod
    def _master_info(sentinel: Redis) -> dict[str, Any]:
        info: dict[str, Any] = sentinel.sentinel_master(MASTER_NAME)
        return info

    @property
    def sentinels(self) -> str:
        return ",".join(f"127.0.0.1:{self.ports[f'sentinel-{k}']}" for k in (1, 2, 3))

    def master_port(self) -> int:
        with Redis(port=self.ports["sentinel-1"]) as sentinel:
            _, port = sentinel.sentinel_get_master_addr_by_name(MASTER_NAME)
        return int(port)

    def restart(self, name: str) -> None:
        """Start a killed server again, with its data (the sentinels make it a replica)."""
        self.processes[name] = spawn(self.argv[name], stdout=subprocess.DEVNULL)

    def replicas_of(self, name: str) -> int:
        with Redis(port=self.ports[name]) as redis:
            return int(redis.info("replication")["connected_slaves"])

    def stop(self) -> None:
        for name, process in self.processes.items():
            stop(process, name)


def _final(client: httpx.Client, synthesis_id: str, timeout: float = 300) -> dict[str, Any]:
    """The synthesis once final; a 503 while the clients follow the new master is retried."""

    def view() -> dict[str, Any] | None:
        response = client.get(f"/v1/syntheses/{synthesis_id}")
        if response.status_code == 503:
            return None
        body: dict[str, Any] = response.raise_for_status().json()
        return body if body["status"] in FINAL else None

    return wait_until(view, timeout, f"synthesis {synthesis_id} to end", interval=0.2)


@pytest.fixture
def sentinel_group(tmp_path: Path) -> Iterator[SentinelGroup]:
    executable = shutil.which("redis-server")
    if executable is None:
        pytest.skip("needs redis-server on PATH")
    group = SentinelGroup(tmp_path / "redis", executable)
    group.workdir.mkdir()
    try:
        group.start()
        yield group
    finally:
        group.stop()


def test_the_master_sigkilled_the_replica_is_promoted_and_every_synthesis_finishes(
    sentinel_group: SentinelGroup, tmp_path: Path, paper_body: dict[str, Any]
) -> None:
    group = sentinel_group
    master_url = f"redis://127.0.0.1:{group.ports['master']}/0"
    settings = {**SETTINGS, "redis_sentinels": group.sentinels}
    body = dict(paper_body, starts=128)
    with (
        LocalService(master_url, workers=2, log_dir=tmp_path, settings=settings) as service,
        httpx.Client(base_url=service.base_url, timeout=60) as client,
    ):
        ids = []
        for seed in range(4):
            accepted = client.post("/v1/syntheses", json=dict(body, seed=seed))
            assert accepted.status_code == 202, accepted.text
            ids.append(accepted.json()["id"])
        wait_until(
            lambda: client.get(f"/v1/syntheses/{ids[0]}").json()["progress"]["done"] > 0,
            60, "the first starts",
        )
        group.processes["master"].kill()  # SIGKILL
        group.processes["master"].wait()
        killed_at = time.monotonic()
        wait_until(lambda: group.master_port() == group.ports["replica"], 60,
                   "the sentinels to promote the replica")
        promoted_after = time.monotonic() - killed_at

        for sid in ids:
            final = _final(client, sid)
            assert final["status"] == "finished", (final, service.log("worker-1")[-3000:])
            assert final["progress"]["done"] == 128
        # The promoted master has no replica: a submission is not acknowledged by one, so it
        # is refused (it could be lost), until the old master is back as a replica.
        alone = client.post("/v1/syntheses", json=dict(body, starts=8))
        assert alone.status_code == 503 and alone.headers["retry-after"], alone.text
        group.restart("master")
        wait_until(lambda: group.replicas_of("replica") == 1, 90, "the old master to replicate")
        after = wait_until(
            lambda: (r := client.post("/v1/syntheses", json=dict(body, starts=8))).status_code
            == 202 and r, 30, "a submission acknowledged by the new replica",
        )
        assert _final(client, after.json()["id"])["status"] == "finished"
    assert promoted_after < 60
