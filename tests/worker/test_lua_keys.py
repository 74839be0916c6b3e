"""The Lua scripts name only keys they were given, and a synthesis' keys share a hash tag.

A script that builds a key name from a prefix and a value (``prefix .. 'syn:' .. id``)
cannot declare it to Redis, which Redis Cluster requires; a synthesis' keys in different
slots could not meet in one script there. Both are checked on the scripts' text and on the
keys a real submission writes.
"""

from __future__ import annotations

import re
from typing import Any

import pytest
from redis import Redis

from solver.synthesis.schema import parse_synthesis
from worker import fanout, scheduler, storage

SCRIPTS = {
    f"{module.__name__}.{name}": text
    for module in (storage, scheduler)
    for name, text in vars(module).items()
    if name.endswith("_LUA")
}

# The first argument of redis.call: KEYS[n], or a local holding one of them.
CALL = re.compile(r"redis\.call\('(\w+)',\s*([^,)]+)")
KEY_LOCALS = re.compile(r"local\s+(?:(\w+),\s*)?(\w+)\s*=\s*(?:KEYS\[|rings\[|syntheses\[)")


def test_there_are_scripts_to_check() -> None:
    assert len(SCRIPTS) >= 10, sorted(SCRIPTS)


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_a_script_names_only_keys_it_was_given(name: str) -> None:
    text = SCRIPTS[name]
    given = {"keys[1]", "keys[2]", "keys[3]"}
    for match in KEY_LOCALS.finditer(text):
        given |= {g for g in match.groups() if g}
    for command, first in CALL.findall(text):
        first = first.strip()
        if command == "PUBLISH":  # a channel, not a key
            continue
        assert first.startswith("KEYS[") or first in given or first.startswith("ring"), (
            f"{name}: {command} on {first!r}, not a key passed in KEYS"
        )
    assert not re.search(r"\.\.\s*'[^']*:", text), f"{name} builds a key name"


def test_every_key_of_a_synthesis_shares_its_hash_tag(
    redis_conn: Redis, paper_body: dict[str, Any]
) -> None:
    request = parse_synthesis(dict(paper_body, starts=4))
    meta = fanout.submit(
        redis_conn, request.model_dump(mode="json"), request, fanout.FarmOptions(chunk_size=2)
    )
    mine = [k.decode() for k in redis_conn.scan_iter(match=f"*{meta.id}*") if b"rq:" not in k]
    assert len(mine) >= 3, mine
    assert {re.search(r"\{([^}]*)\}", k).group(1) for k in mine} == {meta.id}  # type: ignore[union-attr]
