"""A run's result in a person's words, for the command line's stderr (locations numbered
from 1, as in the pictures and on the page)."""

from __future__ import annotations

from typing import Any

from solver.chains import CHAINS


def describe_design(chain: str, d: dict[str, Any]) -> list[str]:
    """The design's pivots (axes, lines), link lengths (angles) and class, one fact a line."""
    known = CHAINS.get(chain)
    return known.family.summary_lines(known.closed, d) if known is not None else [str(d)]


def describe_defects(defects: dict[str, Any]) -> str:
    """A solution's defects report in one line: what holds, the input's motion (where a check
    fails, the solution's ``why_not_buildable`` says where)."""
    def mark(name: str) -> str:
        return f"{name} {'ok' if defects.get(name) else 'FAILS'}"

    checks = [mark(n) for n in ("circuit", "branch", "order") if n in defects]
    line = ("buildable" if defects.get("buildable") else "not buildable") + ": " + ", ".join(checks)
    mobility = defects.get("mobility")
    if mobility and mobility.get("input"):
        line += f"; input {mobility['input']}"
        if mobility["input"] == "rocker":
            lo, hi = mobility["range_deg"]
            line += f" {lo:.1f}-{hi:.1f} deg"
    if defects.get("task_travel_deg") is not None:
        line += f", turning {defects['task_travel_deg']:.1f} deg over the task"
    if defects.get("task_travel") is not None:
        line += f", sliding {defects['task_travel']:.4g} over the task"
    mu = defects.get("transmission_angle_deg")
    if mu:
        line += f"; transmission angle {mu['min']:.1f}-{mu['max']:.1f} deg"
    if defects.get("stroke") is not None:
        line += f"; stroke {defects['stroke']:.4g}"
    return line


def describe_errors(errors: dict[str, Any] | None) -> str | None:
    """A solution's ``errors`` in one line: position (length or degrees) and angle."""
    if not errors:
        return None
    if "position_max" in errors:
        position = f"position max {errors['position_max']:.4g}, RMS {errors['position_rms']:.4g} (length units)"
    else:
        position = (f"position max {errors['position_max_deg']:.4g} deg, "
                    f"RMS {errors['position_rms_deg']:.4g} deg (of the moving frame's pole)")
    return (f"errors: {position}; angle max {errors['angle_max_deg']:.4g} deg, "
            f"RMS {errors['angle_rms_deg']:.4g} deg")


def describe_solution(solution: dict[str, Any]) -> list[str]:
    """A solution's defects (in its reported driving), why it is not buildable, its
    degeneracy and its errors: a line each."""
    lines = []
    if solution.get("defects"):
        line = describe_defects(solution["defects"])
        if solution.get("driving") is not None:
            line = f"driven from {solution['driving']}, " + line
        lines.append(line)
    if solution.get("why_not_buildable"):
        lines.append("why not buildable: " + "; ".join(solution["why_not_buildable"]))
    if solution.get("degenerate"):
        reasons = (solution.get("degeneracy") or {}).get("reasons") or ["a length runs off to infinity"]
        lines.append("degenerate: " + "; ".join(reasons))
    errors = describe_errors(solution.get("errors"))
    if errors:
        lines.append(errors)
    return lines


def usable(solution: dict[str, Any]) -> bool:
    """Whether a solution is buildable (in its reported driving) and not degenerate."""
    return bool((solution.get("defects") or {}).get("buildable")) and not solution.get("degenerate")


def summary(result: dict[str, Any]) -> str:
    """A few lines: the best objective, its design, defects and errors, how many starts
    reached it, the time; and the best buildable, non-degenerate solution where the best is
    not one; last, the result's warnings.  Locations are numbered from 1."""
    warnings = [f"warning: {warning}" for warning in result.get("warnings") or []]
    return "\n".join([_findings(result), *warnings])


def _findings(result: dict[str, Any]) -> str:
    best = result.get("best")
    starts = result["starts"]
    if best is None:
        if starts.get("outside_bounds") and not starts.get("outside_requirements"):
            return (f"no solution within the bounds: {starts['outside_bounds']} of "
                    f"{starts['total']} starts ended outside them")
        if starts.get("outside_requirements"):
            return (f"no solution meets {', '.join(result.get('require') or [])}: "
                    f"{starts['outside_requirements']} of {starts['total']} starts ended outside them")
        return f"no start converged to a design ({starts['failed']} of {starts['total']} failed)"
    lines = [
        f"best objective {best['objective']:.4e} (sum of squared image-space distances), "
        f"reached by {starts['reached_best']} of {starts['total']} starts"
        + (f", a {best['chain']}" if "chain" in best else ""),
        *("  " + line for line in describe_solution(best)),
        *("  " + line for line in describe_design(best.get("chain", result["chain"]), best["design"])),
    ]
    if not usable(best):
        good = next((s for s in result["solutions"] if usable(s)), None)
        if good is None:
            lines.append(f"none of the {len(result['solutions'])} solutions is buildable and "
                         "not degenerate: try more starts, or options.require")
        else:
            lines += [f"best buildable, non-degenerate solution: rank {good['rank']}, objective "
                      f"{good['objective']:.4e}",
                      *("  " + line for line in describe_solution(good)),
                      *("  " + line for line in describe_design(good.get("chain", result["chain"]), good["design"]))]
    lines.append(f"{len(result['solutions'])} distinct solution(s), {starts['converged']} of "
                 f"{starts['total']} starts converged, {result['elapsed_s']:.1f} s")
    seeds = result.get("seeds") or {}
    seeded = {source: len(indices) for source, indices in seeds.get("seeded_starts", {}).items() if starts}
    if seeded:
        lines.append("seeded starts: " + ", ".join(f"{n} {source}" for source, n in seeded.items())
                     + f" (from {len(seeds['subsets'])} group(s) of locations)"
                     + (", then random ones" if "random" in seeds["from"] else ""))
    if starts.get("outside_requirements"):
        lines.append(f"{starts['outside_requirements']} start(s) ended outside the requirements "
                     f"({', '.join(result.get('require') or [])})")
    if starts.get("outside_bounds"):
        lines.append(f"{starts['outside_bounds']} start(s) ended outside the bounds "
                     f"({', '.join(result.get('bounds') or {})})")
    return "\n".join(lines)
