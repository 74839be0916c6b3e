"""Locations in other units: the paper's default length of 1 suits locations a few units
apart; far wider ones get a warning that names the fix, and the fix fits them as well as the
paper's units are fitted."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from solver.synthesis.multistart import solve
from solver.synthesis.schema import parse_synthesis
from solver.synthesis.task import WIDE_SPREAD_LENGTHS, prepare

ROOT = Path(__file__).resolve().parents[2]


def paper_4r(scale: float, **options: Any) -> dict[str, Any]:
    body = json.loads((ROOT / "examples" / "planar_4r.json").read_text())
    locations = [dict(loc, x=loc["x"] * scale, y=loc["y"] * scale) for loc in body["locations"]]
    return dict(body, locations=locations, starts=16, seed=0, options=options)


def wide_warnings(body: dict[str, Any]) -> list[str]:
    return [w for w in prepare(parse_synthesis(body)).warnings if "characteristic lengths" in w]


def test_locations_in_millimetres_warn_and_name_the_automatic_length() -> None:
    (warning,) = wide_warnings(paper_4r(1000.0))
    task = prepare(parse_synthesis(paper_4r(1000.0, characteristic_length="auto")))
    assert "spread 7e+03 characteristic lengths (1)" in warning
    assert f"'auto' ({task.length:.4g})" in warning and "'centred'" in warning


@pytest.mark.parametrize("scale, options", [
    (1.0, {}),  # the paper's task: spread 7
    (1000.0, {"characteristic_length": "auto"}),
    (1000.0, {"frame": "centred"}),
    (1000.0, {"characteristic_length": 1000.0}),
])
def test_locations_a_few_lengths_apart_do_not_warn(scale: float, options: dict[str, Any]) -> None:
    assert prepare(parse_synthesis(paper_4r(scale, **options))).spread <= WIDE_SPREAD_LENGTHS
    assert wide_warnings(paper_4r(scale, **options)) == []


def test_the_fix_the_warning_names_fits_millimetres_as_the_paper_fits_its_units() -> None:
    paper = solve(parse_synthesis(paper_4r(1.0)))["best"]["errors"]
    as_given = solve(parse_synthesis(paper_4r(1000.0)))["best"]["errors"]
    fixed = solve(parse_synthesis(paper_4r(1000.0, characteristic_length="auto")))["best"]["errors"]
    # Relative to the task's size, the fix fits positions and angles no worse than the
    # paper's units do; without it, both are several times worse.
    assert fixed["position_rms"] / 1000.0 <= paper["position_rms"]
    assert fixed["angle_rms_deg"] <= paper["angle_rms_deg"]
    assert as_given["position_rms"] / 1000.0 > 2 * paper["position_rms"]
    assert as_given["angle_rms_deg"] > 2 * paper["angle_rms_deg"]
