"""schemathesis against the live service: every check, no failure, at least 500 cases.

The service runs as deployed (real Redis, two real workers, API keys on) with limits low
enough that a generated synthesis is small; the cap on starts times locations is the product
of the per-field caps the schema states, and the one on grid cells allows every open chain's
largest grid.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from redis import Redis
from stack_support import REDIS_URL

from service.processes import LocalService

SCHEMATHESIS_REDIS_URL = REDIS_URL.rsplit("/", 1)[0] + "/10"
"""Database 10 of the test run's own redis-server, flushed before and after."""

KEY = "schemathesis-key-1"
MAX_STARTS, MAX_LOCATIONS = 32, 6  # 32 and 200 are the request defaults, so they must fit
LIMITS = {
    "api_keys": f"{KEY},another-key",
    "max_starts": MAX_STARTS,
    "max_locations": MAX_LOCATIONS,
    "max_iterations": 200,
    "max_start_locations": 2 * MAX_STARTS * MAX_LOCATIONS,  # starts plus as many guesses
    "max_grid_cells": 2**20 * MAX_LOCATIONS,  # the solver's 2^19-point grid, twice
    "max_synthesis_seconds": 20,
    "job_timeout": 30,
    "max_body_bytes": 100_000,
    "chunk_size": 8,
}
CONFIG = Path(__file__).with_name("schemathesis.toml")

EXCLUDED_CHECKS = ("positive_data_acceptance", "use_after_free")
"""The two checks off, with reasons; every other one runs.

- positive_data_acceptance sends bodies that JSON Schema calls valid and expects them
  accepted; some rules cannot be written in JSON Schema, and the service answers 422 for
  them by contract: a location names exactly one rotation format, a direction is not zero, a
  4x4 matrix is rigid, a closed chain can be assembled, five locations are distinct.
- use_after_free expects 404 after a DELETE; here DELETE cancels, and the canceled synthesis
  stays readable (status "canceled", its finished starts) until its TTL: the HTTP contract.
"""
MIN_CASES = 500


@pytest.mark.slow
def test_schemathesis_finds_no_failure(tmp_path: Path) -> None:
    executable = shutil.which("schemathesis") or str(Path(sys.executable).with_name("schemathesis"))
    with Redis.from_url(SCHEMATHESIS_REDIS_URL) as redis:
        redis.flushdb()
    try:
        with LocalService(
            SCHEMATHESIS_REDIS_URL, workers=2, log_dir=tmp_path, settings=LIMITS
        ) as service:
            run = subprocess.run(
                [
                    executable,
                    "--config-file", str(CONFIG),
                    "--no-color",
                    "run", f"{service.base_url}/openapi.json",
                    "--checks", "all",
                    "--exclude-checks", ",".join(EXCLUDED_CHECKS),
                    "--header", f"X-API-Key: {KEY}",
                    "--max-examples", "30",
                    "--seed", "1",
                    "--generation-database", "none",
                    "--request-timeout", "30",
                    "--workers", "1",
                ],
                capture_output=True,
                text=True,
                timeout=1200,
            )
            api_log = service.log("api")
    finally:
        with Redis.from_url(SCHEMATHESIS_REDIS_URL) as redis:
            redis.flushdb()
    summary = run.stdout[run.stdout.rfind("SUMMARY"):]
    print(summary)
    cases = re.search(r"(\d+) generated", summary)
    assert cases is not None, run.stdout[-3000:] + run.stderr[-3000:]
    assert int(cases.group(1)) >= MIN_CASES, summary
    assert run.returncode == 0, run.stdout[-20000:]
    assert "Traceback" not in api_log, api_log[-5000:]
