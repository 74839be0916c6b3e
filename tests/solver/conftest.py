from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def paper() -> dict:
    """The paper's planar task and reported designs (the reference data, copied into tests/data and examples)."""
    return json.loads((ROOT / "tests" / "data" / "larochelle2003_planar.json").read_text())


@pytest.fixture(scope="session")
def examples() -> Path:
    return ROOT / "examples"
