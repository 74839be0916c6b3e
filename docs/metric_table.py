"""Both metrics' best designs on the paper's planar tasks, side by side (docs/metric.md).

For each task and ``options.metric`` (``"image"`` with the request's own options, and
``"bi_invariant"``), the best of 32 starts, its design, its objective, and the errors of
the nearest points the metric itself reports, as planar poses: the distance of each
location's origin from its nearest pose's (in the task's units) and their angle (degrees).
Under ``bi_invariant`` a nearest point is a pose of the spherical image, mapped back to the
plane (``solver.chains.projected.family.planar_displacements``).

    python docs/metric_table.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.synthesis.multistart import Problem, solve  # noqa: E402
from solver.synthesis.schema import parse_synthesis  # noqa: E402
from solver.synthesis.task import from_user, prepare  # noqa: E402

PAPER = json.loads((ROOT / "tests/data/larochelle2003_planar.json").read_text())
TASKS = {
    "paper's task, planar_rr": {"chain": "planar_rr", "locations": PAPER["locations"]},
    "examples/planar_rr.json": json.loads((ROOT / "examples/planar_rr.json").read_text()),
    "examples/planar_4r.json": json.loads((ROOT / "examples/planar_4r.json").read_text()),
}


def errors(body: dict[str, Any], result: dict[str, Any]) -> tuple[float, float, float]:
    """Largest and RMS position error and largest angle error (degrees) of the best's nearest points."""
    options = {k: v for k, v in result["options"].items()
               if k in ("inner", "grid", "characteristic_length", "frame", "max_iterations", "metric")}
    task = prepare(parse_synthesis(body | {"options": options}))
    fam, closed = task.chain.family, task.chain.closed
    model = fam.design_model(closed).model_validate(result["best"]["design"])
    params, branch = from_user(task, *fam.params_from_design(model, closed, task.length))
    near = Problem(task, branch).nearest(params)
    want, got = fam.locations(task.q, task.length), fam.locations(near.D, task.length)
    dist = np.array([np.hypot(a["x"] - b["x"], a["y"] - b["y"]) for a, b in zip(want, got)])
    turn = np.array([abs((a["theta_deg"] - b["theta_deg"] + 180.0) % 360.0 - 180.0) for a, b in zip(want, got)])
    return float(dist.max()), float(np.sqrt((dist**2).mean())), float(turn.max())


def design_text(design: dict[str, Any]) -> str:
    def v(p: list[float]) -> str:
        return f"({p[0]:.2f}, {p[1]:.2f})"
    if "O" in design:
        return (f"O {v(design['O'])}, A {v(design['A'])}, B {v(design['B'])}, C {v(design['C'])}, "
                f"branch {design['branch']:+d}")
    return f"u {v(design['fixed_pivot'])}, moving pivot {v(design['moving_pivot'])}, a {design['crank_length']:.2f}"


def main() -> None:
    print("| task | metric | R or length | objective | best design | max / RMS position error "
          "| max angle error (deg) |")
    print("|---|---|---|---|---|---|---|")
    for name, body in TASKS.items():
        for metric in ("image", "bi_invariant"):
            options = body.get("options", {}) | {"metric": metric}
            result = solve(parse_synthesis(body | {"starts": 32, "seed": 1, "options": options}))
            worst, rms, turn = errors(body, result)
            print(f"| {name} | {metric} | {result['options']['characteristic_length']:.4g} "
                  f"| {result['best']['objective']:.4g} | {design_text(result['best']['design'])} "
                  f"| {worst:.3f} / {rms:.3f} | {turn:.2f} |", flush=True)


if __name__ == "__main__":
    main()
