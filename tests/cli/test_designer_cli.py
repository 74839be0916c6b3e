"""Issue 20 on the command line: the summary a designer reads, results that carry their
task, strict numbers and the DXF; a real subprocess, as in test_cli."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.cli.test_cli import ROOT, run


@pytest.fixture(scope="module")
def planar_rr(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, str]:
    """The planar_rr example solved once: the result file, the result, the summary."""
    out = tmp_path_factory.mktemp("rr") / "result.json"
    proc = run(["solve", str(ROOT / "examples" / "planar_rr.json"), "-o", str(out)])
    assert proc.returncode == 0, proc.stderr
    return out, json.loads(out.read_text()), proc.stderr


def test_the_summary_names_the_best_buildable_solution_with_its_errors(planar_rr: tuple[Path, dict, str]) -> None:
    _, result, stderr = planar_rr
    best = result["best"]
    assert not best["defects"]["buildable"]  # the paper's best dyad meets its locations out of order
    reached = " ".join(map(str, best["defects"]["order_reached"]))
    assert sorted(best["defects"]["order_reached"]) == list(range(1, 11))  # numbered from 1
    assert f"order: locations reached {reached}" in stderr
    good = next(s for s in result["solutions"] if s["defects"]["buildable"] and not s["degenerate"])
    assert good["rank"] > 1
    assert (f"best buildable, non-degenerate solution: rank {good['rank']}, objective "
            f"{good['objective']:.4e}") in stderr
    for sol in (best, good):
        e = sol["errors"]
        assert (f"errors: position max {e['position_max']:.4g}, RMS {e['position_rms']:.4g} (length units); "
                f"angle max {e['angle_max_deg']:.4g} deg, RMS {e['angle_rms_deg']:.4g} deg") in stderr
    # The errors summarise the locations' own.
    assert best["errors"]["position_max"] == max(r["position_error"] for r in best["locations"])


def test_the_summary_ends_with_the_results_warnings(tmp_path: Path) -> None:
    body = json.loads((ROOT / "examples" / "planar_4r.json").read_text())
    millimetres = [dict(loc, x=loc["x"] * 1000, y=loc["y"] * 1000) for loc in body["locations"]]
    request = tmp_path / "mm.json"
    request.write_text(json.dumps(dict(body, locations=millimetres, starts=2)))
    out = tmp_path / "result.json"
    proc = run(["solve", str(request), "-o", str(out)])
    assert proc.returncode == 0, proc.stderr
    (warning,) = json.loads(out.read_text())["warnings"]
    assert "characteristic lengths" in warning
    assert f"\nwarning: {warning}\nresult JSON written to" in proc.stderr  # last in the summary


def test_a_result_carries_its_request_and_can_be_drawn_and_solved_again(
        planar_rr: tuple[Path, dict, str], tmp_path: Path) -> None:
    path, result, _ = planar_rr
    request = json.loads((ROOT / "examples" / "planar_rr.json").read_text())
    assert result["request"]["chain"] == "planar_rr"
    assert result["request"]["locations"] == request["locations"]
    assert result["request"]["seed"] == request["seed"]
    # Drawn with nothing else: not even the CLI's copy of the locations.
    bare = {k: v for k, v in result.items() if k != "locations"}
    bare_path = tmp_path / "bare.json"
    bare_path.write_text(json.dumps(bare))
    proc = run(["plot", str(bare_path), "-o", str(tmp_path / "best.svg")])
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "best.svg").read_bytes().startswith(b"<?xml")
    # Solved again from the result file: the same task, the same best.
    again = tmp_path / "again.json"
    proc = run(["solve", str(path), "-q", "-o", str(again)])
    assert proc.returncode == 0, proc.stderr
    second = json.loads(again.read_text())
    assert second["request"] == result["request"]
    assert second["best"]["objective"] == pytest.approx(result["best"]["objective"], rel=1e-12)


def test_a_result_with_a_bad_request_is_refused_like_a_request(planar_rr: tuple[Path, dict, str]) -> None:
    _, result, _ = planar_rr
    body = dict(result, request=dict(result["request"], starts="3"))
    proc = run(["solve", "-"], json.dumps(body))
    assert proc.returncode == 2 and "starts" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize(("command", "change", "field"), [
    ("solve", lambda b: b["locations"][0].update(y="4.0"), "locations.0.y"),
    ("solve", lambda b: b["locations"][0].update(y=True), "locations.0.y"),
    ("solve", lambda b: b.update(options={"degenerate": {"max_link_ratio": "30"}}),
     "options.degenerate.max_link_ratio"),
    ("evaluate", lambda b: (b.pop("seed"), b.update(design={"u": [0, 0], "v": [1, False], "a": 2})),
     "design.v.1"),
])
def test_a_string_or_a_boolean_for_a_number_exits_2_naming_the_field(command: str, change: Any, field: str) -> None:
    body = json.loads((ROOT / "examples" / "planar_rr.json").read_text())
    change(body)
    proc = run([command, "-"], json.dumps(body))
    assert proc.returncode == 2, proc.stderr
    assert f"{field}: Input should be a valid number" in proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_plot_writes_a_dxf_of_a_planar_result(planar_rr: tuple[Path, dict, str], tmp_path: Path) -> None:
    import ezdxf

    path, result, _ = planar_rr
    out = tmp_path / "design.dxf"
    proc = run(["plot", str(path), "-o", str(out), "--solution", "2"])
    assert proc.returncode == 0, proc.stderr
    doc = ezdxf.readfile(str(out))
    (dim,) = doc.modelspace().query("DIMENSION")
    assert dim.get_measurement() == pytest.approx(result["solutions"][1]["design"]["crank_length"], rel=1e-9)
    proc = run(["plot", str(path), "-o", str(tmp_path / "trace.dxf"), "--trace"])
    assert proc.returncode == 2 and "not .dxf" in proc.stderr


@pytest.mark.parametrize("chain", ["planar_pr", "planar_rp", "planar_rrrp", "planar_rrpr", "planar_prrp"])
def test_plot_writes_a_dxf_of_a_slider_chain(chain: str, tmp_path: Path) -> None:
    import ezdxf

    from tests.solver.test_dxf import expected, points_of, slider_case

    design, locs = slider_case(chain)
    path = tmp_path / "result.json"
    path.write_text(json.dumps({"chain": chain, "options": {}, "solutions": [{"design": design}], "locations": locs}))
    out = tmp_path / "design.dxf"
    proc = run(["plot", str(path), "-o", str(out)])
    assert proc.returncode == 0, proc.stderr
    msp = ezdxf.readfile(str(out)).modelspace()
    want = expected(chain, design, locs)
    ground = sorted((round(e.dxf.center.x, 9), round(e.dxf.center.y, 9))
                    for e in msp.query("CIRCLE") if e.dxf.layer == "GROUND_PIVOTS")
    assert ground == points_of([np.array(p) for p in want["fixed"].values()])
    assert len(msp.query("LINE").filter(lambda e: e.dxf.layer == "SLIDES")) == len(want["slides"])


def test_plot_refuses_a_dxf_of_a_spherical_design(tmp_path: Path) -> None:
    body = json.loads((ROOT / "examples" / "spherical_rr.json").read_text())
    design = {"fixed_axis": [0.0, 0.0, 1.0], "moving_axis": [1.0, 0.0, 0.0], "alpha_deg": 60.0}
    path = tmp_path / "result.json"
    path.write_text(json.dumps({"chain": "spherical_rr", "options": {}, "solutions": [{"design": design}],
                                "locations": body["locations"]}))
    proc = run(["plot", str(path), "-o", str(tmp_path / "design.dxf")])
    assert proc.returncode == 2 and "planar chains; spherical_rr is spherical" in proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "design.dxf").exists()
