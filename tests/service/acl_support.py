"""docker-compose.yml's Redis, outside Docker: deploy/redis/start.sh renders the shipped
users (deploy/redis/users.acl) from secret files and starts the suite's ``redis-server``."""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from redis import Redis

from service.processes import free_port, spawn, stop, wait_until

ROOT = Path(__file__).resolve().parents[2]
START = ROOT / "deploy" / "redis" / "start.sh"
USERS = ROOT / "deploy" / "redis" / "users.acl"


@dataclass
class AclRedis:
    """A running redis-server under the shipped users, with their passwords' files."""

    port: int
    secrets: Path
    passwords: dict[str, str]
    rendered: Path

    def url(self, user: str, with_password: bool = False) -> str:
        password = f":{self.passwords[user]}" if with_password else ""
        return f"redis://{user}{password}@127.0.0.1:{self.port}/0"

    def client(self, user: str) -> Redis:
        return Redis.from_url(self.url(user, with_password=True))

    def role_env(self, user: str) -> dict[str, str]:
        """What compose gives a service: a URL naming the user, the password in a file."""
        return {
            "REDIS_URL": self.url(user),
            "REDIS_PASSWORD_FILE": str(self.secrets / f"redis_{user}_password"),
        }


@contextmanager
def acl_redis_server(work: Path) -> Iterator[AclRedis]:
    """Start it in ``work`` (secrets, rendered ACL, data); stop it on exit."""
    if shutil.which("redis-server") is None:
        raise RuntimeError("needs redis-server on PATH")
    secret_dir = work / "secrets"
    secret_dir.mkdir()
    passwords = {user: secrets.token_hex(16) for user in ("api", "worker")}
    for user, password in passwords.items():
        (secret_dir / f"redis_{user}_password").write_text(password + "\n")  # as echo leaves it
    port = free_port()
    env = {"PATH": os.environ["PATH"], "SECRETS_DIR": str(secret_dir),
           "ACL_TEMPLATE": str(USERS), "ACL_FILE": str(work / "users.acl")}
    process = spawn(
        ["sh", str(START), "--port", str(port), "--bind", "127.0.0.1", "--dir", str(work),
         "--save", "", "--appendonly", "no",
         # Redis refuses DEBUG and MODULE to everyone by default; enabled here, so that only
         # the ACL stands in their way and the tests see whether it does.
         "--enable-debug-command", "yes", "--enable-module-command", "yes"],
        env=env, stdout=subprocess.DEVNULL,
    )  # fmt: skip
    health = Redis(port=port, username="healthcheck", password="anything")
    try:
        wait_until(health.ping, 30, "redis-server under the shipped ACL", alive=process)
        yield AclRedis(port, secret_dir, passwords, work / "users.acl")
    finally:
        health.close()
        stop(process, "redis-server")
