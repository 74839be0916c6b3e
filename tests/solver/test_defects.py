"""Issue 11, sections 1 and 4: defects and degeneracy of designs, and ``require``.

The crafted linkages are built from plain planar geometry (pivots, link lengths, the two
assembly modes of the follower), their locations are poses of the coupler, and the checks
below that do not go through the solver step the crank in plain geometry too.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from solver.synthesis import starts as seeding
from solver.synthesis.defects import order_along
from solver.synthesis.evaluate import evaluate
from solver.synthesis.multistart import prepare, run_start, summarize
from solver.synthesis.schema import error_list, parse_evaluate, parse_synthesis

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

# A moving frame whose origin is a coupler point off the line AB, and its pivots in it.
A_M = np.array([-1.0, -0.6])
B_M = np.array([2.5, 0.4])
COUPLER = float(np.linalg.norm(B_M - A_M))


def rot(t: float) -> np.ndarray:
    return np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])


def assemble(O: np.ndarray, a: float, C: np.ndarray, b: float, theta: float, mode: int,
             coupler: float = COUPLER) -> tuple[np.ndarray, np.ndarray] | None:
    """World pivots ``A``, ``B`` at crank angle ``theta`` in assembly ``mode`` (+1 or -1:
    the side of line AC that B lies on); None where the loop does not close."""
    A = O + a * np.array([np.cos(theta), np.sin(theta)])
    d = C - A
    dist = float(np.linalg.norm(d))
    cos_g = (coupler**2 + dist**2 - b**2) / (2 * coupler * dist)
    if abs(cos_g) > 1:
        return None
    beta = np.arctan2(d[1], d[0]) + mode * np.arccos(cos_g)
    return A, A + coupler * np.array([np.cos(beta), np.sin(beta)])


def mode_of(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> int:
    """The assembly mode of a configuration: the side of line AC that B lies on."""
    u, v = C - A, B - A
    return 1 if u[0] * v[1] - u[1] * v[0] > 0 else -1


def pose(A: np.ndarray, B: np.ndarray) -> dict[str, float]:
    """The moving frame's pose that puts its pivots ``A_M``, ``B_M`` at world ``A``, ``B``."""
    psi = np.arctan2(*(B - A)[::-1]) - np.arctan2(*(B_M - A_M)[::-1])
    origin = A - rot(psi) @ A_M
    return {"x": float(origin[0]), "y": float(origin[1]), "theta_deg": float(np.degrees(psi))}


def linkage(O: list[float], a: float, C: list[float], b: float,
            configurations: list[tuple[float, int]]) -> tuple[dict[str, Any], list[dict[str, float]]]:
    """A planar 4R design (without branch) and the coupler's poses at ``(theta_deg, mode)``."""
    O_, C_ = np.array(O), np.array(C)
    poses = []
    for theta, mode in configurations:
        placed = assemble(O_, a, C_, b, np.radians(theta), mode)
        assert placed is not None, (theta, mode)
        poses.append(pose(*placed))
    design = {"O": O, "A": A_M.tolist(), "C": C, "B": B_M.tolist(), "a": a, "b": b}
    return design, poses


def evaluated(design: dict[str, Any], poses: list[dict[str, float]]) -> dict[str, Any]:
    """``evaluate`` of the design on its branch that fits the poses best."""
    outs = [evaluate(parse_evaluate({"chain": "planar_4r", "locations": poses,
                                     "design": design | {"branch": br}})) for br in (1, -1)]
    return min(outs, key=lambda out: out["objective"])


# A Grashof crank-rocker: crank 1.5 shortest, s + l = 1.5 + 4.2 < 3.8 + 3.64.
CRANK_ROCKER = {"O": [0.0, 0.0], "a": 1.5, "C": [4.2, 0.0], "b": 3.8}
# A Grashof double rocker: the coupler is shortest, the crank rocks between dead points.
DOUBLE_ROCKER = {"O": [0.0, 0.0], "a": 3.9, "C": [4.5, 0.0], "b": 4.3}


def test_a_crank_rocker_through_its_locations_in_order_is_buildable() -> None:
    design, poses = linkage(**CRANK_ROCKER, configurations=[(t, 1) for t in (10, 60, 120, 170, 230, 290)])
    out = evaluated(design, poses)
    d = out["defects"]
    assert out["objective"] < 1e-20
    assert d["circuit"] and d["branch"] and d["order"] and d["buildable"]
    assert d["mobility"]["input"] == "crank" and d["mobility"]["grashof"] == "crank-rocker"
    assert d["order_reached"] == list(range(1, 7))
    assert d["input_travel_deg"] == pytest.approx([50, 60, 50, 60, 60], abs=1e-6)
    assert d["task_travel_deg"] == pytest.approx(280, abs=1e-6)
    assert not out["degenerate"]


def test_order_defect_is_flagged_and_the_order_reached_reported() -> None:
    thetas = (10, 120, 60, 170, 230, 290)  # the second and third swapped
    design, poses = linkage(**CRANK_ROCKER, configurations=[(t, 1) for t in thetas])
    d = evaluated(design, poses)["defects"]
    assert d["circuit"] and d["branch"]  # a crank: no dead point on its circuit
    assert not d["order"] and not d["buildable"]
    assert d["order_reached"] == [1, 3, 2, 4, 5, 6]


def test_locations_on_two_circuits_are_flagged() -> None:
    config = [(10, 1), (70, 1), (130, 1), (200, -1), (260, -1), (320, -1)]
    design, poses = linkage(**CRANK_ROCKER, configurations=config)
    out = evaluated(design, poses)
    d = out["defects"]
    assert out["objective"] > 1e-6  # the fit's one circuit misses half of them
    assert not d["circuit"] and not d["buildable"]
    labels = d["circuit_of_location"]
    assert labels[:3] == [labels[0]] * 3 and labels[3:] == [labels[3]] * 3 and labels[0] != labels[3]


def rocker_range(O: list[float], a: float, C: list[float], b: float) -> tuple[float, float]:
    """The double rocker's crank range (degrees) about 90 deg, by stepping in plain geometry."""
    ok = [assemble(np.array(O), a, np.array(C), b, np.radians(t), 1) is not None
          for t in np.arange(0.0, 180.0, 0.01)]
    inside = np.flatnonzero(ok)
    return inside[0] * 0.01, inside[-1] * 0.01


def test_branch_defect_between_two_locations_is_flagged() -> None:
    lo, hi = rocker_range(**DOUBLE_ROCKER)
    assert 0 < lo < 80 and 100 < hi < 180  # the crank rocks: its dead points are real
    mid = (lo + hi) / 2
    # Out on one mode towards the upper dead point, back on the other: between the third
    # and the fourth location the linkage passes the dead point at ``hi``.
    config = [(mid - 20, 1), (mid, 1), (hi - 4, 1), (hi - 6, -1), (mid + 5, -1), (mid - 10, -1)]
    design, poses = linkage(**DOUBLE_ROCKER, configurations=config)
    out = evaluated(design, poses)
    d = driving(out, "O")["defects"]  # the drive from C passes no dead point of O's
    assert out["objective"] < 1e-20
    assert d["mobility"]["input"] == "rocker" and d["mobility"]["grashof"] == "double-rocker"
    assert d["mobility"]["range_deg"] == pytest.approx([lo, hi], abs=0.02)
    assert d["circuit"] and d["order"]
    assert not d["branch"] and not d["buildable"]
    assert d["dead_points_passed_deg"] == pytest.approx([hi], abs=0.02)
    # The same locations on one mode only are free of it.
    design, poses = linkage(**DOUBLE_ROCKER, configurations=[(t, 1) for t, _ in config[:3]])
    poses += linkage(**DOUBLE_ROCKER, configurations=[(hi - 2, 1), (hi - 1, 1)])[1]
    d = evaluated(design, poses)["defects"]
    assert d["branch"] and d["order"] and d["buildable"]
    # Coupler and follower stretch out in line at the upper dead point: 180 deg there.
    assert d["transmission_angle_deg"]["max"] > 165


def test_order_along_a_loop() -> None:
    two_pi = 2 * np.pi
    ordered = order_along(np.radians([350.0, 10, 40, 90]), two_pi)
    assert ordered["holds"] and ordered["direction"] == 1
    assert np.degrees(ordered["used"][2]) == pytest.approx(100)
    back = order_along(np.radians([90.0, 40, 10, 350]), two_pi)
    assert back["holds"] and back["direction"] == -1
    mixed = order_along(np.radians([0.0, 30, 20, 40]), two_pi)
    assert not mixed["holds"] and mixed["reached"].tolist() == [0, 2, 1, 3]
    assert np.degrees(mixed["steps"]) == pytest.approx([30, -10, 20])
    assert np.degrees(mixed["used"][2]) == pytest.approx(40)


def test_a_slider_in_disguise_is_degenerate() -> None:
    # Issue 11's example: a crank of 450 about a pivot far away, moving through about a degree.
    far = {"O": [0.0, -450.0], "a": 450.0, "C": [8.0, -440.0], "b": 442.0}
    config = [(90.0 + 0.1 * k, 1) for k in range(6)]
    design, poses = linkage(**far, configurations=config)
    out = evaluated(design, poses)
    reasons = " ".join(out["degeneracy"]["reasons"])
    assert out["degenerate"]
    assert out["degeneracy"]["input_travel_deg"] == pytest.approx(0.5, abs=1e-6)
    assert "input turns through only" in reasons and "task spreads" in reasons
    assert out["degeneracy"]["link_ratio"] > 20


# -- require on the paper's task, checked in plain geometry ----------------------------------------
def configuration(design: dict[str, Any], row: dict[str, Any]) -> tuple[float, int]:
    """Crank angle (rad) and assembly mode of a reported location, from its joints: the
    crank is at ``theta`` from the world x axis, the body turned by ``theta + phi``."""
    theta = np.radians(row["joints"]["theta_deg"])
    psi = theta + np.radians(row["joints"]["phi_deg"])
    O, C = np.array(design["O"]), np.array(design["C"])
    A = O + design["a"] * np.array([np.cos(theta), np.sin(theta)])
    B = A + rot(psi) @ (np.array(design["B"]) - np.array(design["A"]))
    assert np.linalg.norm(B - C) == pytest.approx(abs(design["b"]), rel=1e-6)  # on the linkage
    return float(theta), mode_of(A, B, C)


def defect_free(design: dict[str, Any], rows: list[dict[str, Any]], step_deg: float = 0.02) -> bool:
    """Whether the crank, stepped finely from location to location in one direction, reaches
    every location in order on one assembly mode without a dead point (a crank angle where
    the loop does not close, or a change of mode) on the way."""
    config = [configuration(design, row) for row in rows]
    thetas = np.array([t for t, _ in config])
    modes = {m for _, m in config}
    if len(modes) != 1:
        return False
    mode = modes.pop()
    O, C = np.array(design["O"]), np.array(design["C"])
    coupler = float(np.linalg.norm(np.array(design["B"]) - np.array(design["A"])))
    crank = abs(design["a"])
    turn = np.pi if design["a"] < 0 else 0.0  # a negative crank points the other way
    for direction in (1, -1):
        steps = (direction * np.diff(thetas)) % (2 * np.pi)
        if steps.sum() >= 2 * np.pi:  # went round past the first location: out of order
            continue
        good = True
        for start, step in zip(thetas[:-1], steps):
            for t in start + direction * np.arange(0.0, step, np.radians(step_deg)):
                placed = assemble(O, crank, C, abs(design["b"]), t + turn, mode, coupler)
                if placed is None:
                    good = False
                    break
            if not good:
                break
        if good:
            return True
    return False


@pytest.fixture(scope="module")
def paper_starts() -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Twelve starts on the paper's planar_4r task, run once (``require`` only filters them):
    eight exact seeds and four of the dyad pool's pairs, some of which end degenerate."""
    body = json.loads((EXAMPLES / "planar_4r.json").read_text())
    body.pop("initial_guesses", None)
    body |= {"starts": 12, "seed": 1}
    task = prepare(parse_synthesis(body))
    with pytest.MonkeyPatch.context() as m:
        m.setattr(seeding, "FOUR_R_SEED_STARTS", 8)
        seeding._SEEDS.clear()
        runs = [run_start(task, i) for i in range(task.total_starts)]
        seeding._SEEDS.clear()
    return body, runs


def summarized(body: dict[str, Any], starts: list[dict[str, Any]], require: list[str]) -> dict[str, Any]:
    return summarize(prepare(parse_synthesis(body | {"options": {"require": require}})), starts, 0.0)


def test_required_solutions_on_the_papers_task_are_defect_free(paper_starts: Any) -> None:
    body, starts = paper_starts
    # Every start of this sample is buildable in one driving or the other since drivings
    # came (issue 20): not_degenerate makes the filter reject some.
    require = ["circuit", "branch", "order", "not_degenerate"]
    result = summarized(body, starts, require)
    assert result["solutions"], result["warnings"]
    assert result["starts"]["outside_requirements"] > 0  # the filter did reject some
    assert result["require"] == require
    assert result["best"] == {k: v for k, v in result["solutions"][0].items() if k != "rank"}
    objectives = [s["objective"] for s in result["solutions"]]
    assert objectives == sorted(objectives)
    kept = sum(len(s["starts"]) for s in result["solutions"])
    assert kept + result["starts"]["outside_requirements"] == len(starts)
    for sol in result["solutions"]:
        assert sol["defects"]["buildable"]
        if sol["driving"] == "O":  # the rows' joints are the crank's at O
            assert defect_free(sol["design"], sol["locations"]), sol["design"]
    # The independent check can fail: the same starts unfiltered give solutions it rejects,
    # and the solver's defects of the drive from O agree with it on every one.
    unfiltered = summarized(body, starts, [])
    assert unfiltered["starts"]["outside_requirements"] == 0
    free = [defect_free(s["design"], s["locations"]) for s in unfiltered["solutions"]]
    assert not all(free)
    assert free == [driving(s, "O")["buildable"] for s in unfiltered["solutions"]]


def driving(solution: dict[str, Any], name: str) -> dict[str, Any]:
    """A solution's ``drivings`` entry for the input ``name``."""
    return next(d for d in solution["drivings"] if d["driving"] == name)


def test_require_crank_grashof_and_not_degenerate(paper_starts: Any) -> None:
    body, starts = paper_starts
    everything = summarized(body, starts, [])["solutions"]
    # A solution meets a requirement when one of its drivings does, and reports that one.
    for need, holds in (
        ("crank", lambda d: d["defects"]["mobility"]["input"] == "crank"),
        ("grashof", lambda d: d["defects"]["mobility"]["grashof"] != "triple-rocker"),
        ("not_degenerate", lambda d: not d["degenerate"]),
    ):
        result = summarized(body, starts, [need])
        expected = [s["objective"] for s in everything if any(holds(d) for d in s["drivings"])]
        assert [s["objective"] for s in result["solutions"]] == expected, need
        assert all(holds(driving(s, s["driving"])) for s in result["solutions"])
    # A crank turns fully exactly where the Grashof class says so.
    for s in everything:
        crank = driving(s, "O")["defects"]["mobility"]["input"] == "crank"
        assert crank == (s["design"]["grashof"] in ("crank-rocker", "double-crank"))


def test_a_dyad_takes_order_and_not_degenerate_only() -> None:
    body = json.loads((EXAMPLES / "planar_rr.json").read_text())
    body["options"] = {"require": ["order", "not_degenerate"]}
    assert parse_synthesis(body).options.require == ["order", "not_degenerate"]
    body["options"] = {"require": ["order", "circuit"]}
    with pytest.raises(ValidationError) as err:
        parse_synthesis(body)
    assert [e["field"] for e in error_list(err.value)] == ["options.require.1"]
    body["options"] = {"degenerate": {"max_link_ratio": 0.5}}
    with pytest.raises(ValidationError) as err:
        parse_synthesis(body)
    assert [e["field"] for e in error_list(err.value)] == ["options.degenerate.max_link_ratio"]


def _planar_corner(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """The angle at B between BA and BC, from the pivots' places."""
    u, v = A - B, C - B
    cos = np.einsum("ni,ni->n", u, v) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def _spherical_corner(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """cos AC = cos c cos f + sin c sin f cos(mu), c = angle(A, B), f = angle(B, C)."""
    c = np.arccos(np.clip(np.einsum("ni,ni->n", A, B), -1, 1))
    f = np.arccos(np.clip(np.einsum("ni,ni->n", B, C), -1, 1))
    ac = np.einsum("ni,ni->n", A, C)
    return np.degrees(np.arccos(np.clip((ac - np.cos(c) * np.cos(f)) / (np.sin(c) * np.sin(f)), -1, 1)))


def _planar_dyad(rng: np.random.Generator) -> np.ndarray:
    return np.array([*rng.normal(0.0, 1.0, 4), rng.uniform(0.3, 2.0)])


def _spherical_dyad(rng: np.random.Generator) -> np.ndarray:
    from solver.chains.spherical.family import SPHERICAL_FAMILY

    return SPHERICAL_FAMILY.dyad_params(*_axes(rng))


@pytest.mark.parametrize("branch", [1, -1])
@pytest.mark.parametrize(("name", "dyad", "corner"), [
    ("planar_4r", _planar_dyad, _planar_corner),
    ("spherical_4r", _spherical_dyad, _spherical_corner),
])
def test_the_transmission_angle_is_the_corner_at_the_followers_moving_joint(
        name: str, dyad: Any, corner: Any, branch: int) -> None:
    # transmission_angles closes no loop: it is checked here at assembled configurations.
    from solver.chains import CHAINS
    from solver.synthesis.defects import transmission_angles

    chain = CHAINS[name]
    rng = np.random.default_rng(4)
    checked = 0
    for _ in range(30):
        params = np.concatenate([dyad(rng), dyad(rng)])
        man = chain.manifold(params, branch)
        theta = np.linspace(0, 2 * np.pi, 200, endpoint=False)[:, None]
        D, valid = man.evaluate(theta, 0)
        if valid.sum() < 5:
            continue
        mu = transmission_angles(man, theta[valid])
        _, A = chain.family.joint_places(params[:5], D[valid])
        C, B = chain.family.joint_places(params[5:], D[valid])
        assert mu == pytest.approx(corner(A, B, C), abs=1e-6)
        checked += 1
    assert checked >= 5


def _axes(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    s, w = rng.normal(size=3), rng.normal(size=3)
    return s / np.linalg.norm(s), w / np.linalg.norm(w), float(rng.uniform(0.3, 1.3))


# -- the command line ----------------------------------------------------------------------------
def cli(args: list[str], body: dict[str, Any]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "service.cli", *args], input=json.dumps(body),
                          capture_output=True, text=True, cwd=EXAMPLES.parent, timeout=300)


def test_motionsynth_solve_filters_by_require_and_refuses_a_requirement_by_name() -> None:
    body = json.loads((EXAMPLES / "planar_rr.json").read_text()) | {"starts": 4, "seed": 0}
    body["options"] = {"require": ["order"]}
    proc = cli(["solve", "-"], body)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    assert result["require"] == ["order"]
    assert all(s["defects"]["order"] for s in result["solutions"])
    counted = sum(len(s["starts"]) for s in result["solutions"]) + result["starts"]["outside_requirements"]
    assert counted == 4 - result["starts"]["failed"]
    body["options"] = {"require": ["branch"]}
    proc = cli(["solve", "-"], body)
    assert proc.returncode == 2 and "options.require.0" in proc.stderr


def test_motionsynth_evaluate_reports_defects() -> None:
    design, poses = linkage(**CRANK_ROCKER, configurations=[(t, 1) for t in (10, 120, 60, 170, 230, 290)])
    out = min((json.loads(cli(["evaluate", "-"], {"chain": "planar_4r", "locations": poses,
                                                  "design": design | {"branch": br}}).stdout)
               for br in (1, -1)), key=lambda o: o["objective"])
    assert out["defects"]["order_reached"] == [1, 3, 2, 4, 5, 6]
    assert out["degenerate"] is False and out["degeneracy"]["reasons"] == []


def test_evaluate_with_a_results_options_gives_its_degeneracy_again() -> None:
    body = json.loads((EXAMPLES / "planar_rr.json").read_text()) | {"starts": 2, "seed": 0}
    body["options"] = {"degenerate": {"max_size": 0.5, "min_travel_deg": 360}}
    task = prepare(parse_synthesis(body))
    result = summarize(task, [run_start(task, i) for i in range(2)], 0.0)
    assert result["options"]["degenerate"]["max_size"] == 0.5
    for sol in result["solutions"]:
        assert sol["degenerate"] and len(sol["degeneracy"]["reasons"]) == 2
        again = evaluate(parse_evaluate({"chain": "planar_rr", "locations": body["locations"],
                                         "design": sol["design"], "options": result["options"]}))
        assert again["degeneracy"] == sol["degeneracy"] and again["defects"] == sol["defects"]
