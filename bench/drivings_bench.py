"""The fan-in's cost of assessing every four-bar in each of its drivings (issue 20, item 1).

For each closed chain, the example's starts are run once, then merged by ``summarize`` (the
fan-in: de-duplication, and the defects of every distinct motion) twice in one process:
with the chain's drivings (``O`` and ``C``: the second searched afresh on the swapped
manifold) and with ``O`` alone, the baseline (what the fan-in did before).  Printed per
chain: the starts, the distinct solutions, both fan-in times (the best of ``--repeat``) and
their ratio, and how many solutions the second driving made buildable.

``--before`` times instead, in one process on the same starts, the fan-in with both drivings
with the transmission angle placed at every crank sample (:func:`posed_transmission_range`,
what :func:`solver.synthesis.defects.closed_defects` did before) against the current
one, and the largest change of any reported transmission angle (all else must be equal).

    python bench/drivings_bench.py [--chains planar_4r spherical_4r spatial_4c] [--starts 64]
    python bench/drivings_bench.py --before --chains planar_4r --starts 32
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import bench.common  # noqa: E402, F401  (one core: first, before numpy loads)

# isort: split

import numpy as np  # noqa: E402

from solver.chains import CHAINS  # noqa: E402
from solver.synthesis import defects  # noqa: E402
from solver.synthesis.multistart import prepare, run_start, summarize  # noqa: E402
from solver.synthesis.schema import parse_synthesis  # noqa: E402


def fan_in(task: object, starts: list[dict], repeat: int) -> tuple[float, dict]:
    best = float("inf")
    result: dict = {}
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = summarize(task, starts, 0.0)  # type: ignore[arg-type]
        best = min(best, time.perf_counter() - t0)
    return best, result


def posed_transmission_angles(man: object, joints: np.ndarray) -> np.ndarray | None:
    """The transmission angles as they were computed before: the driving dyad placed at
    each of the S crank samples (its image point, then its moving joint's place)."""
    chain = man.chain  # type: ignore[attr-defined]
    fam = chain.family.as_rotary()
    if fam is None:
        return None
    nd, m = chain.n_dyad, fam.m
    p1, p2 = man.params[:nd], man.params[nd:]  # type: ignore[attr-defined]
    x = np.zeros((len(joints) + 1, 2 * m))
    x[1:, :m] = joints[:, :m]
    D1, _ = chain.dyad.manifold(p1).evaluate(x)
    D2, _ = chain.dyad.manifold(p2).evaluate(x[:1])
    _, A = fam.joint_places(p1, D1)
    _, B = fam.joint_places(p2, D1[:1])
    C, B2 = fam.joint_places(p2, D2)
    cos = fam.corner_cos(fam.side(A[:1], B), fam.side(C, B2), fam.side(A[1:], C[:1]))
    closes = np.abs(cos) <= 1.0 + defects.CLOSURE_SLACK
    if not closes.any():
        return None
    return np.degrees(np.arccos(np.clip(cos[closes], -1.0, 1.0)))


def posed_transmission_range(man: object, joints: np.ndarray) -> dict[str, float] | None:
    """The reported range as it was computed before: every posed sample's angle, then their
    least and greatest."""
    mu = posed_transmission_angles(man, joints)
    return None if mu is None else {"min": float(mu.min()), "max": float(mu.max())}


def _angles(result: dict) -> list[float]:
    """Every reported transmission angle of a fan-in's solutions, in every driving."""
    out = []
    for sol in result["solutions"]:
        for d in sol["drivings"]:
            mu = d["defects"].get("transmission_angle_deg")
            out += [] if mu is None else [mu["min"], mu["max"]]
    return out


def _without_angles(result: dict) -> list:
    def strip(x: object) -> object:
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k != "transmission_angle_deg"}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x
    return [strip(s) for s in result["solutions"]]


def before_after(names: list[str], n_starts: int, repeat: int) -> None:
    print(f"{'chain':<13} {'starts':>6} {'solutions':>9} {'before s':>9} {'after s':>9} {'ratio':>6} "
          f"{'max |d mu| deg':>14} {'rest equal':>10}")
    for name in names:
        body = json.loads((ROOT / "examples" / f"{name}.json").read_text())
        body.pop("initial_guesses", None)
        task = prepare(parse_synthesis(body | {"starts": n_starts, "seed": 1}))
        starts = [run_start(task, i) for i in range(task.total_starts)]
        new = defects.transmission_range
        times: dict[str, float] = {"before": float("inf"), "after": float("inf")}
        results: dict[str, dict] = {}
        for _ in range(repeat):  # interleaved, so that a loaded machine weighs on both alike
            for which, fn in (("before", posed_transmission_range), ("after", new)):
                defects.transmission_range = fn  # type: ignore[assignment]
                try:
                    t, results[which] = fan_in(task, starts, 1)
                finally:
                    defects.transmission_range = new
                times[which] = min(times[which], t)
        a, b = np.array(_angles(results["before"])), np.array(_angles(results["after"]))
        change = float(np.abs(a - b).max()) if a.size and a.size == b.size else float("nan")
        same = _without_angles(results["before"]) == _without_angles(results["after"])
        print(f"{name:<13} {len(starts):>6} {len(results['after']['solutions']):>9} {times['before']:>9.3f} "
              f"{times['after']:>9.3f} {times['after'] / times['before']:>6.2f} {change:>14.2e} {same!s:>10}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chains", nargs="+", default=["planar_4r", "spherical_4r", "spatial_4c"])
    parser.add_argument("--starts", type=int, default=64)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--before", action="store_true",
                        help="time the fan-in against its per-sample transmission angles")
    args = parser.parse_args()
    if args.before:
        before_after(args.chains, args.starts, args.repeat)
        return
    print(f"{'chain':<13} {'starts':>6} {'solutions':>9} {'O only s':>9} {'O and C s':>9} {'ratio':>6} "
          f"{'buildable O':>11} {'buildable any':>13}")
    for name in args.chains:
        body = json.loads((ROOT / "examples" / f"{name}.json").read_text())
        body.pop("initial_guesses", None)
        task = prepare(parse_synthesis(body | {"starts": args.starts, "seed": 1}))
        starts = [run_start(task, i) for i in range(task.total_starts)]
        chain = CHAINS[name]
        both = chain.drivings
        try:
            chain.drivings = ("O",)  # type: ignore[attr-defined]
            alone, before = fan_in(task, starts, args.repeat)
        finally:
            chain.drivings = both  # type: ignore[attr-defined]
        with_c, after = fan_in(task, starts, args.repeat)
        built_o = sum(s["defects"]["buildable"] for s in before["solutions"])
        built = sum(s["defects"]["buildable"] for s in after["solutions"])
        print(f"{name:<13} {len(starts):>6} {len(after['solutions']):>9} {alone:>9.3f} {with_c:>9.3f} "
              f"{with_c / alone:>6.2f} {built_o:>11} {built:>13}")


if __name__ == "__main__":
    main()
