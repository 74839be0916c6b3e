"""docker-compose.yml: valid, with the services, commands and healthchecks the design asks."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from service.processes import API_COMMAND, WORKER_COMMAND
from worker import constants as c

ROOT = Path(__file__).resolve().parents[2]

LONGEST_EXAMPLE_CHUNK_S = 75.9
"""The longest chunk the shipped examples produce (planar_4r, 8 starts, one core of a loaded
machine, load average 5), measured with ``python bench/chunk_bench.py``."""

PASSWORD = "${REDIS_PASSWORD:?set REDIS_PASSWORD}"
"""How compose passes the Redis password: from the environment, required."""


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    spec: dict[str, Any] = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    return spec


def test_services(compose: dict[str, Any]) -> None:
    assert set(compose["services"]) == {"redis", "api", "worker"}


def test_redis_is_durable_and_never_evicts(compose: dict[str, Any]) -> None:
    redis = compose["services"]["redis"]
    command = redis["command"]
    flags = dict(zip(command[1::2], command[2::2], strict=True))
    assert command[0] == "redis-server"
    assert flags == {
        "--appendonly": "yes",
        "--appendfsync": "everysec",
        "--maxmemory": "${REDIS_MAXMEMORY:-1gb}",  # noeviction refuses only with a maxmemory
        "--maxmemory-policy": "noeviction",
        "--requirepass": PASSWORD,
    }
    assert redis["healthcheck"]["test"] == ["CMD", "redis-cli", "ping"]
    assert redis["environment"]["REDISCLI_AUTH"] == PASSWORD


def test_redis_is_not_published_and_its_password_is_required(compose: dict[str, Any]) -> None:
    assert "ports" not in compose["services"]["redis"]
    assert PASSWORD.endswith(":?set REDIS_PASSWORD}")  # compose refuses to start without one


def test_api_and_worker_run_the_commands_the_tests_run(compose: dict[str, Any]) -> None:
    api, worker = compose["services"]["api"], compose["services"]["worker"]
    assert api["command"] == ["motionsynth", *API_COMMAND, "--host", "0.0.0.0", "--port", "8000"]
    assert worker["command"] == ["motionsynth", *WORKER_COMMAND]
    for service in (api, worker):
        assert service["environment"]["REDIS_URL"] == f"redis://:{PASSWORD}@redis:6379/0"
        assert service["depends_on"] == {"redis": {"condition": "service_healthy"}}
    assert "/readyz" in " ".join(api["healthcheck"]["test"])


def test_worker_can_be_scaled(compose: dict[str, Any]) -> None:
    worker = compose["services"]["worker"]
    assert "container_name" not in worker and "ports" not in worker


def test_the_image_is_buildable_from_the_repository(compose: dict[str, Any]) -> None:
    for name in ("api", "worker"):
        assert compose["services"][name]["build"] == "."
    dockerfile = (ROOT / "Dockerfile").read_text()
    assert "pip install" in dockerfile
    # The last USER instruction, which the services run as, is not root.
    users = [line.split()[1] for line in dockerfile.splitlines() if line.startswith("USER ")]
    assert users and users[-1] not in ("root", "0")


def _seconds(duration: str) -> float:
    units = {"s": 1, "m": 60, "h": 3600}
    return float(duration[:-1]) * units[duration[-1]]


def test_grace_period_and_job_timeout_fit_the_longest_chunk(compose: dict[str, Any]) -> None:
    # A stopping worker hands back all but its current start; the grace period still lets a
    # whole chunk finish on a loaded core, and the job timeout kills only a runaway chunk.
    grace = _seconds(compose["services"]["worker"]["stop_grace_period"])
    timeout = c.DEFAULT_JOB_TIMEOUT
    assert 2 * LONGEST_EXAMPLE_CHUNK_S <= grace < timeout
    assert timeout >= 10 * LONGEST_EXAMPLE_CHUNK_S
    assert "MOTIONSYNTH_JOB_TIMEOUT" not in compose["services"]["worker"]["environment"]


def test_the_api_takes_its_keys_from_the_environment(compose: dict[str, Any]) -> None:
    api = compose["services"]["api"]
    assert api["environment"]["MOTIONSYNTH_API_KEYS"] == "${MOTIONSYNTH_API_KEYS:-}"
