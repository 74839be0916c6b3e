"""docker-compose.yml, checked beyond parsing: safe by default (issue 21, item 6).

Without a Docker engine, each property is checked where it can be: the file's structure,
and its pieces run for real where they are programs of ours (the Redis start script and
users, the healthchecks' commands, the settings the API reads from compose's environment).
What only an engine shows (that compose starts, mounts and limits as written) is listed in
the README's compose notes.
"""

from __future__ import annotations

import re
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import pytest
import yaml
from acl_support import USERS, AclRedis, acl_redis_server

from service.processes import API_COMMAND, WORKER_COMMAND, free_port, spawn, stop, wait_until
from worker import constants as c

ROOT = Path(__file__).resolve().parents[2]
TEXT = (ROOT / "docker-compose.yml").read_text()

LONGEST_EXAMPLE_CHUNK_S = 75.9
"""The longest chunk the shipped examples produce (planar_4r, 8 starts, one core of a loaded
machine, load average 5), measured with ``python bench/chunk_bench.py``."""

APP = ("api", "worker")


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    spec: dict[str, Any] = yaml.safe_load(TEXT)
    return spec


def _default(value: str) -> str:
    """A compose value with each ``${NAME:-default}`` replaced by its default."""
    return re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", value)


def _bytes(size: str) -> int:
    number, unit = re.fullmatch(r"(\d+)\s*([kmg]?)b?", size.lower()).groups()  # type: ignore[union-attr]
    return int(number) * 1024 ** " kmg".index(unit or " ")


def test_services(compose: dict[str, Any]) -> None:
    assert set(compose["services"]) == {"redis", "api", "worker"}


def test_redis_is_durable_and_never_evicts(compose: dict[str, Any]) -> None:
    command = compose["services"]["redis"]["command"]
    assert command[:2] == ["sh", "/usr/local/etc/redis/start.sh"]
    flags = dict(zip(command[2::2], command[3::2], strict=True))
    assert flags["--appendonly"] == "yes" and flags["--appendfsync"] == "everysec"
    assert flags["--maxmemory-policy"] == "noeviction"
    assert _bytes(_default(flags["--maxmemory"])) > 0  # noeviction refuses only with one


def test_no_secret_is_in_an_environment_value_or_a_command_line(compose: dict[str, Any]) -> None:
    """The Redis password was on redis-server's command line and in REDIS_URL."""
    assert "PASSWORD}" not in TEXT and "--requirepass" not in TEXT
    assert "MOTIONSYNTH_API_KEYS:" not in TEXT  # keys only through their file
    for name, service in compose["services"].items():
        for variable, value in (service.get("environment") or {}).items():
            if variable.endswith("_FILE"):
                secret = Path(value).name
                assert value == f"/run/secrets/{secret}", (name, variable)
                assert secret in service["secrets"], (name, variable)
        for secret in service.get("secrets", []):
            assert compose["secrets"][secret]["file"] == f"./secrets/{secret}"
    for name in APP:
        url = urlsplit(compose["services"][name]["environment"]["REDIS_URL"])
        assert url.password is None and url.username == name  # the user, never its password


def test_each_app_service_is_its_own_redis_user(compose: dict[str, Any]) -> None:
    users = {line.split()[1]: line for line in USERS.read_text().splitlines() if line.startswith("user ")}
    assert set(users) == {"default", "healthcheck", "api", "worker"}
    assert " off " in users["default"] + " "
    for name in APP:
        assert compose["services"][name]["secrets"][0] == f"redis_{name}_password"
        rule = users[name]
        assert "-@admin" in rule and "-@dangerous" in rule and "~*" not in rule and "&*" not in rule
    redis = compose["services"]["redis"]
    mounts = {m.split(":")[0]: m.split(":")[1] for m in redis["volumes"] if m.startswith("./")}
    assert mounts == {"./deploy/redis/start.sh": "/usr/local/etc/redis/start.sh",
                      "./deploy/redis/users.acl": "/usr/local/etc/redis/users.acl"}
    for path in mounts:
        assert (ROOT / path).is_file()
    assert set(redis["secrets"]) == {"redis_api_password", "redis_worker_password"}


def test_keys_are_required_unless_open_mode_is_chosen(
    compose: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The API's own check, on compose's environment: no keys and MOTIONSYNTH_OPEN's
    default refuse to start; a key, or an explicit open mode, start."""
    from service.auth import AccessModeError, check_access_mode
    from worker.settings import Settings

    environment = compose["services"]["api"]["environment"]
    assert environment["MOTIONSYNTH_OPEN"] == "${MOTIONSYNTH_OPEN:-0}"
    keys = tmp_path / "api_keys"
    password = tmp_path / "redis_api_password"
    password.write_text("pw\n")

    def settings(open_mode: str | None = None) -> Settings:
        for variable, value in environment.items():
            value = _default(value).replace("/run/secrets/api_keys", str(keys))
            monkeypatch.setenv(variable, value.replace("/run/secrets/redis_api_password", str(password)))
        if open_mode is not None:
            monkeypatch.setenv("MOTIONSYNTH_OPEN", open_mode)
        return Settings()

    keys.write_text("")
    with pytest.raises(AccessModeError, match="requires API keys"):
        check_access_mode(settings())
    check_access_mode(settings("1"))  # open, by the operator's choice
    keys.write_text("key-one\nkey-two\n")
    chosen = settings()
    check_access_mode(chosen)
    assert [k.get_secret_value() for k in chosen.api_keys] == ["key-one", "key-two"]
    assert chosen.redis_url == "redis://api:pw@redis:6379/0"
    with pytest.raises(AccessModeError):
        check_access_mode(settings("1"))  # keys and open mode contradict each other


@pytest.fixture(scope="module")
def acl_redis(tmp_path_factory: pytest.TempPathFactory) -> Iterator[AclRedis]:
    with acl_redis_server(tmp_path_factory.mktemp("compose-redis")) as server:
        yield server


def _redis_healthcheck(compose: dict[str, Any], port: int) -> int:
    kind, script = compose["services"]["redis"]["healthcheck"]["test"]
    assert kind == "CMD-SHELL"
    # The very command, pointed at this port (inside the container it is the default one).
    return subprocess.run(["sh", "-c", script.replace("redis-cli", f"redis-cli -p {port}", 1)],
                          capture_output=True, timeout=30).returncode


@pytest.mark.stack
def test_the_redis_healthcheck_fails_on_error_replies(
    compose: dict[str, Any], acl_redis: AclRedis, tmp_path: Path
) -> None:
    """``redis-cli ping`` exits 0 on NOAUTH; the healthcheck must not."""
    assert _redis_healthcheck(compose, acl_redis.port) == 0
    port = free_port()
    other = spawn(["redis-server", "--port", str(port), "--bind", "127.0.0.1", "--save", "",
                   "--dir", str(tmp_path), "--requirepass", "not-the-healthchecks"],
                  stdout=subprocess.DEVNULL)
    try:
        probe = ["redis-cli", "-p", str(port), "ping"]
        wait_until(lambda: b"NOAUTH" in subprocess.run(probe, capture_output=True).stdout, 30, "redis")
        assert subprocess.run(probe, capture_output=True).returncode == 0  # the old check passed
        assert _redis_healthcheck(compose, port) != 0
    finally:
        stop(other, "redis-server")
    assert _redis_healthcheck(compose, free_port()) != 0  # nothing listening


def test_api_and_worker_run_the_commands_the_tests_run(compose: dict[str, Any]) -> None:
    api, worker = compose["services"]["api"], compose["services"]["worker"]
    assert api["command"] == ["motionsynth", *API_COMMAND, "--host", "0.0.0.0", "--port", "8000"]
    assert worker["command"] == ["motionsynth", *WORKER_COMMAND]
    for service in (api, worker):
        assert service["depends_on"] == {"redis": {"condition": "service_healthy"}}
    assert "/readyz" in " ".join(api["healthcheck"]["test"])
    # The worker's healthcheck is a module of ours, tested with a real worker in
    # tests/worker/test_health.py.
    assert worker["healthcheck"]["test"] == ["CMD", "python", "-m", "worker.health"]


def test_every_service_is_limited_and_its_logs_rotate(compose: dict[str, Any]) -> None:
    for name, service in compose["services"].items():
        limits = service["deploy"]["resources"]["limits"]
        assert float(limits["cpus"]) > 0 and int(limits["pids"]) > 0, name
        assert _bytes(_default(limits["memory"])) >= 256 * 2**20, name
        logging = service["logging"]
        assert logging["driver"] == "json-file", name
        assert _bytes(logging["options"]["max-size"]) <= 100 * 2**20, name
        assert 1 <= int(logging["options"]["max-file"]) <= 10, name
        assert service["restart"] == "unless-stopped", name
    redis = compose["services"]["redis"]
    flags = dict(zip(redis["command"][2::2], redis["command"][3::2], strict=True))
    # Room above maxmemory for the AOF rewrite's fork.
    assert _bytes(_default(redis["deploy"]["resources"]["limits"]["memory"])) > _bytes(
        _default(flags["--maxmemory"])
    )
    worker = compose["services"]["worker"]
    assert _bytes(worker["deploy"]["resources"]["limits"]["memory"]) >= 4096 * 2**20  # the job's cap
    for name in APP:
        assert compose["services"][name]["cap_drop"] == ["ALL"]
        assert "no-new-privileges:true" in compose["services"][name]["security_opt"]


def test_images_and_dependencies_are_pinned(compose: dict[str, Any]) -> None:
    assert re.fullmatch(r"redis:\d+\.\d+\.\d+-alpine", compose["services"]["redis"]["image"])
    version = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M)[1]  # type: ignore[index]
    for name in APP:
        assert compose["services"][name]["image"] == f"motionsynth:{version}"
    dockerfile = (ROOT / "Dockerfile").read_text()
    (base,) = [line.split()[1] for line in dockerfile.splitlines() if line.startswith("FROM ")]
    assert re.fullmatch(r"python:\d+\.\d+\.\d+-slim-\w+", base), base
    installs = [line for line in dockerfile.splitlines() if "pip install" in line]
    assert installs and all("-c constraints.txt" in line for line in installs)
    assert any(line.startswith("COPY ") and "constraints.txt" in line for line in dockerfile.splitlines())


def test_the_constraints_pin_every_dependency_within_its_range() -> None:
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version, line  # every line an exact pin
            pins[canonicalize_name(name)] = version
    pyproject = (ROOT / "pyproject.toml").read_text()
    block = re.search(r"^dependencies = \[(.*?)^\]", pyproject, re.M | re.S)[1]  # type: ignore[index]
    test = re.search(r"^test = \[(.*?)^\]", pyproject, re.M | re.S)[1]  # type: ignore[index]
    declared = re.findall(r'^\s*"([^"]+)"', block + test, re.M)
    assert len(declared) >= 15
    for text in declared:
        requirement = Requirement(text)
        version = pins.get(canonicalize_name(requirement.name))
        assert version is not None, f"{requirement.name} is not in constraints.txt"
        assert requirement.specifier.contains(version, prereleases=True), (text, version)


def test_redis_is_not_published(compose: dict[str, Any]) -> None:
    assert "ports" not in compose["services"]["redis"]


def test_worker_can_be_scaled(compose: dict[str, Any]) -> None:
    worker = compose["services"]["worker"]
    assert "container_name" not in worker and "ports" not in worker


def test_the_image_is_buildable_from_the_repository(compose: dict[str, Any]) -> None:
    for name in APP:
        assert compose["services"][name]["build"] == "."
    dockerfile = (ROOT / "Dockerfile").read_text()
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


def test_the_commands_in_the_header_make_every_secret(compose: dict[str, Any]) -> None:
    """The setup the file's header tells an operator creates each secret file it needs."""
    made = set(re.findall(r"> (secrets/\w+)", TEXT))
    assert made == {f"secrets/{name}" for name in compose["secrets"]}
    assert "chmod 700 secrets" in TEXT
