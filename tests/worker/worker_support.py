"""Constants of the worker tests (importable, unlike conftest.py)."""

from __future__ import annotations

import os
from pathlib import Path

REDIS_URL = os.environ.get("MOTIONSYNTH_TEST_REDIS_URL_WORKER", "redis://127.0.0.1:6379/13")
"""Database 13 belongs to these tests: it is flushed before and after each test."""

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "planar_rr.json"
