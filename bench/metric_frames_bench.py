"""How much the moving frame moves each metric's optimum (docs/metric.md).

The paper's planar tasks (``examples/planar_rr.json``, ``examples/planar_4r.json``) are
solved as given and with the moving frame's origin moved to a point ``b`` of the workpiece
(each location ``(x, y, theta)`` becomes ``(x, y) + R(theta) b``), under ``bi_invariant``
(its ``auto`` radius), the image metric in the centred frame at that same length, and the
image metric in the centred frame at its ``auto`` length; printed: the best objective in
both frames and its relative change.

    python bench/metric_frames_bench.py
"""

from __future__ import annotations

import common  # noqa: F401  # first: it pins one core before numpy loads

# isort: split

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from solver.synthesis.multistart import solve  # noqa: E402
from solver.synthesis.schema import parse_synthesis  # noqa: E402
from solver.synthesis.task import prepare  # noqa: E402
from tests.solver.test_metric import _moved_body, example  # noqa: E402


def main() -> None:
    for name, starts in (("planar_rr", 24), ("planar_4r", 12)):
        body = example(name) | {"starts": starts}
        radius = prepare(parse_synthesis(body | {"options": {"metric": "bi_invariant"}})).length
        metrics = {"bi_invariant": {"metric": "bi_invariant"},
                   f"image, centred, length {radius:.4g}": {"frame": "centred", "characteristic_length": radius},
                   "image, centred, auto": {"frame": "centred"}}
        for b in ((3.0, -2.0), (10.0, 5.0)):
            moved = _moved_body(body["locations"], b)
            cells = []
            for label, options in metrics.items():
                f0 = solve(parse_synthesis(body | {"options": options}))["best"]["objective"]
                f1 = solve(parse_synthesis(body | {"locations": moved, "options": options}))["best"]["objective"]
                cells.append(f"{label}: {f0:.4g} -> {f1:.4g} ({(f1 - f0) / f0:+.1%})")
            print(f"{name} b={b}  " + "  |  ".join(cells), flush=True)


if __name__ == "__main__":
    main()
