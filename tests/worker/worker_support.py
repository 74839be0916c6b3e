"""Constants of the worker tests (importable, unlike conftest.py)."""

from __future__ import annotations

import os
from pathlib import Path

REDIS_URL = os.environ["MOTIONSYNTH_TEST_REDIS_URL"] + "/13"
"""Database 13 of the test run's own redis-server (tests/conftest.py): flushed before and
after each test."""

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "planar_rr.json"
