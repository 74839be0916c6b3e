"""The fan-in's transmission angles, placed at three crank angles, against the dyad placed at
every sample (the definition), and whole fan-in reports with either (issue 23)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solver.chains import CHAINS
from solver.synthesis import defects, report
from solver.synthesis.multistart import prepare, run_start, summarize
from solver.synthesis.schema import parse_synthesis
from tests.solver.test_defects import _planar_dyad, _spherical_dyad

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def placed_angles(man: Any, joints: np.ndarray) -> np.ndarray | None:
    """The transmission angle (S,) with the driving dyad placed at each crank sample: ``A``
    the crank's moving joint at ``theta`` (phi = 0), ``B`` and ``C`` the follower's moving
    and fixed joints at one pose, the corner at ``B`` of ``ABC``."""
    chain = man.chain
    fam = chain.family.as_rotary()
    if fam is None:  # no joint places (spatial, sliders)
        return None
    p1, p2 = man.params[:chain.n_dyad], man.params[chain.n_dyad:]
    x = np.zeros((len(joints) + 1, 2))
    x[1:, 0] = joints[:, 0]
    D1, _ = chain.dyad.manifold(p1).evaluate(x)
    D2, _ = chain.dyad.manifold(p2).evaluate(x[:1])
    _, A = fam.joint_places(p1, D1)
    _, B = fam.joint_places(p2, D1[:1])
    C, B2 = fam.joint_places(p2, D2)
    cos = fam.corner_cos(fam.side(A[:1], B), fam.side(C, B2), fam.side(A[1:], C[:1]))
    closes = np.abs(cos) <= 1.0 + defects.CLOSURE_SLACK
    return np.degrees(np.arccos(np.clip(cos[closes], -1.0, 1.0))) if closes.any() else None


def placed_range(man: Any, joints: np.ndarray) -> dict[str, float] | None:
    """The least and greatest of :func:`placed_angles`."""
    mu = placed_angles(man, joints)
    return None if mu is None else {"min": float(mu.min()), "max": float(mu.max())}


@pytest.mark.parametrize(("name", "dyad"), [("planar_4r", _planar_dyad), ("spherical_4r", _spherical_dyad)])
def test_three_placed_crank_angles_give_every_samples_transmission_angle(name: str, dyad: Any) -> None:
    chain = CHAINS[name]
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(40):
        man = chain.manifold(np.concatenate([dyad(rng), dyad(rng)]), 1)
        theta = rng.uniform(-4 * np.pi, 4 * np.pi, (3000, 1))  # any turn, not only [0, 2 pi)
        want, got = placed_angles(man, theta), defects.transmission_angles(man, theta)
        if want is None:
            assert got is None
            continue
        assert got is not None and got.shape == want.shape
        # arccos is steep at a flat corner (mu near 0 or 180): compare there loosely.
        flat = np.minimum(want, 180.0 - want) < 0.01
        assert np.abs(got - want)[~flat].max() < 1e-9
        assert np.all(np.abs(got - want)[flat] < 1e-4)
        checked += 1
    assert checked >= 10


def _strip(x: Any) -> Any:
    """A report without its transmission angles (compared apart) and timings."""
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if k not in ("transmission_angle_deg", "elapsed_s")}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def _angles(x: Any) -> list[float]:
    if isinstance(x, dict):
        mu = x.get("transmission_angle_deg")
        here = [mu["min"], mu["max"]] if isinstance(mu, dict) else []
        return here + [a for k, v in x.items() if k != "transmission_angle_deg" for a in _angles(v)]
    if isinstance(x, list):
        return [a for v in x for a in _angles(v)]
    return []


@pytest.mark.parametrize("name", ["planar_4r", "spherical_4r", "planar_rrrp", "planar_prrp"])
def test_the_fan_in_reports_the_same_with_either_transmission_angle(
        name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    body = json.loads((EXAMPLES / f"{name}.json").read_text())
    body.pop("initial_guesses", None)
    task = prepare(parse_synthesis(body | {"starts": 6, "seed": 3}))
    starts = [run_start(task, i) for i in range(task.total_starts)]
    now = summarize(task, starts, 0.0)
    monkeypatch.setattr(defects, "transmission_range", placed_range)
    before = summarize(task, starts, 0.0)
    assert now["solutions"], "no solution to compare"
    assert _strip(now["solutions"]) == _strip(before["solutions"])
    a, b = _angles(now["solutions"]), _angles(before["solutions"])
    assert len(a) == len(b)
    if name.endswith("_4r"):  # the slider chains report their own (motion_report): unchanged
        assert a, "no transmission angle compared"
    assert a == pytest.approx(b, abs=1e-4)


@pytest.mark.parametrize(("name", "dyad"), [("planar_4r", _planar_dyad), ("spherical_4r", _spherical_dyad)])
def test_the_reported_range_is_the_least_and_greatest_angle(name: str, dyad: Any) -> None:
    chain = CHAINS[name]
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(40):
        man = chain.manifold(np.concatenate([dyad(rng), dyad(rng)]), -1)
        theta = rng.uniform(0, 2 * np.pi, (2000, 1))
        mu, got = defects.transmission_angles(man, theta), defects.transmission_range(man, theta)
        if mu is None:
            assert got is None
            continue
        assert got == {"min": float(mu.min()), "max": float(mu.max())}  # the same numbers
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize("name", ["planar_rr", "planar_4r", "spherical_4r", "spatial_4c", "planar_rrrp"])
def test_a_solutions_locations_are_made_from_its_starts_record_as_a_search_of_its_design_gives_them(
    name: str,
) -> None:
    # A start's record carries its nearest points, not its rows (half its bytes); the merge
    # makes each distinct solution's rows from the JSON of those points.
    body = json.loads((EXAMPLES / f"{name}.json").read_text()) | {"starts": 4, "seed": 0}
    task = prepare(parse_synthesis(body))
    records = [json.loads(json.dumps(run_start(task, i))) for i in range(task.total_starts)]
    assert all("locations" not in r for r in records)
    result = summarize(task, records, 0.0)
    assert result["solutions"]
    by_index = {r["index"]: r for r in records}
    for solution in result["solutions"]:
        start = by_index[solution["starts"][0]]
        rows, near = report.design_report(task, np.asarray(start["params"]), start["branch"])
        assert solution["locations"] == rows
        assert solution["objective"] == near.objective


def test_records_written_before_they_held_their_squared_distances_merge_the_same() -> None:
    # A synthesis farmed across an upgrade: some of its starts were recorded with their
    # per-location rows and no ``sqdist`` beside the nearest points.
    body = json.loads((EXAMPLES / "planar_4r.json").read_text()) | {"starts": 4, "seed": 0}
    task = prepare(parse_synthesis(body))
    records = [json.loads(json.dumps(run_start(task, i))) for i in range(task.total_starts)]
    older = []
    for r in records:
        rows, _ = report.design_report(task, np.asarray(r["params"]), r["branch"])
        nearest = {k: v for k, v in r["nearest"].items() if k != "sqdist"}
        older.append(r | {"nearest": nearest, "locations": rows})
    assert summarize(task, older, 0.0)["solutions"] == summarize(task, records, 0.0)["solutions"]


@pytest.mark.parametrize("name", ["planar_4r", "spherical_4r", "spatial_cc", "planar_rrrp"])
def test_a_merge_of_appraisals_made_ahead_from_fewer_starts_is_the_merge_that_makes_them(name: str) -> None:
    # A worker appraises the representatives of the starts recorded so far, and the merge of
    # all of them reads those through JSON (as Redis holds them), computing the rest.
    body = json.loads((EXAMPLES / f"{name}.json").read_text()) | {"starts": 12, "seed": 0}
    task = prepare(parse_synthesis(body))
    records = [json.loads(json.dumps(run_start(task, i))) for i in range(task.total_starts)]
    ahead = report.representatives(task, records[:8])
    assert ahead and len({r["index"] for r in ahead}) == len(ahead)
    assert [r["objective"] for r in ahead] == sorted(r["objective"] for r in ahead)
    saved = {r["index"]: json.loads(json.dumps(report.appraise(task, r))) for r in ahead}
    used: list[int] = []

    def appraised(start: dict[str, Any]) -> report.Appraisal:
        if start["index"] in saved:
            used.append(start["index"])
            rows, found = saved[start["index"]]
            return rows, found
        return report.appraise(task, start)

    merged = summarize(task, records, 0.0, appraised)
    assert used  # the best of the first eight starts is a solution of all twelve
    assert json.dumps(merged) == json.dumps(summarize(task, records, 0.0))
    # Every solution is the representative of its motion, as the merge picks them.
    firsts = {s["starts"][0] for s in merged["solutions"]}
    assert firsts <= {r["index"] for r in report.representatives(task, records)}
