"""Claims of the README with no test before (issue 21, item 8), over HTTP on the live stack:
every chain synthesises through the workers, and ``initial_guesses`` run first."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import httpx
import pytest
from stack_support import wait_final

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
CHAINS = sorted(path.stem for path in EXAMPLES.glob("*.json"))


def test_every_chain_has_an_example() -> None:
    assert CHAINS == ["planar_4r", "planar_four_bar", "planar_pr", "planar_prrp", "planar_rp", "planar_rr",
                      "planar_rrpr", "planar_rrrp", "spatial_4c", "spatial_cc", "spherical_4r", "spherical_rr"]


@pytest.mark.parametrize("chain", CHAINS)
def test_each_chain_synthesises_over_http(client: httpx.Client, chain: str) -> None:
    """One small request per shipped example: farmed over the stack's two workers, finished,
    and its best objective is the objective of its best design, as /v1/evaluate computes it
    with the result's options (the README's contract, to 1e-9)."""
    body: dict[str, Any] = json.loads((EXAMPLES / f"{chain}.json").read_text())
    body.update(starts=2, seed=0)
    body["options"] = {**body.get("options", {}), "max_iterations": 10}
    created = client.post("/v1/syntheses", json=body)
    assert created.status_code == 202, created.text
    view = wait_final(client, created.json()["id"], timeout=600)
    assert view["status"] == "finished", view["error"]
    result = view["result"]
    assert result["starts"]["total"] == 2 and view["progress"] == {"done": 2, "total": 2}
    best = result["best"]
    evaluated = client.post("/v1/evaluate", json={
        "chain": best.get("chain", chain), "locations": body["locations"], "design": best["design"],
        "options": result["options"],
    })  # a group's (planar_four_bar) best names its own chain
    assert evaluated.status_code == 200, evaluated.text
    assert evaluated.json()["objective"] == pytest.approx(best["objective"], rel=1e-9)


def test_the_all_types_request_is_one_synthesis_merged_across_types(client: httpx.Client) -> None:
    """planar_four_bar farmed through the stack: one synthesis whose fan-in ranks the 4R's and
    the slider four-bars' solutions together, each naming its chain (a slider-crank task: the
    slider-crank is among them, and /v1/evaluate of each solution with its chain gives its
    objective)."""
    body: dict[str, Any] = json.loads((EXAMPLES / "planar_four_bar.json").read_text())
    body.update(starts=6, seed=0, options={"max_iterations": 30})
    created = client.post("/v1/syntheses", json=body)
    assert created.status_code == 202, created.text
    view = wait_final(client, created.json()["id"], timeout=900)
    assert view["status"] == "finished", view["error"]
    result = view["result"]
    assert result["chain"] == "planar_four_bar" and result["starts"]["total"] == 6
    assert {m["chain"] for m in result["members"]} == {"planar_4r", "planar_rrrp", "planar_rrpr", "planar_prrp"}
    objectives = [s["objective"] for s in result["solutions"]]
    assert objectives == sorted(objectives)
    assert "planar_rrrp" in {s["chain"] for s in result["solutions"]}
    assert view["best"]["chain"] == result["best"]["chain"]
    for sol in result["solutions"][:4]:
        evaluated = client.post("/v1/evaluate", json={
            "chain": sol["chain"], "locations": body["locations"], "design": sol["design"],
            "options": result["options"]})
        assert evaluated.status_code == 200, evaluated.text
        assert evaluated.json()["objective"] == pytest.approx(sol["objective"], rel=1e-9)


def test_initial_guesses_run_first(client: httpx.Client, paper_body: dict[str, Any]) -> None:
    """Start 0 is the guess: its trace begins at the guess' own objective (the paper's dyad,
    evaluated), before any seed or random start, and the guesses come on top of ``starts``."""
    guess = {"u": [14.98, -2.08], "v": [-11.22, 4.62], "a": 6.45}
    body = dict(paper_body, starts=3, initial_guesses=[guess], options={"max_iterations": 5})
    sid = client.post("/v1/syntheses", json=body).raise_for_status().json()["id"]
    view = wait_final(client, sid)
    assert view["status"] == "finished", view["error"]
    assert view["progress"]["total"] == 4
    starts = {s["index"]: s for s in client.get(f"/v1/syntheses/{sid}/trace").json()["starts"]}
    assert sorted(starts) == [0, 1, 2, 3]
    evaluated = client.post("/v1/evaluate", json={
        "chain": "planar_rr", "locations": paper_body["locations"], "design": guess,
        "options": view["result"]["options"],
    }).json()["objective"]
    assert starts[0]["trace"][0] == pytest.approx(evaluated, rel=1e-9)
    for index in (1, 2, 3):  # the seeds and random starts begin elsewhere
        assert starts[index]["trace"][0] != pytest.approx(evaluated, rel=1e-3)
